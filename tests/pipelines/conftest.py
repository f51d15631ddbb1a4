"""Fixtures of the store's tests (test_store*.py): no injected fault outlives its test, and a
data directory made read-only as EROFS (the suite runs as root, so chmod cannot show it)."""

from __future__ import annotations

import errno
import os
from collections.abc import Callable
from pathlib import Path

import pytest

from pipelines.store import durable


@pytest.fixture(autouse=True)
def _no_faults_after():
    yield
    durable.inject()


@pytest.fixture
def read_only(monkeypatch) -> Callable[[Path], None]:
    """`read_only(root)`: from then on (until `monkeypatch.undo()` or the test's end) every
    call that creates or writes under `root` (`os.open` with a write flag, `os.mkdir`) fails
    with EROFS naming the path."""

    def make(root: Path) -> None:
        real_open, real_mkdir = os.open, os.mkdir

        def ro_open(path, flags, *a, **k):
            if flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT) and str(path).startswith(str(root)):
                raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))
            return real_open(path, flags, *a, **k)

        def ro_mkdir(path, *a, **k):
            if str(path).startswith(str(root)):
                raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))
            return real_mkdir(path, *a, **k)

        monkeypatch.setattr(os, "open", ro_open)
        monkeypatch.setattr(os, "mkdir", ro_mkdir)

    return make
