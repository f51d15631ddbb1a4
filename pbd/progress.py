"""Progress bars on stderr for the long commands (tqdm), quiet when stderr is not a terminal:
a log or a pipe gets the commands' results, not bar redraws."""

from __future__ import annotations

import sys
from typing import Any

__all__ = ["bar", "interactive"]


def interactive(stream: Any = None) -> bool:
    """Whether `stream` (default stderr) is a terminal."""
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    return bool(isatty and isatty())


def bar(total: int | None = None, desc: str = "", unit: str = "it", stream: Any = None):
    """A tqdm bar on `stream` (default stderr), disabled when it is not a terminal."""
    from tqdm import tqdm

    stream = sys.stderr if stream is None else stream
    return tqdm(
        total=total,
        desc=desc,
        unit=unit,
        file=stream,
        disable=not interactive(stream),
        dynamic_ncols=True,
        leave=False,
    )
