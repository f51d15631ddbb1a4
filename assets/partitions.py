"""The `action` partitions of the Dagster instance of a data directory, without the graph.

`pbd import` and `pbd events append` register a store's new actions as partitions when they
commit (so the UI lists them before the sensor's next tick); importing `assets.definitions` for
that would load every asset module and their libraries (scipy.stats, matplotlib, rerun: some
6 s of CPU on this machine) to write one row of the instance's SQLite. This module needs only
Dagster's instance and the store. `assets.definitions` re-exports these names.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING

from pipelines.paths import dagster_home, resolve_data_dir

if TYPE_CHECKING:
    import dagster as dg

    from pipelines.store.location import S3Location

__all__ = ["ACTION_PARTITIONS_NAME", "instance_for", "register_partitions", "sync_partitions"]

ACTION_PARTITIONS_NAME = "action"  # (the definition's `name` is typed optional)


def instance_for(data_dir: str | os.PathLike[str] | S3Location | None = None) -> dg.DagsterInstance:
    """The persistent Dagster instance of the data directory (`pipelines.paths.dagster_home`)."""
    import dagster as dg

    home = dagster_home(data_dir)
    home.mkdir(parents=True, exist_ok=True)
    return dg.DagsterInstance.from_config(str(home))


def register_partitions(instance: dg.DagsterInstance, actions: Sequence[str]) -> list[str]:
    """Add the actions the instance does not know yet as `action` partitions; return them."""
    known = set(instance.get_dynamic_partitions(ACTION_PARTITIONS_NAME))
    new = [a for a in dict.fromkeys(actions) if a not in known]
    if new:
        instance.add_dynamic_partitions(ACTION_PARTITIONS_NAME, new)
    return new


def sync_partitions(data_dir: str | os.PathLike[str] | S3Location | None = None) -> list[str]:
    """Register every action of the store at `data_dir` as a partition of its Dagster instance
    (called when events arrive: `pbd import`, `pbd events append`, `pbd materialize`), so the UI
    lists them before the sensor's next tick. Returns the actions added."""
    from pipelines.resources import EventStoreResource

    store = EventStoreResource(data_dir=str(resolve_data_dir(data_dir).resolve()))
    with instance_for(data_dir) as instance:
        return register_partitions(instance, store.action_ids())
