"""The part of `pbd.web.state.WebState` that its mixins (`Entry`, `Publishing`, `WorkerWrites`,
`EditorWrites`) use, declared once for the type checker: the read models, the lock, the clock,
`_append`, `_submit` / `_settle`, the worker request helpers.

`WebState.__init__` and `WebState.load` set every attribute; nothing here exists at run time
(annotations only, and method signatures behind `TYPE_CHECKING`).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping
from datetime import datetime
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pbd.web.model import SessionRt, StudyRt, TaskRt
    from pbd.web.reach import StepChecker
    from pbd.web.state import _Write
    from pbd_model.action import Demonstration
    from pbd_model.events import ActorKind, Event, RecordedEvent
    from pbd_model.projection import Projection

__all__ = ["StateFields"]


class StateFields:
    """Annotations of `WebState`'s attributes, the base of its mixins."""

    store: Any  # a pipelines.store.Store or MemoryStore
    checker: StepChecker
    oracle: Any  # the batched reachability engine (pipelines.simulate.oracle)
    clock: Callable[[], datetime]
    per_level: int | None
    max_draws: int | None
    lock: threading.RLock
    proj: Projection
    head: int
    versions: dict[str, int]
    studies: dict[str, StudyRt]
    sessions: dict[str, SessionRt]
    tokens: dict[str, str]
    tasks: dict[str, TaskRt]
    fix_task: dict[str, str]
    seen: set[str]
    previews: dict[str, SessionRt]
    preview_tasks: dict[str, TaskRt]

    if TYPE_CHECKING:

        def load(self) -> None: ...

        def demo_of(self, t: TaskRt) -> Demonstration: ...

        def _append(
            self,
            items: list[tuple[Event, str, ActorKind, str, datetime | None]],
            expected: Mapping[str, int] | None = None,
        ) -> list[RecordedEvent]: ...

        def _submit(
            self,
            items: list[tuple[Event, str, ActorKind, str, datetime | None]],
            expected: Mapping[str, int] | None = None,
        ) -> _Write: ...

        def _settle(self, w: _Write) -> list[RecordedEvent]: ...

        def behind(self) -> bool: ...

        def catch_up(self) -> None: ...

        def _cid(self, body: Mapping[str, Any]) -> str: ...

        def _worker_clock(self, body: Mapping[str, Any]) -> datetime | None: ...
