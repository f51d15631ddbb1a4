"""The one atomic-write helper: the target appears whole, a failed write leaves the old file and
no temporary file behind."""

from __future__ import annotations

import pytest

from pipelines.store.atomic import atomic_write, atomic_write_text


def test_a_write_replaces_the_file_and_leaves_no_temporary(tmp_path):
    path = atomic_write_text(tmp_path / "reports" / "index.html", "<p>one</p>")
    atomic_write_text(path, "<p>two</p>")
    assert path.read_text() == "<p>two</p>"
    assert sorted(p.name for p in path.parent.iterdir()) == ["index.html"]


def test_a_failed_write_keeps_the_old_file(tmp_path):
    path = atomic_write_text(tmp_path / "t.txt", "old")

    def broken(tmp):
        tmp.write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_write(path, broken)
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["t.txt"]
