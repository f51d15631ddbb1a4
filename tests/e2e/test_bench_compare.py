"""`pbd bench study --compare A B`: every derived table of two data directories, sorted."""

from __future__ import annotations

from pathlib import Path

import polars as pl

from pbd.benchmarks.study import compare_derived
from pbd.cli import main


def _derived(root: Path, tables: dict[str, pl.DataFrame]) -> Path:
    (root / "derived").mkdir(parents=True)
    for name, frame in tables.items():
        frame.write_parquet(root / "derived" / f"{name}.parquet")
    return root


def test_same_rows_in_another_order_are_equal_and_a_changed_value_is_not(tmp_path, capsys):
    t = pl.DataFrame({"k": ["a", "b", "c"], "v": [1.0, 2.0, None]})
    rec = pl.DataFrame({"path": ["x.rrd"], "bytes": [10]})
    a = _derived(tmp_path / "a", {"t": t, "recordings": rec})
    b = _derived(tmp_path / "b", {"t": t.reverse(), "recordings": rec.with_columns(bytes=pl.lit(11))})
    assert compare_derived(a, b) == {"recordings": "equal", "t": "equal"}
    assert main(["bench", "study", "--compare", str(a), str(b)]) == 0
    c = _derived(tmp_path / "c", {"t": t.with_columns(v=pl.Series([1.0, 2.5, None]))})
    got = compare_derived(a, c)
    assert got["t"].startswith("rows differ") and got["recordings"].startswith("missing in")
    assert main(["bench", "study", "--compare", str(a), str(c)]) == 1
    assert "DIFFERENT" in capsys.readouterr().out
    assert main(["bench", "study", "--compare", str(a), str(tmp_path / "none")]) == 2
