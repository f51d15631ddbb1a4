"""Lazy package exports (PEP 562), the one implementation the packages share.

A package that re-exports its submodules' names would import all of them (and their numpy,
Pinocchio, pyarrow) the moment any one submodule is imported; `pbd --help` imports a few light
submodules and must stay fast. `lazy_exports` gives a package the `__getattr__` and `__dir__`
that import a name's submodule on first use and then cache the name in the package.
"""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Callable, Iterable, Mapping
from typing import Any

_MISSING = object()


def lazy_exports(package: str, namespace: dict[str, Any], names: Iterable[str],
                 where: Mapping[str, str] | Iterable[str]
                 ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The `(__getattr__, __dir__)` of `package` whose globals are `namespace`.

    `where` is either a mapping from each exported name to its submodule's full name, or the
    submodules to search in order. A name that is not exported but is a submodule not yet
    imported (`package.sub`) is imported as the submodule, as a plain package would."""
    exported = frozenset(names)
    by_name = dict(where) if isinstance(where, Mapping) else None
    search = () if by_name is not None else tuple(where)

    def __getattr__(name: str) -> Any:
        if name in exported:
            modules = (by_name[name],) if by_name is not None and name in by_name else search
            for module_name in modules:
                value = getattr(importlib.import_module(module_name), name, _MISSING)
                if value is not _MISSING:
                    namespace[name] = value
                    return value
        if importlib.util.find_spec(f"{package}.{name}") is not None:
            return importlib.import_module(f"{package}.{name}")
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__() -> list[str]:
        return sorted(set(namespace) | exported)

    return __getattr__, __dir__
