"""Researcher side: the seeds in the log, and publishing a study (seeds, test scenarios, settings)."""

from __future__ import annotations

import json
import secrets
from collections.abc import Mapping
from typing import Any

import numpy as np

from pbd.web.errors import ApiError
from pbd.web.learner import default_settings
from pbd.web.model import (
    landmark_poses,
    pose_kw,
)
from pbd.web.shared import StateFields
from pbd_model.events import (
    ActorKind,
    DemonstrationCompleted,
    DemonstrationStarted,
    Envelope,
    EventValidationError,
    LandmarksObserved,
    ScenarioSampled,
    StepRecorded,
    StudyDefined,
    StudyPublished,
)
from pbd_model.events.words import FrameKind, Gripper, Provider, Purpose

__all__ = ["Publishing"]


class Publishing(StateFields):
    """Mixed into `pbd.web.state.WebState` (uses its read models, lock and `_append`)."""

    # ------------------------------------------------------------------ researcher side

    def seeds_available(self) -> list[dict[str, Any]]:
        """Seeds in the log (local-user demonstrations without a parent), with their test counts."""
        out = []
        for d in self.proj.demonstrations.values():
            if d.provider != "local_user" or d.parent_demo_id or d.demonstration is None:
                continue
            tests = sum(
                1 for s in self.proj.scenarios.values() if s.purpose == "test" and s.action_id == d.action_id
            )
            out.append(
                {
                    "demo_id": d.demo_id,
                    "action_id": d.action_id,
                    "study_id": d.study_id,
                    "steps": len(d.demonstration.all_steps),
                    "tests": tests,
                }
            )
        return out

    def publish(self, spec: Mapping[str, Any]) -> str:
        """Publish a study (validated `spec`, see `routes.admin`); returns its id."""
        from pipelines.simulate.seeds import builtin_seeds

        with self.lock:
            study_id = spec.get("study_id") or f"web-{secrets.token_hex(4)}"
            if study_id in self.proj.studies:
                raise ApiError(409, "study_id", study_id, "a study with this id exists")
            now = self.clock()
            items: list = [
                (
                    StudyDefined(
                        study_id=study_id,
                        name=spec["name"],
                        robot="pr2",
                        source="pbd serve (crowd task on the web)",
                        simulated=False,
                        description=spec.get("description", ""),
                    ),
                    f"web:s:{study_id}:defined",
                )
            ]
            seed_ids: list[str] = list(spec.get("seed_demo_ids") or [])
            new_seeds: dict[str, Any] = {}
            if spec.get("builtin"):
                for sd in builtin_seeds():
                    demo_id = f"{study_id}/action{sd.action}/seed"
                    scene = f"{demo_id}/scene"
                    ar = sd.arrays
                    items.append(
                        (
                            LandmarksObserved(
                                scene_id=scene,
                                landmarks=landmark_poses(ar.landmark_ids, sd.landmark_dims, sd.scene_poses),
                                study_id=study_id,
                            ),
                            f"web:s:{scene}",
                        )
                    )
                    items.append(
                        (
                            DemonstrationStarted(
                                demo_id=demo_id,
                                action_id=f"{study_id}/action{sd.action}",
                                robot="pr2",
                                provider=Provider.LOCAL_USER,
                                scene_id=scene,
                                study_id=study_id,
                            ),
                            f"web:s:{demo_id}:started",
                        )
                    )
                    for j, step in enumerate(ar.step_ids):
                        f = ar.frame_landmark[j]
                        jt = sd.joints[j]
                        items.append(
                            (
                                StepRecorded(
                                    demo_id=demo_id,
                                    step_id=step,
                                    arm=ar.arm_names[ar.arm[j]],
                                    frame=FrameKind.LANDMARK if f >= 0 else FrameKind.BASE,
                                    frame_landmark_id=ar.landmark_ids[f] if f >= 0 else None,
                                    **pose_kw(ar.local[j]),
                                    gripper=Gripper.CLOSED if sd.grippers[j] else Gripper.OPEN,
                                    joint_angles=tuple(float(v) for v in jt)
                                    if np.isfinite(jt).all()
                                    else None,
                                ),
                                f"web:s:{demo_id}/{step}",
                            )
                        )
                    items.append((DemonstrationCompleted(demo_id=demo_id), f"web:s:{demo_id}:completed"))
                    seed_ids.append(demo_id)
                    new_seeds[demo_id] = sd
            if not seed_ids:
                raise ApiError(400, "seed_demo_ids", [], "choose at least one seed (or the built-in seeds)")
            known = {s["demo_id"]: s for s in self.seeds_available()}
            for sid in seed_ids:
                if sid not in known and sid not in new_seeds:
                    raise ApiError(400, "seed_demo_ids", sid, "no such seed demonstration in the log")
            # test scenarios: those of the seed's action in the log, else drawn now (purpose test)
            settings: dict[str, Any] = {}
            rng_seed = int(spec.get("random_seed", secrets.randbelow(2**31)))
            for k, sid in enumerate(seed_ids):
                s = default_settings(rng_seed + k, **self._pool_size())
                settings[sid] = s.as_record()
                has_tests = sid in known and known[sid]["tests"] > 0
                if not has_tests:
                    items += self._draw_tests(study_id, sid, new_seeds.get(sid), rng_seed + 1000 + k)
            try:
                items.append(
                    (
                        StudyPublished(
                            study_id=study_id,
                            platform=spec["platform"],
                            seed_demo_ids=tuple(seed_ids),
                            tasks_per_action=int(spec["tasks_per_action"]),
                            confidence_scale=spec["confidence_scale"],
                            completion_code=spec["completion_code"],
                            sampler_settings_json=json.dumps(settings),
                            source_study_id=spec.get("source_study_id"),
                        ),
                        f"web:s:{study_id}:published",
                    )
                )
            except EventValidationError as err:
                f, v, r = err.problems[0]
                raise ApiError(400, f, v, r) from None
            envs = [Envelope(ev, eid, now, ActorKind.LOCAL_USER, "researcher") for ev, eid in items]
            try:
                self.store.append(envs)
            except EventValidationError as err:
                f, v, r = err.problems[0] if err.problems else ("body", None, str(err))
                raise ApiError(400, f, v, r) from None
            self.load()
            return study_id

    def _pool_size(self) -> dict[str, int]:
        out = {}
        if self.per_level is not None:
            out["per_level"] = self.per_level
        if self.max_draws is not None:
            out["max_draws"] = self.max_draws
        return out

    def _draw_tests(self, study_id: str, seed_id: str, builtin, rng_seed: int) -> list:
        """Test scenarios for a seed without any: the prior and discard rules, another stream."""
        from pbd_model.crowd import SeedArrays
        from pbd_model.queries import sample_pool

        if builtin is not None:
            arrays, dims, action_id = (
                builtin.arrays,
                builtin.landmark_dims,
                f"{study_id}/action{builtin.action}",
            )
        else:
            seed = self.proj.demonstration(seed_id)
            arrays = SeedArrays.from_demonstration(seed, self.oracle.arm_names)
            dims = np.array([seed.landmark(lid).dims for lid in arrays.landmark_ids]).reshape(-1, 3)
            action_id = self.proj.demonstrations[seed_id].action_id
        per = max(2, (self.per_level or 40) // 2)
        s = default_settings(
            rng_seed, per_level=per, **({"max_draws": self.max_draws} if self.max_draws else {})
        )
        levels = range(1, max(2, min(arrays.n_steps, 6)))
        pool = sample_pool(arrays, dims, s, self.oracle, levels, per, s.generator())
        out = []
        for i in range(pool.size):
            tid = f"{study_id}/{seed_id.rsplit('/', 2)[-2] if '/' in seed_id else seed_id}/test/{i}"
            out.append(
                (
                    ScenarioSampled(
                        scenario_id=tid,
                        action_id=action_id,
                        purpose=Purpose.TEST,
                        landmarks=landmark_poses(arrays.landmark_ids, dims, pool.landmark_poses[i]),
                        sampler="uniform-table",
                        sampler_settings_json=json.dumps({**s.as_record(), "candidate": i}),
                        seed=rng_seed,
                        seed_demo_id=seed_id,
                        difficulty=int(pool.difficulty[i]),
                        unreachable_step_ids=tuple(
                            np.asarray(arrays.step_ids)[~pool.seed_reachable[i]].tolist()
                        ),
                        study_id=study_id,
                    ),
                    f"web:s:{tid}",
                )
            )
        return out
