"""What makes a `pbd sql` connection read-only and how it names derived tables, shared by the
local catalog (`catalog`) and the object-store one (`objectcatalog`)."""

from __future__ import annotations

import re

import duckdb

__all__ = ["derived_name", "lock_down"]

_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def derived_name(stem: str, taken) -> str:
    name = re.sub(r"[^A-Za-z0-9_]", "_", stem)
    if not _IDENT.match(name) or name in taken:
        name = f"derived_{name}"
    return name


def lock_down(con: duckdb.DuckDBPyConnection) -> duckdb.DuckDBPyConnection:
    """Turn off every file access of `con` for good (registered Arrow data stays readable), and
    DuckDB's progress bar (it prints to stdout, into `pbd sql --format csv > file`)."""
    con.execute("SET enable_progress_bar = false")
    con.execute("SET enable_external_access = false")
    con.execute("SET lock_configuration = true")
    return con
