"""Errors of the store (all `PbdError`s, so the `pbd` command exits 2 with the message)."""

from __future__ import annotations

from pbd_model.errors import PbdError
from pbd_model.events import EventValidationError

__all__ = ["EventValidationError", "StoreCorrupted", "StreamVersionConflict"]


class StreamVersionConflict(PbdError):
    """An append stated an expected stream version that is not the stream's current version.

    `conflicts` holds (stream_id, expected, current) for every conflicting stream.
    """

    def __init__(self, message: str, conflicts: list[tuple[str, int, int]]):
        super().__init__(message)
        self.conflicts = conflicts


class StoreCorrupted(PbdError):
    """The data directory breaks an invariant the store keeps (a committed file is missing)."""
