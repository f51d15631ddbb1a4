"""Which ids exist: the check that an event only references ids created before it.

`ReferenceIndex` is the pure state machine the store keeps beside the log (rebuilt from the log
on open). Rules, per event type's `creates` / `references`:
- a referenced id must have been created earlier (in the log or earlier in the same batch);
  an optional (null) reference is not checked;
- a created id must be new, except scenes (a scene may be observed again);
- steps are per demonstration: `DemonstrationStarted` with a parent copies the parent's steps,
  `StepRecorded` / `StepDuplicated` add one, `StepDeleted` removes one; `StepsReordered` must list
  exactly the arm's current steps; a `step` frame names a step of the same arm; a `previous`
  frame in `StepRecorded` needs an earlier step on that arm; the last step cannot be deleted.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from operator import attrgetter
from typing import cast

from pbd_model.events.base import EVENT_TYPES, EntityKind, Event
from pbd_model.events.demonstration import DemonstrationStarted, StepRecorded
from pbd_model.events.edits import StepDeleted, StepDuplicated, StepsReordered

__all__ = ["ReferenceIndex", "ReferenceProblem", "ReferenceStaging"]

_REPEATABLE = frozenset({EntityKind.SCENE})
_RECORDED_FIELDS = attrgetter("demo_id", "step_id", "arm", "frame", "frame_step_id")
_STEP_TYPES = (DemonstrationStarted, StepRecorded, StepDuplicated, StepDeleted)


def _is_simple(cls: type[Event]) -> bool:
    """Its creates/references are single non-step ids and it has no extra rule."""
    return cls not in (*_STEP_TYPES, StepsReordered) and all(
        k is not EntityKind.STEP and len(f) == 1 for k, f in (*cls.creates, *cls.references))


@dataclass(frozen=True, slots=True)
class ReferenceProblem:
    """Event number `index` of the batch breaks a reference rule."""

    index: int
    field: str
    value: object
    rule: str


@dataclass(slots=True)
class _Overlay:
    ids: dict[EntityKind, set[str]] = field(default_factory=dict)
    steps: dict[str, dict[str, str]] = field(default_factory=dict)


ReferenceStaging = _Overlay  # what `ReferenceIndex.check` stages and `commit` applies


class ReferenceIndex:
    """The set of ids created so far, per kind, and each demonstration's steps (id -> arm)."""

    __slots__ = ("_ids", "_steps")

    def __init__(self) -> None:
        self._ids: dict[EntityKind, set[str]] = {k: set() for k in EntityKind if k is not EntityKind.STEP}
        self._steps: dict[str, dict[str, str]] = {}

    def __contains__(self, item: tuple[EntityKind, str]) -> bool:
        kind, key = item
        return key in self._ids[kind]

    def steps_of(self, demo_id: str) -> dict[str, str]:
        """The demonstration's current steps (id -> arm), a copy."""
        return dict(self._steps.get(demo_id, {}))

    def check(self, events: Sequence[Event]) -> tuple[list[ReferenceProblem], _Overlay]:
        """Check a batch in order, without changing the index.

        Returns:
            The problems (empty when the batch is valid) and the staged changes for `commit`.
        """
        ov = _Overlay()
        problems: list[ReferenceProblem] = []
        i, n = 0, len(events)
        while i < n:  # runs of one type: bulk paths for the common ones, else event by event
            cls = type(events[i])
            j = i + 1
            while j < n and type(events[j]) is cls:
                j += 1
            if cls is StepRecorded:  # (so is every event of the run: grouped by type above)
                problems.extend(self._recorded_run(i, cast("Sequence[StepRecorded]", events[i:j]), ov))
            elif _is_simple(cls):
                problems.extend(self._simple_run(i, events[i:j], ov))
            else:
                for k in range(i, j):
                    problems.extend(self._apply(k, events[k], ov, check=True))
            i = j
        return problems, ov

    def _simple_run(self, start: int, run: Sequence[Event], ov: _Overlay) -> list[ReferenceProblem]:
        """A run of a type whose ids are not steps: set operations instead of per-event checks."""
        out: list[ReferenceProblem] = []
        cls = type(run[0])
        for kind, (f,) in cls.references:
            values = [getattr(e, f) for e in run]
            missing = {v for v in set(values) if v is not None and not self._has(kind, v, ov)}
            out += [ReferenceProblem(start + k, f, v, f"no {kind} with this id exists")
                    for k, v in enumerate(values) if v in missing]
        if out:
            return out
        for kind, (f,) in cls.creates:
            values = [getattr(e, f) for e in run]
            seen: set[str] = set()
            for k, v in enumerate(values):
                if kind not in _REPEATABLE and (v in seen or self._has(kind, v, ov)):
                    out.append(ReferenceProblem(start + k, f, v, f"{kind} already exists"))
                seen.add(v)
            if not out:
                ov.ids.setdefault(kind, set()).update(values)
        return out

    def _recorded_run(self, start: int, run: Sequence[StepRecorded], ov: _Overlay) -> list[ReferenceProblem]:
        """A run of StepRecorded (the bulk of a recorded study): set operations over its columns
        when the run is valid and has no `step` frame; else (or to name the problems) the event
        by event check of `_recorded_loop`, which gives the same result."""
        demos, steps, arms, frames, frame_steps = map(list, zip(*map(_RECORDED_FIELDS, run),
                                                                  strict=True))
        n = len(run)
        if frame_steps.count(None) != n:
            return self._recorded_loop(start, run, ov)
        udemos = set(demos)
        if not all(self._has(EntityKind.DEMONSTRATION, d, ov) for d in udemos):
            return self._recorded_loop(start, run, ov)
        pairs = list(zip(demos, steps, strict=True))
        have = {d: self._steps_ro(d, ov) for d in udemos}
        if len(set(pairs)) != n or any(s in have[d] for d, s in pairs if have[d]):
            return self._recorded_loop(start, run, ov)
        if "previous" in frames:  # needs an earlier step on its arm: in the log or the run
            arms_of = {d: set(h.values()) for d, h in have.items()}
            keyed = list(zip(demos, arms, strict=True))
            first = dict(zip(reversed(keyed), range(n - 1, -1, -1), strict=True))  # first per (demo, arm)
            for k, f in enumerate(frames):
                if f == "previous" and arms[k] not in arms_of[demos[k]] and first[keyed[k]] >= k:
                    return self._recorded_loop(start, run, ov)
        rw = {d: self._steps_rw(d, ov) for d in udemos}
        for d, s, a in zip(demos, steps, arms, strict=True):
            rw[d][s] = a
        return []

    def _recorded_loop(self, start: int, run: Sequence[StepRecorded], ov: _Overlay) -> list[ReferenceProblem]:
        """`_recorded_run` event by event (every problem named; valid steps staged)."""
        out: list[ReferenceProblem] = []
        for k, e in enumerate(run):
            demo = e.demo_id
            if not self._has(EntityKind.DEMONSTRATION, demo, ov):
                rule = "no demonstration with this id exists"
                out.append(ReferenceProblem(start + k, "demo_id", demo, rule))
                continue
            steps = self._steps_rw(demo, ov)
            if e.step_id in steps:
                out.append(ReferenceProblem(start + k, "step_id", e.step_id,
                                            f"step already exists in demonstration {demo!r}"))
                continue
            if e.frame_step_id is not None and steps.get(e.frame_step_id) != e.arm:
                rule = (f"no step {e.frame_step_id!r} in demonstration {demo!r}"
                        if e.frame_step_id not in steps else f"must be a step of the same arm ({e.arm})")
                out.append(ReferenceProblem(start + k, "frame_step_id", e.frame_step_id, rule))
                continue
            if e.frame == "previous" and e.arm not in steps.values():
                out.append(ReferenceProblem(start + k, "frame", "previous",
                                            f"no earlier step on the {e.arm} arm to be relative to"))
                continue
            steps[e.step_id] = e.arm
        return out

    def commit(self, staged: _Overlay) -> None:
        """Make the staged changes of a checked batch permanent (after it is durable)."""
        for kind, ids in staged.ids.items():
            self._ids[kind] |= ids
        self._steps.update(staged.steps)

    def add_rows(self, rows: Iterable[tuple[str, dict]]) -> None:
        """Fold log rows given as (event_type, {field: value}) in seq order (the store's
        catch-up path: no checks, no event objects; only the fields named in `creates`,
        `references` and the step rules are needed)."""
        for event_type, row in rows:
            cls = EVENT_TYPES[event_type]
            for kind, fields in cls.creates:
                if kind is not EntityKind.STEP and row.get(fields[0]) is not None:
                    self._ids[kind].add(row[fields[0]])
            if cls is DemonstrationStarted:
                parent = row.get("parent_demo_id")
                self._steps[row["demo_id"]] = dict(self._steps.get(parent, {})) if parent else {}
            elif cls is StepRecorded:
                self._steps.setdefault(row["demo_id"], {})[row["step_id"]] = row["arm"]
            elif cls is StepDuplicated:
                steps = self._steps.setdefault(row["demo_id"], {})
                steps[row["new_step_id"]] = steps.get(row["step_id"], "right")
            elif cls is StepDeleted:
                self._steps.get(row["demo_id"], {}).pop(row["step_id"], None)

    @staticmethod
    def fields_needed(event_type: str) -> tuple[str, ...]:
        """The payload fields `add_rows` reads for this type (empty: the type changes nothing)."""
        cls = EVENT_TYPES[event_type]
        names = [f for kind, fs in cls.creates for f in fs]
        if cls in _STEP_TYPES:
            names += [f for f in ("demo_id", "parent_demo_id", "step_id", "new_step_id", "arm")
                      if f in {c.name for c in cls.columns}]
        return tuple(dict.fromkeys(names))

    def add(self, events: Iterable[Event]) -> None:
        """Fold events already in the log (no checks: the log is the truth)."""
        ov = _Overlay()
        for e in events:
            self._apply(0, e, ov, check=False)
        self.commit(ov)

    # ------------------------------------------------------------------ internals

    def _has(self, kind: EntityKind, key: str, ov: _Overlay) -> bool:
        return key in self._ids[kind] or key in ov.ids.get(kind, ())

    def _steps_rw(self, demo: str, ov: _Overlay) -> dict[str, str]:
        s = ov.steps.get(demo)
        if s is None:
            s = ov.steps[demo] = dict(self._steps.get(demo, {}))
        return s

    def _steps_ro(self, demo: str, ov: _Overlay) -> dict[str, str]:
        s = ov.steps.get(demo)
        return s if s is not None else self._steps.get(demo, {})

    def _apply(self, i: int, e: Event, ov: _Overlay, *, check: bool) -> list[ReferenceProblem]:
        out: list[ReferenceProblem] = []
        if check:
            for kind, fields in e.references:
                values = [getattr(e, f) for f in fields]
                if any(v is None for v in values):
                    continue
                if kind is EntityKind.STEP:
                    demo, steps = values[0], values[1]
                    have = self._steps_ro(demo, ov)
                    for s in steps if isinstance(steps, tuple) else (steps,):
                        if s not in have:
                            rule = f"no step {s!r} in demonstration {demo!r}"
                            out.append(ReferenceProblem(i, fields[1], s, rule))
                elif not self._has(kind, values[0], ov):
                    out.append(ReferenceProblem(i, fields[0], values[0], f"no {kind} with this id exists"))
            if out:
                return out
            out.extend(self._rules(i, e, ov))
            for kind, fields in e.creates:
                if kind is EntityKind.STEP:
                    demo, s = (getattr(e, f) for f in fields)
                    if s in self._steps_ro(demo, ov):
                        rule = f"step already exists in demonstration {demo!r}"
                        out.append(ReferenceProblem(i, fields[1], s, rule))
                elif kind not in _REPEATABLE and self._has(kind, getattr(e, fields[0]), ov):
                    value = getattr(e, fields[0])
                    out.append(ReferenceProblem(i, fields[0], value, f"{kind} already exists"))
            if out:
                return out
        for kind, fields in e.creates:
            if kind is not EntityKind.STEP:
                ov.ids.setdefault(kind, set()).add(getattr(e, fields[0]))
        if isinstance(e, DemonstrationStarted):
            parent = self._steps_ro(e.parent_demo_id, ov) if e.parent_demo_id else {}
            ov.steps[e.demo_id] = dict(parent)
        elif isinstance(e, StepRecorded):
            self._steps_rw(e.demo_id, ov)[e.step_id] = e.arm
        elif isinstance(e, StepDuplicated):
            steps = self._steps_rw(e.demo_id, ov)
            steps[e.new_step_id] = steps.get(e.step_id, "right")
        elif isinstance(e, StepDeleted):
            self._steps_rw(e.demo_id, ov).pop(e.step_id, None)
        return out

    def _rules(self, i: int, e: Event, ov: _Overlay) -> list[ReferenceProblem]:
        if isinstance(e, StepsReordered):
            arm_steps = {s for s, a in self._steps_ro(e.demo_id, ov).items() if a == e.arm}
            missing = sorted(arm_steps - set(e.step_ids))
            if missing:
                return [ReferenceProblem(i, "step_ids", list(e.step_ids),
                                         f"must list every {e.arm}-arm step; missing {missing}")]
            extra = sorted(set(e.step_ids) - arm_steps)
            if extra:
                return [ReferenceProblem(i, "step_ids", list(e.step_ids),
                                         f"steps {extra} are not on the {e.arm} arm")]
        steps = self._steps_ro(getattr(e, "demo_id", ""), ov)
        frame_step = getattr(e, "frame_step_id", None)
        if frame_step is not None:
            arm = e.arm if isinstance(e, StepRecorded) else steps.get(getattr(e, "step_id", ""))
            if steps.get(frame_step) != arm:
                return [ReferenceProblem(i, "frame_step_id", frame_step,
                                         f"must be a step of the same arm ({arm})")]
        if isinstance(e, StepRecorded) and e.frame == "previous" and e.arm not in steps.values():
            return [ReferenceProblem(i, "frame", "previous",
                                     f"no earlier step on the {e.arm} arm to be relative to")]
        if isinstance(e, StepDeleted) and set(steps) == {e.step_id}:
            return [ReferenceProblem(i, "step_id", e.step_id,
                                     "the last step of a demonstration cannot be deleted")]
        return []
