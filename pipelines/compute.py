"""Where the heavy assets compute: in this process, or on Dask (`distributed`).

`DaskResource` is a Dagster resource the reachability matrix asset (`assets.defs.
reachability_matrix`, both `reachability` and `step_reachability`) opens a Dask client from.

Why a client resource inside the asset and not the `dagster-dask` executor: the executor runs
each Dagster *step* (one op, here one asset over all its action partitions) as one Dask task,
so the matrix of an action would still be one task on one worker; the work that grows with the
crowd is inside that step (demonstrations x test scenarios), and only the asset knows how to
split it (by action and by batches of whole demonstrations, `assets.matrix.plan_tasks`) and
reduce the parts again. The other assets are small and wait on the matrix, and the graph runs
in one process (`assets.definitions`: the in-process executor, so no Dagster process per step).
So the asset submits its tasks to Dask itself, through this resource, and the rest of the graph
is untouched: one Dask integration, at the one place that needs it.

Configuration (`address`, or `$PBD_DASK` through `DaskResource.from_env`):
- "" (default): no Dask; the asset computes in this process.
- "local" or "local:N": a `distributed.LocalCluster` of N worker processes (default 2), one
  thread each, started when the asset runs and closed when it is done (no dashboard, no port
  but the loopback ones it picks; nothing outlives the run).
- "tcp://HOST:PORT" (or tls://, ws://...): the scheduler of a running cluster; its workers
  must import this project (same code, same venv) — nothing is shipped or downloaded.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import dagster as dg

from pbd_model.errors import PbdError, ValidationError

__all__ = ["DASK_ENV", "DEFAULT_LOCAL_WORKERS", "DaskResource", "DaskUnavailable", "parse_dask"]

DASK_ENV = "PBD_DASK"
DEFAULT_LOCAL_WORKERS = 2
_SCHEMES = ("tcp://", "tls://", "ws://", "wss://", "inproc://", "ucx://")


class DaskUnavailable(PbdError):
    """The configured Dask scheduler could not be reached (the message names the address)."""


def parse_dask(value: str | None) -> tuple[str, int | str | None]:
    """("off", None), ("local", N workers) or ("address", scheduler address) of a setting.

    Raises:
        ValidationError: a value that is none of these (named).
    """
    v = (value or "").strip()
    if v in ("", "0", "off", "no", "false"):
        return "off", None
    if v == "local":
        return "local", DEFAULT_LOCAL_WORKERS
    if v.startswith("local:"):
        n = v.removeprefix("local:")
        if not n.isdigit() or int(n) < 1:
            raise ValidationError.from_problems(
                DASK_ENV, [("dask", value, "local:N needs N >= 1 worker processes")])
        return "local", int(n)
    if v.startswith(_SCHEMES) and len(v) > v.index("://") + 3:
        return "address", v
    raise ValidationError.from_problems(
        DASK_ENV, [("dask", value, "expected '', 'local', 'local:N' or a scheduler address tcp://HOST:PORT")])


class DaskResource(dg.ConfigurableResource):
    """Dask for the matrix asset (see the module docstring).

    Attributes:
        address: "" (in this process), "local", "local:N" or a scheduler address.
        threads_per_worker: threads of each local worker process (1: the engine uses two
            threads of its own per call).
        processes: local workers as processes (False: threads of this process; tests).
    """

    address: str = ""
    threads_per_worker: int = 1
    processes: bool = True
    connect_timeout_s: float = 30.0

    @classmethod
    def from_env(cls) -> DaskResource:
        """The resource of `$PBD_DASK` (validated)."""
        value = os.environ.get(DASK_ENV, "")
        parse_dask(value)
        return cls(address=value)

    @property
    def enabled(self) -> bool:
        return parse_dask(self.address)[0] != "off"

    def describe(self) -> str:
        kind, arg = parse_dask(self.address)
        if kind == "off":
            return "in process"
        return f"Dask LocalCluster of {arg} workers" if kind == "local" else f"Dask scheduler {arg}"

    @contextmanager
    def client(self) -> Iterator[Any]:
        """A `distributed.Client` (None when Dask is off), closed (and its local cluster with
        it) on exit."""
        kind, arg = parse_dask(self.address)
        if kind == "off":
            yield None
            return
        from distributed import Client, LocalCluster

        if kind == "address":
            try:
                client = Client(str(arg), timeout=f"{self.connect_timeout_s}s")
            except (OSError, TimeoutError) as err:
                raise DaskUnavailable(
                    f"Dask scheduler {arg} ({DASK_ENV}) not reachable within {self.connect_timeout_s:g} s: "
                    f"{err}") from err
            with client:
                yield client
            return
        # the loopback interface only (worker processes talk TCP; threads in-process)
        with LocalCluster(
            n_workers=int(arg or DEFAULT_LOCAL_WORKERS),
            threads_per_worker=self.threads_per_worker,
            processes=self.processes,
            # None turns the dashboard off (documented; the signature says str from its default)
            dashboard_address=None,  # type: ignore[arg-type]
            host="127.0.0.1" if self.processes else None,  # (None: LocalCluster's default)
        ) as cluster, Client(cluster) as client:
            yield client
