"""`pbd bench serve --editor-only`: the editor's operation round trip over HTTP (a short run)."""

from __future__ import annotations

import math

import pytest


@pytest.mark.slow
def test_the_editor_benchmark_runs_every_scenario_without_errors(tmp_path, capsys):
    from pbd.benchmarks import serve, serve_editor
    from pbd.web.editor_scenarios import SCENARIOS, script

    r = serve_editor.run(
        tmp_path,
        rounds=1,
        users=1,
        think=0.0,
        timeout=600,
        baselines=serve._baselines,
        free_port=serve._free_port,
    )
    assert r["errors"] == 0, r["first_errors"]
    scripts = [script(*k) for k in SCENARIOS]
    expected = sum(len(serve_editor.bench_ops(s)) for s in scripts)  # the script, undo/redo, a delete
    assert expected == sum(len(s.ops) + 2 * min(2, len(s.ops)) + 2 for s in scripts)
    assert r["ops"] == expected
    assert r["executions"] == len(scripts)  # every adapted action reached its goal (else an error)
    assert r["per_op"]["redo"]["n"] == sum(min(2, len(s.ops)) for s in scripts)
    assert r["per_op"]["undo"]["n"] == r["per_op"]["redo"]["n"] + len(scripts)  # (the delete's undo)
    assert r["per_op"]["delete"]["n"] == r["cpu_per_op"]["delete"]["n"] == len(scripts)
    assert math.isfinite(r["op_p99_ms"]) and r["op_p99_ms"] >= r["op_p50_ms"] > 0
    assert math.isfinite(r["baseline"]["append_p99_ms"]) and math.isfinite(r["view_p99_ms"])
    cpu = r["cpu_per_op"]  # the server-side CPU per operation, in process
    assert cpu["every operation"]["n"] == expected and cpu["open"]["n"] == len(scripts)
    assert 0 < cpu["every operation"]["p50_ms"] <= cpu["every operation"]["p99_ms"]
    # every operation's server-side phases (Server-Timing), on the server's clock
    sp = r["server_per_op"]
    assert sp["total"]["n"] == expected and {"queue", "lock", "op", "append", "view", "cpu"} <= set(sp)
    assert 0 < sp["append"]["p50_ms"] <= sp["total"]["p50_ms"] <= r["op_p50_ms"]
    assert r["client_cpu_per_request_ms"] > 0
    # fsyncs counted per operation: a one-type edit makes two, an undo (two or three types) four
    # or six, all fsynced at once after the renames: one flush wait (one more where the append
    # makes a new type's folder: its parent's fsync)
    assert cpu["move"]["fsyncs"] == 2 and cpu["move"]["flush_waits"] == 1  # the one flush wait
    assert cpu["undo"]["fsyncs"] >= 4 and 1 <= cpu["undo"]["flush_waits"] <= 1.5
    assert set(r["executions_overlap"]) >= {"during_n", "apart_n"}
    assert r["executions_overlap"]["during_n"] + r["executions_overlap"]["apart_n"] == expected
    serve_editor.print_figures(r)
    out = capsys.readouterr().out
    assert "SIMULATED" in out and "target p99 <= 50 ms" in out and "load average" in out
