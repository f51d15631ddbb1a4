from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pbd_model import geometry
from pbd_model.crowd import EditParameters, GestureKind, SeedArrays, simulate_fixes
from pbd_model.errors import ValidationError

from .factories import SHOULDERS, scenarios, shell_oracle, toy_seed


def _run(seed: int, params: EditParameters | None = None, n: int = 200):
    rng = np.random.default_rng(seed)
    lm = scenarios(n, np.random.default_rng(99))
    return lm, simulate_fixes(
        toy_seed(), lm, rng.standard_normal(n), shell_oracle, SHOULDERS, params or EditParameters(), rng
    )


def test_fixes_are_reproducible_from_the_generator_seed():
    _, a = _run(3)
    _, b = _run(3)
    _, c = _run(4)
    assert np.array_equal(a.local, b.local) and np.array_equal(a.gestures.local, b.gestures.local)
    assert not np.array_equal(a.local, c.local)


def test_reported_reachability_is_the_oracles_answer_for_the_fixed_poses():
    lm, fx = _run(1)
    seed = toy_seed()
    absolute = fx.local.copy()
    rel = seed.frame_landmark >= 0
    absolute[:, rel] = geometry.compose(lm[:, seed.frame_landmark[rel]], fx.local[:, rel])
    again = shell_oracle(np.tile(seed.arm, len(lm)), absolute.reshape(-1, 7)).reshape(fx.reachable.shape)
    assert np.array_equal(again, fx.reachable)
    assert fx.complete.any() and (fx.difficulty > 0).any()


def test_replaying_the_gesture_log_on_the_seed_gives_the_fix():
    _, fx = _run(2)
    seed = toy_seed()
    local = np.broadcast_to(seed.local, fx.local.shape).copy()
    g = fx.gestures
    for r in g.sorted_rows():  # test oracle: a plain loop replays each gesture
        local[g.task[r], g.step[r]] = g.local[r]
    assert np.allclose(local, fx.local, atol=1e-12)
    moved_by_log = np.zeros_like(fx.moved)
    moved_by_log[g.task, g.step] = True
    assert np.array_equal(moved_by_log, fx.moved)


def test_nothing_is_edited_where_the_seed_is_already_reachable_and_nudges_are_off():
    params = dataclasses.replace(EditParameters(), p_other=0.0)
    _, fx = _run(5, params)
    easy = fx.difficulty == 0
    assert easy.any()
    assert not fx.moved[easy].any()


def test_a_worker_who_always_gives_up_leaves_every_unreachable_marker():
    params = dataclasses.replace(EditParameters(), give_up_logit=20.0, p_approach=0.0, p_other=0.0)
    _, fx = _run(6, params)
    hard = fx.difficulty > 0
    assert fx.gave_up[hard].all() and not fx.complete[hard].any()
    assert not fx.moved.any()


def test_drags_head_for_the_shoulder_and_make_markers_reachable():
    params = dataclasses.replace(
        EditParameters(), give_up_logit=-20.0, direction_noise=0.0, p_approach=0.0, max_attempts=20
    )
    _, fx = _run(7, params)
    hard = fx.difficulty > 0
    assert fx.complete[hard].mean() > 0.9
    drags = fx.gestures.kind == GestureKind.DRAG
    assert drags.any()


def test_an_approach_turn_moves_every_step_relative_to_that_landmark_about_its_vertical():
    params = dataclasses.replace(EditParameters(), p_approach=1.0, max_attempts=1, give_up_logit=20.0)
    _, fx = _run(8, params)
    g = fx.gestures
    app = g.kind == GestureKind.APPROACH
    assert app.any()
    seed = toy_seed()
    t = g.task[app][0]
    steps = g.step[app & (g.task == t)]
    assert set(steps.tolist()) == {1, 2, 3}
    # heights above the landmark and distances from its vertical axis are kept
    before, after = seed.local[steps], fx.local[t, steps]
    assert np.allclose(before[:, 2], after[:, 2])
    assert np.allclose(np.hypot(*before[:, :2].T), np.hypot(*after[:, :2].T))


def test_bad_inputs_are_rejected_with_the_field_named():
    seed = toy_seed()
    lm = scenarios(3, np.random.default_rng(0))
    with pytest.raises(ValidationError, match="skill"):
        simulate_fixes(
            seed, lm, np.zeros(2), shell_oracle, SHOULDERS, EditParameters(), np.random.default_rng(0)
        )
    with pytest.raises(ValidationError, match="landmark_poses"):
        simulate_fixes(
            seed,
            lm[:, :, :6],
            np.zeros(3),
            shell_oracle,
            SHOULDERS,
            EditParameters(),
            np.random.default_rng(0),
        )
    with pytest.raises(ValidationError, match="oracle"):
        simulate_fixes(
            seed,
            lm,
            np.zeros(3),
            lambda a, p: np.ones(len(p)),
            SHOULDERS,
            EditParameters(),
            np.random.default_rng(0),
        )
    with pytest.raises(ValidationError, match="frame_landmark"):
        SeedArrays(
            ("a",), ("right",), np.array([0]), (), np.array([0]), np.array([[0.0, 0, 0, 0, 0, 0, 1]])
        )


def test_a_batch_taken_and_concatenated_keeps_its_tasks_and_gestures():
    _, fx = _run(9, n=20)
    order = np.arange(20)[::-1]
    back = fx.take(order).take(order)
    assert np.array_equal(back.local, fx.local)
    both = type(fx).concatenate([fx.take(np.arange(10)), fx.take(np.arange(10, 20))])
    assert np.array_equal(both.local, fx.local)
    assert sorted(zip(both.gestures.task, both.gestures.step, both.gestures.order, strict=True)) == sorted(
        zip(fx.gestures.task, fx.gestures.step, fx.gestures.order, strict=True)
    )
