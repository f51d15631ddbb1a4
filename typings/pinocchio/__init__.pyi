# pinocchio (the `pin` wheel) is a compiled Boost.Python extension that ships no type stubs, so
# pyright cannot see any of its names. This stub (pyright's stubPath, `typings/`) says only that
# the names exist; their types are unknown (Any), as they would be without it.
from typing import Any

def __getattr__(name: str) -> Any: ...
