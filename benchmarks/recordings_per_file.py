"""CPU per recording file of the recordings builder, on a data directory's event log (the
2014 study: `pbd import crowd-pbd-2014 --data DIR` first).

Usage (from the worktree root): PYTHONPATH=. python benchmarks/recordings_per_file.py DIR [N]

Prints the CPU of planning every recording and solving its reachability (the asset's main
process), of the first file (the per-process robot model and caches), and the mean CPU and wall
per file of the next N files written in this process (what each of the asset's writer processes
spends per file). Runs against main's code too (before `assets.recordings_build` existed), so
the same command measures a before and an after.
"""

from __future__ import annotations

import importlib
import sys
import tempfile
import time
from contextlib import nullcontext
from pathlib import Path
from typing import Any

try:
    B: Any = importlib.import_module("assets.recordings_build")
    EventLogReader: Any = importlib.import_module("pipelines.event_frames").EventLogReader
except ImportError:  # before the split: the builders lived in the asset module
    B = importlib.import_module("assets.recordings")
    from pipelines.resources import EventStoreResource

    EventLogReader = lambda data: nullcontext(EventStoreResource(data_dir=data))  # noqa: E731

from dashboards.recordings import write_recording


def main() -> None:
    data, n = sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 100
    t0 = time.process_time()
    with EventLogReader(data) as store:
        events = {v: store.events(v) for v in (*B.EVENT_VIEWS, *B._REPLAY_VIEWS)}
    demos, scenarios = B._fold(events)
    t1 = time.process_time()
    jobs, _planned = B.plan_recordings(demos, scenarios, events)
    scenes = []
    for name, job in jobs.items():
        model, reach, dof = B._robot_inputs(name)
        job.solve(reach, dof)
        scenes += job.scenes(model)
    t2 = time.process_time()
    print(f"events + fold: {t1 - t0:.2f} s CPU; plan + reachability + scenes of {len(scenes)} "
          f"recordings: {t2 - t1:.2f} s CPU")
    out = Path(tempfile.mkdtemp(prefix="pbd-bench-recordings-"))
    write_recording(scenes[0], out / "first.rrd")
    t3 = time.process_time()
    print(f"first file (robot model, caches): {t3 - t2:.3f} s CPU")
    pick = scenes[1 : n + 1]
    c0, w0 = time.process_time(), time.perf_counter()
    sizes = [write_recording(s, out / f"{i}.rrd").stat().st_size for i, s in enumerate(pick)]
    c1, w1 = time.process_time(), time.perf_counter()
    print(f"{len(pick)} files: {1000 * (c1 - c0) / len(pick):.1f} ms CPU/file, "
          f"{1000 * (w1 - w0) / len(pick):.1f} ms wall/file, {sum(sizes) / len(pick) / 1e3:.0f} kB/file")


if __name__ == "__main__":
    main()
