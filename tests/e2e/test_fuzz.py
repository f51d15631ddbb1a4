"""Fuzzing the boundaries (issue 12): `pbd events append`, `pbd reach` input and the 2014
importer's file readers. Every run ends with exit 0 or 2 (never a traceback, never exit 1 for
input), and a refused append leaves the store exactly as it was."""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pbd.cli import main
from pbd_model.events import example_study, record_of
from pbd_model.events.envelope import RecordedEvent
from pipelines.importers.crowd2014.bags import BagError, read_action_bag
from pipelines.importers.crowd2014.files import (
    StudyFileError,
    read_action_log,
    read_experiment_state,
    read_scenario,
    read_success_tests,
    read_user_confidences,
)
from pipelines.store import Store

pytestmark = [pytest.mark.e2e, pytest.mark.slow]
FUZZ = settings(max_examples=40, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.function_scoped_fixture])


def _records() -> list[dict]:
    out = []
    for i, env in enumerate(example_study(), start=1):
        d = record_of(RecordedEvent(i, env.event_id, env.stream_id, 1, env.occurred_at,
                                    env.occurred_at, env.actor_kind, env.actor_id, 1, env.event))
        for k in ("seq", "stream_version", "recorded_at"):
            d.pop(k)
        out.append(d)
    return out


RECORDS = _records()
json_scalars = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-(10**400), max_value=10**400),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=20),
    st.sampled_from(["\ud800", "x\udfffy", "", "StepMoved", "2014-02-28T13:46:06Z", "nope"]))
json_values = st.recursive(json_scalars, lambda inner: st.lists(inner, max_size=3)
                           | st.dictionaries(st.text(max_size=8), inner, max_size=3), max_leaves=8)


@st.composite
def jsonl_lines(draw) -> bytes:
    lines = []
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.integers(0, 5))
        rec = dict(draw(st.sampled_from(RECORDS)))
        if kind <= 2:  # a real record with some fields replaced, dropped or added
            for _ in range(draw(st.integers(0, 3))):
                key = draw(st.sampled_from([*rec, "event_type", "seq", "extra"]))
                if draw(st.booleans()):
                    rec[key] = draw(json_values)
                else:
                    rec.pop(key, None)
            text = json.dumps(rec, allow_nan=True).encode("utf-8", "surrogatepass")
        elif kind == 3:  # raw bytes
            text = draw(st.binary(max_size=60)).replace(b"\n", b" ")
        elif kind == 4:  # deep nesting
            n = draw(st.integers(1, 200_000))
            text = b"[" * n + b"]" * draw(st.integers(0, n))
        else:
            text = json.dumps(draw(json_values), allow_nan=True).encode("utf-8", "surrogatepass")
        lines.append(text.replace(b"\n", b" "))
    return b"\n".join(lines) + b"\n"


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != "lock"}


@pytest.fixture(scope="module")
def base_store(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("fuzz") / "base"
    with Store(root) as s:
        s.append(example_study()[:5])
    return root


@FUZZ
@given(data=jsonl_lines())
def test_events_append_ends_with_0_or_2_and_a_refusal_changes_nothing(base_store, data, capsys):
    work = Path(tempfile.mkdtemp())
    try:
        root = work / "d"
        shutil.copytree(base_store, root)
        src = work / "in.jsonl"
        src.write_bytes(data)
        before = _files(root)
        code = main(["events", "append", "--data", str(root), str(src)])
        err = capsys.readouterr().err
        assert code in (0, 2), err
        assert "Traceback" not in err and "internal error" not in err
        if code == 2:
            assert _files(root) == before
    finally:
        shutil.rmtree(work, ignore_errors=True)


_COLS = ["x", "y", "z", "qx", "qy", "qz", "qw"]
cells = st.one_of(st.sampled_from(["0.5", "0", "1", "-0.2", "", "nan", "inf", "1e999", "x",
                                   "9" * 400, "\"1,2\"", "0.7071067811865476"]),
                  st.floats(allow_nan=True).map(repr), st.text(max_size=6))


@st.composite
def pose_csv(draw) -> bytes:
    names = draw(st.lists(st.sampled_from([*_COLS, "extra", "", "x"]), min_size=0, max_size=9))
    if draw(st.booleans()):
        names = _COLS + names[:2]
    header = ",".join(names).encode()
    if draw(st.integers(0, 5)) == 0:
        header += draw(st.binary(max_size=4)).replace(b"\n", b"")
    rows = []
    for _ in range(draw(st.integers(0, 4))):
        width = len(names) if draw(st.integers(0, 4)) else draw(st.integers(0, 9))
        rows.append(",".join(draw(cells).replace("\n", " ").replace("\r", " ")
                             for _ in range(width)).encode("utf-8", "surrogatepass"))
    return b"\n".join([header, *rows]) + b"\n"


@settings(FUZZ, max_examples=30)
@given(data=pose_csv())
def test_reach_input_ends_with_0_or_2_and_writes_no_output_on_2(data, capsys):
    work = Path(tempfile.mkdtemp())
    try:
        src, out = work / "in.csv", work / "out.csv"
        src.write_bytes(data)
        code = main(["reach", "--robot", "pr2", "--in", str(src), "--out", str(out)])
        err = capsys.readouterr().err
        assert code in (0, 2), err
        assert "Traceback" not in err and "internal error" not in err
        assert out.exists() == (code == 0)
        assert sorted(p.name for p in work.iterdir()) == (["in.csv", "out.csv"] if code == 0
                                                          else ["in.csv"])
    finally:
        shutil.rmtree(work, ignore_errors=True)


READERS = [read_scenario, read_action_log, read_user_confidences, read_success_tests,
           read_experiment_state]


@settings(FUZZ, max_examples=150)
@given(reader=st.sampled_from(READERS), data=st.one_of(
    st.binary(max_size=300),
    st.lists(st.lists(cells, max_size=17).map(lambda r: ",".join(r)), max_size=31)
    .map(lambda rows: "\n".join(rows).encode("utf-8", "surrogatepass")),
    st.lists(st.lists(cells, max_size=17).map(lambda r: "\t".join(r)), max_size=5)
    .map(lambda rows: "\n".join(rows).encode("utf-8", "surrogatepass"))))
def test_the_importers_text_files_parse_or_fail_as_that_files_error(reader, data):
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "f.txt"
        p.write_bytes(data)
        try:
            reader(p)
        except StudyFileError as err:
            assert str(p) in str(err)


@pytest.mark.realdata
@settings(FUZZ, max_examples=60)
@given(edits=st.lists(st.tuples(st.integers(0, 20_000), st.binary(min_size=1, max_size=8)),
                      min_size=1, max_size=4), cut=st.one_of(st.none(), st.integers(0, 20_000)))
def test_a_mutated_bag_decodes_or_fails_as_that_files_error(dataset_2014, edits, cut):
    data = bytearray((dataset_2014 / "experiment20" / "Action7.bag").read_bytes())
    for off, chunk in edits:
        off %= len(data)
        data[off:off + len(chunk)] = chunk
    if cut is not None:
        data = data[: cut % (len(data) + 1)]
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "Action7.bag"
        p.write_bytes(bytes(data))
        try:
            read_action_bag(p)
        except BagError as err:
            assert str(p) in str(err)
