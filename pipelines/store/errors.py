"""Errors of the store (all `PbdError`s: the `pbd` command prints the message and exits with
the error's `exit_code`: 2 for bad input, 1 for the environment: a damaged, busy, read-only
or full data directory)."""

from __future__ import annotations

from pbd_model.errors import PbdError
from pbd_model.events import EventValidationError

__all__ = ["EventValidationError", "StoreBusy", "StoreCorrupted", "StoreUnavailable",
           "StreamVersionConflict"]


class StreamVersionConflict(PbdError):
    """An append stated an expected stream version that is not the stream's current version.

    `conflicts` holds (stream_id, expected, current) for every conflicting stream.
    """

    def __init__(self, message: str, conflicts: list[tuple[str, int, int]]):
        super().__init__(message)
        self.conflicts = conflicts


class StoreCorrupted(PbdError):
    """The data directory breaks an invariant the store keeps (a committed file is missing)."""

    exit_code = 1


class StoreUnavailable(PbdError):
    """The data directory cannot be written (read-only, full disk, I/O error); says whether
    anything of the batch was written."""

    exit_code = 1
    rolled_back: bool = False  # set by the writer: True when nothing of the batch was written


class StoreBusy(StoreUnavailable):
    """Another writer held the lock longer than the store's lock timeout (names its pid)."""
