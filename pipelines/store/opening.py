"""One way to open the data directory's event log, local or on an object store.

`open_store("data")` is the local `Store`; `open_store("s3://bucket/prefix")` the
`ObjectStore` (same API: append, read, read_table, head, version, files, close). A malformed
URL raises `ObjectStoreError` (exit 2) naming it.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, overload

from pipelines.store.location import S3Location, parse_location

if TYPE_CHECKING:
    from pipelines.store.log import Store
    from pipelines.store.objectlog import ObjectStore

__all__ = ["open_store"]


@overload
def open_store(data: S3Location, **kwargs) -> ObjectStore: ...
@overload
def open_store(data: str | os.PathLike[str] | S3Location, **kwargs) -> Store | ObjectStore: ...
def open_store(data: str | os.PathLike[str] | S3Location, **kwargs) -> Store | ObjectStore:
    """The event log at `data` (a folder, or an `s3://` URL / `S3Location`)."""
    where = data if isinstance(data, S3Location) else parse_location(data)
    if isinstance(where, S3Location):
        from pipelines.store.objectlog import ObjectStore

        kwargs.pop("lock_timeout_s", None)
        return ObjectStore(where, **kwargs)
    from pipelines.store.log import Store

    return Store(Path(where), **kwargs)
