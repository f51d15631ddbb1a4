"""`pbd reach`: which poses of a file an arm can reach, with one joint solution each.

Input: CSV or Parquet (by extension: .csv, .parquet, .pq) with columns x, y, z, qx, qy, qz, qw:
end-effector poses (metres, unit quaternions, scalar last) in the robot's base frame
(`base_link`; for the PR2 the wrist roll link's pose, as in the 2014 data). Other columns are
kept. Output (same choice of formats, by the output's extension): one row per input row, the
input's columns as they were (an `id` column survives), `reachable` (bool) and one column per
joint named by its URDF joint, base to tip (`r_shoulder_pan_joint`, ...; rad, or m for Fetch's
`torso_lift_joint`; NaN where unreachable). An input column named like an output column is
refused.
Bad input names the row (0-based data row), the column and the value, and writes nothing; the
output is written to a temporary file in the target folder and renamed into place (removed
on error, Ctrl-C, SIGTERM, or by the next run after a kill -9), with the mode any new file
gets (0666 less the umask).
"""

from __future__ import annotations

import argparse
import os
import secrets
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Final

from pbd_model.errors import ValidationError
from robots.descriptions import ARM_SIDES, DEFAULT_LIMITS, LIMIT_SETS, ROBOT_NAMES

if TYPE_CHECKING:  # numpy, Arrow and the kinematics are imported where used: `pbd --help` is fast
    import numpy as np
    import pyarrow as pa

__all__ = ["read_poses", "register", "write_result"]

_FORMATS: Final = {".csv": "csv", ".parquet": "parquet", ".pq": "parquet"}
_MAX_REPORTED: Final = 20


def _format(path: Path, role: str) -> str:
    fmt = _FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise ValidationError.from_problems(
            role, [(str(path), path.suffix, f"expected one of {', '.join(_FORMATS)}")])
    return fmt


def read_poses(path: Path) -> np.ndarray:
    """Read and validate the (N, 7) poses of a CSV or Parquet file.

    Raises:
        ValidationError: unreadable file, missing columns, non-numeric or non-finite values,
            non-unit quaternions; every problem named by row, column and value (first 20).
    """
    return read_input(path)[1]


