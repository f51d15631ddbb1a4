"""What the layers above hand in, as Protocols (structural: any object with these methods fits).

- `Reachability`: one robot's reachability engine. For an arm ("right" / "left") and (N, 7)
  base-frame poses (x, y, z, qx, qy, qz, qw), a `ReachAnswer`: which poses are reachable, a joint
  solution per pose (NaN rows where unreachable) and, when the engine gives them, the reasons.
  `robots.reachability.EngineReachability` is the batched IK engine;
  `pipelines.resources.RobotsResource.reachability(robot)` the Dagster resource's; the tests'
  ball robot (`tests/assets/conftest.py`) stands in for both.
- `EventStore`: the event log (append a batch, read events in seq order, the head seq).
  `pipelines.store.Store` (Parquet on disk) and `pipelines.store.MemoryStore` are the two.

Pure: no I/O here; the protocols only name the methods.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from pbd_model.errors import ValidationError
from pbd_model.events import RecordedEvent

__all__ = ["EventStore", "ReachAnswer", "Reachability"]


@dataclass(frozen=True, slots=True)
class ReachAnswer:
    """The answer of a `Reachability` for N poses of one arm.

    Attributes:
        reachable: (N,) bool.
        joints: (N, dof) float [rad] a joint solution per pose, NaN rows where unreachable
            (dof 0 for an engine without joints, e.g. the tests' ball robot).
        reasons: per pose, why it is not reachable ("" when it is), or None when the engine
            does not say.

    Raises:
        ValidationError: lengths that differ.
    """

    reachable: NDArray[np.bool_]
    joints: NDArray[np.float64]
    reasons: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        n = len(self.reachable)
        if len(self.joints) != n or (self.reasons is not None and len(self.reasons) != n):
            raise ValidationError(
                f"ReachAnswer: reachable has {n} rows, joints {len(self.joints)}, "
                f"reasons {None if self.reasons is None else len(self.reasons)}: must be equal"
            )


@runtime_checkable
class Reachability(Protocol):
    """One robot's reachability: arm and (N, 7) base-frame poses -> `ReachAnswer`."""

    def reach(self, arm: str, poses: NDArray[np.float64]) -> ReachAnswer: ...


@runtime_checkable
class EventStore(Protocol):
    """The append-only event log (`pipelines.store.Store`, `MemoryStore`)."""

    def append(self, items: Sequence[Any], expected_version: Any = None, *,  # Envelope | Event
               labels: Sequence[str] | None = None) -> Any: ...

    def read(self, event_type: str | None = None, stream: str | None = None,
             as_of: int | None = None) -> list[RecordedEvent]: ...

    def head(self) -> int: ...

