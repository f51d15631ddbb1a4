"""Rank the tests of a run by cost: `PBD_TEST_COSTS=DIR make test`, then
`python tests/costs.py DIR [N]` prints the N (default 25) costliest tests by CPU (this process and
its children) and by idle wall (wall - CPU - the wait for a CPU: sleeps, subprocesses, sockets,
fsync), the total per xdist worker, and the suite's CPU. (Not a test module: not collected.)

`python tests/costs.py DIR [N] --against BEFORE` also compares the run with an earlier one, test
by test, over the tests both recorded (so two runs cut short, or taken under different loads, are
compared on the same tests): their CPU in each run and the N largest changes."""

from __future__ import annotations

import json
import sys
from pathlib import Path


def _rows(folder: Path) -> list[dict]:
    rows = []
    for path in sorted(folder.glob("*.jsonl")):
        for line in path.read_text().splitlines():
            r = json.loads(line)
            r["worker"] = path.stem
            r["total_cpu"] = r["cpu"] + r["children"]
            r["idle"] = max(0.0, r["wall"] - r["cpu"] - r["cpu_wait"])
            rows.append(r)
    return rows


def _compare(after: list[dict], before: list[dict], n: int) -> None:
    was = {r["test"]: r["total_cpu"] for r in before}
    now = {r["test"]: r["total_cpu"] for r in after}
    common = [t for t in now if t in was]
    print(f"against the earlier run: {len(common)} tests in both (of {len(now)} here, "
          f"{len(was)} there): CPU {sum(was[t] for t in common):.0f} s there, "
          f"{sum(now[t] for t in common):.0f} s here")
    for t in sorted(common, key=lambda t: -abs(now[t] - was[t]))[:n]:
        print(f"  {was[t]:8.1f} -> {now[t]:8.1f}  {t}")
    gone = [t for t in was if t not in now]
    if gone:
        print(f"  ({len(gone)} tests of the earlier run not recorded here)")


def main(argv: list[str]) -> int:
    against = None
    if "--against" in argv:
        i = argv.index("--against")
        against = Path(argv[i + 1])
        argv = argv[:i] + argv[i + 2:]
    folder, n = Path(argv[0]), int(argv[1]) if len(argv) > 1 else 25
    rows = _rows(folder)
    if not rows:
        print(f"no costs in {folder}", file=sys.stderr)
        return 2
    for key, title in (("total_cpu", "CPU [s] (self + children)"), ("idle", "idle wall [s]")):
        print(f"top {n} by {title}")
        for r in sorted(rows, key=lambda r: -r[key])[:n]:
            print(f"  {r[key]:8.1f}  wall {r['wall']:7.1f}  cpu {r['cpu']:7.1f}  children "
                  f"{r['children']:6.1f}  wait {r['cpu_wait']:6.1f}  {r['test']}")
    for worker in sorted({r["worker"] for r in rows}):
        mine = [r for r in rows if r["worker"] == worker]
        print(f"{worker}: {len(mine)} tests, wall {sum(r['wall'] for r in mine):.0f} s, CPU "
              f"{sum(r['total_cpu'] for r in mine):.0f} s, idle {sum(r['idle'] for r in mine):.0f} s")
    print(f"all: {len(rows)} tests, CPU {sum(r['total_cpu'] for r in rows):.0f} s "
          "(collection and start-up not included)")
    if against is not None:
        before = _rows(against)
        if not before:
            print(f"no costs in {against}", file=sys.stderr)
            return 2
        _compare(rows, before, n)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