def read_input(path: Path) -> tuple[pa.Table, np.ndarray]:
    """The input table as read (every column, for the output) and its validated (N, 7) poses
    (`read_poses`)."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    from pbd_model.geometry import POSE_COLUMNS, QUATERNION_NORM_TOLERANCE

    fmt = _format(path, "--in")
    if path.is_dir():
        raise ValidationError.from_problems("--in", [(str(path), "", "is a directory, not a file")])
    try:
        table = pacsv.read_csv(path) if fmt == "csv" else pq.read_table(path)
        table.column_names  # noqa: B018 - decodes every column name (raises on bad UTF-8)
    except (OSError, pa.ArrowException) as err:
        raise ValidationError.from_problems("--in", [(str(path), "", f"cannot read: {err}")]) \
            from None
    except UnicodeDecodeError as err:  # a column name that is not UTF-8
        raise ValidationError.from_problems("--in", [(
            str(path), "", f"cannot read: the header is not UTF-8 (byte 0x{err.object[err.start]:02x} "
                           f"at byte {err.start} of a column name)")]) from None
    repeated = sorted({c for c in table.column_names if c in POSE_COLUMNS
                       and table.column_names.count(c) > 1})
    if repeated:
        raise ValidationError.from_problems(f"--in {path}", [(
            "columns", table.column_names,
            f"{', '.join(repeated)} appear(s) more than once in the header; each of "
            f"{', '.join(POSE_COLUMNS)} must appear exactly once")])
    missing = [c for c in POSE_COLUMNS if c not in table.column_names]
    if missing:
        raise ValidationError.from_problems(
            f"--in {path}", [("columns", table.column_names,
                              f"missing {', '.join(missing)}; need {', '.join(POSE_COLUMNS)}")])
    problems: list[tuple[str, object, str]] = []
    cols = []
    for c in POSE_COLUMNS:
        col = table.column(c)
        try:
            arr = pc.cast(col, pa.float64()).to_numpy(zero_copy_only=False)
        except pa.ArrowException:
            values = col.to_pylist()
            for i, v in enumerate(values):
                try:
                    float(v)
                except (TypeError, ValueError):
                    problems.append((f"row {i} column {c}", v, "not a number"))
            arr = np.full(len(values), np.nan)
        else:
            arr = np.where(np.asarray(col.is_null()), np.nan, arr) if col.null_count else arr
            for i in np.flatnonzero(~np.isfinite(arr)):
                problems.append((f"row {i} column {c}", table.column(c)[int(i)].as_py(),
                                 "must be a finite number"))
        cols.append(arr)
    poses = np.stack(cols, axis=1) if cols else np.zeros((0, 7))
    if not problems:
        norm = np.linalg.norm(poses[:, 3:], axis=1)
        for i in np.flatnonzero(np.abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE):
            problems.append((f"row {i} columns qx..qw", poses[i, 3:].tolist(),
                             f"quaternion norm {norm[i]:.6g}, expected 1 +/- "
                             f"{QUATERNION_NORM_TOLERANCE:g}"))
    if problems:
        more = len(problems) - _MAX_REPORTED
        head = problems[:_MAX_REPORTED]
        if more > 0:
            head.append(("...", more, "more problems"))
        raise ValidationError.from_problems(f"--in {path}", head)
    return table, poses


def _check_out(path: Path) -> None:
    """Refuse an output path that cannot be a file: a directory, or in a missing folder."""
    _format(path, "--out")
    if path.is_dir():
        raise ValidationError.from_problems("--out", [(str(path), "", "is a directory; name a "
                                                       "file to write (.csv or .parquet)")])
    if str(path.parent) and not path.parent.is_dir():
        raise ValidationError.from_problems("--out", [(str(path), "", f"folder {path.parent} "
                                                       "does not exist")])


def _stale_temporaries(path: Path) -> list[Path]:
    """Named temporaries of earlier runs for `path` whose process is gone (a kill -9)."""
    out = []
    for p in path.parent.glob(f".{path.name}.*.tmp"):
        pid = p.name[len(path.name) + 2:].split(".", 1)[0]
        if pid.isdigit() and not Path(f"/proc/{pid}").exists():
            out.append(p)
    return out


def result_columns(joint_names: Sequence[str], input_columns: Sequence[str] = ()) -> list[str]:
    """The output's columns: the input's (every one, in order: an `id` survives), then
    `reachable`, then one per joint named by its URDF joint (radians; metres for a prismatic
    joint such as Fetch's torso).

    Raises:
        ValidationError: an input column has the name of an output column.
    """
    added = ["reachable", *joint_names]
    clash = [c for c in input_columns if c in added]
    if clash:
        raise ValidationError.from_problems("--in", [(
            "columns", list(input_columns),
            f"{', '.join(clash)}: the output adds column(s) of that name (reachable and the "
            f"joints {', '.join(joint_names)}); rename them in the input")])
    return [*input_columns, *added]


def write_result(path: Path, ok: np.ndarray, q: np.ndarray, joint_names: Sequence[str] | None = None,
                 source: pa.Table | None = None) -> None:
    """Write the input's columns (`source`, if given), `reachable` and one column per joint
    (`joint_names`, default q0..) atomically: a temporary `.<name>.<pid>.<token>.tmp` in the
    target folder, fsynced and renamed over `path`. It is removed on any error, Ctrl-C or
    SIGTERM; after a kill -9 (nothing runs), the next run for the same output removes it. The
    mode is 0666 less the umask, like any new file."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    _check_out(path)
    fmt = _format(path, "--out")
    names = list(joint_names) if joint_names is not None else [f"q{j}" for j in range(q.shape[1])]
    kept = source.column_names if source is not None else []
    result_columns(names, kept)
    columns = {c: source.column(c) for c in kept} if source is not None else {}
    table = pa.table({**columns, "reachable": pa.array(ok, pa.bool_()),
                      **{n: pa.array(q[:, j], pa.float64()) for j, n in enumerate(names)}})
    folder = path.parent if str(path.parent) else Path(".")
    for stale in _stale_temporaries(path if str(path.parent) else folder / path.name):
        stale.unlink(missing_ok=True)
    tmp = folder / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
    fd = os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666)
    try:
        with os.fdopen(fd, "wb") as f:
            if fmt == "csv":
                pacsv.write_csv(table, f)
            else:
                pq.write_table(table, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    dfd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


def _run(args: argparse.Namespace) -> int:
    src, dst = Path(args.inp), Path(args.out)
    _check_out(dst)
    # SIGTERM ends the command through SystemExit, so the temporary output is removed
    previous = signal.signal(signal.SIGTERM, lambda *_: sys.exit(128 + signal.SIGTERM))
    try:
        return _reach(args, src, dst)
    finally:
        signal.signal(signal.SIGTERM, previous)


def _reach(args: argparse.Namespace, src: Path, dst: Path) -> int:
    from robots import load_robot, reachable

    robot = load_robot(args.robot, limits=args.limits)
    arm = robot.arm(args.arm)
    source, poses = read_input(src)
    result_columns(arm.joint_names, source.column_names)  # refuse a clash before the work
    t0 = time.perf_counter()
    ok, q = reachable(arm, poses)
    dt = time.perf_counter() - t0
    write_result(dst, ok, q, arm.joint_names, source)
    share = f" ({100.0 * ok.mean():.1f} %)" if len(ok) else ""
    print(f"{args.robot} {arm.name} arm ({arm.limits} limits): {int(ok.sum())} of {len(ok)} "
          f"poses reachable{share} "
          f"in {dt:.2f} s -> {dst}", file=sys.stdout)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "reach",
        help="reachability and joint solutions of end-effector poses (CSV or Parquet)",
        description="Example: pbd reach --robot pr2 --arm right --in poses.csv --out reach.parquet"
                    "  (columns x, y, z, qx, qy, qz, qw in base_link; output: the input's columns, "
                    "reachable, and one column per joint named by its URDF joint, e.g. "
                    "r_shoulder_pan_joint, in radians, metres for a prismatic joint; "
                    "pbd robots lists the joints)",
    )
    p.add_argument("--robot", required=True, choices=ROBOT_NAMES, help="the robot whose arm to use")
    p.add_argument("--arm", default="right", choices=ARM_SIDES,
                   help="arm (Fetch's single arm is 'right'); default right")
    p.add_argument("--limits", default=DEFAULT_LIMITS, choices=LIMIT_SETS,
                   help="joint limit set: soft (the safety controller's, default) or hard")
    p.add_argument("--in", dest="inp", required=True, metavar="POSES",
                   help="CSV or Parquet with columns x, y, z, qx, qy, qz, qw")
    p.add_argument("--out", required=True, metavar="RESULT",
                   help="CSV or Parquet to write: the input's columns, reachable, one column "
                        "per joint (by name)")
    p.set_defaults(func=_run)
