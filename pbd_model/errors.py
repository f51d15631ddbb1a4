"""The error hierarchy: one root, `PbdError`, with specific subclasses near the code that raises them."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Self

__all__ = ["PbdError", "ValidationError", "did_you_mean"]


def did_you_mean(word: object, choices: Iterable[str], n: int = 3) -> str:
    """"did you mean A, B? " for the choices closest to `word` (all of one kind: the caller
    passes only ids of the kind asked for), or "" when none is close."""
    import difflib

    if not isinstance(word, str):
        return ""
    close = difflib.get_close_matches(word, sorted(set(choices)), n=n, cutoff=0.6)
    return f"did you mean {', '.join(close)}? " if close else ""


class PbdError(Exception):
    """Root of every error crowd-pbd raises on purpose."""


class ValidationError(PbdError, ValueError):
    """Input that breaks a documented rule.

    The message names every problem at once; `problems` keeps them as (field, value, rule) tuples
    so that a boundary (CLI, store) can report them in its own words.
    """

    def __init__(self, message: str, problems: Sequence[tuple[str, object, str]] | None = None):
        super().__init__(message)
        self.problems: list[tuple[str, object, str]] = list(problems or [])

    @classmethod
    def from_problems(cls, where: str, problems: Sequence[tuple[str, object, str]]) -> Self:
        """Build one error listing every (field, value, rule) problem of `where`."""
        lines = "; ".join(f"{field}={value!r}: {rule}" for field, value, rule in problems)
        return cls(f"{where}: {lines}", problems)
