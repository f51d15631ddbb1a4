"""Fit the simulated crowd's parameters to observed workers (the 2014 data of experiment4..19).

Input is a `CrowdObservations` (built from the data by `pipelines.simulate.data2014`, or from
any crowd); output a `CrowdFit`: the `CrowdParameters` and what each fit saw. How each group is
fitted (no parameter is set by hand; the STATED ones in `params` are left as they are):

- time: ordinary least squares of log(seconds) on [log(1 + markers edited), log(position),
  first-of-action switch] with one intercept per worker (within-worker slopes); `intercept` is
  the mean worker intercept; `worker_sd` the spread of worker intercepts net of their sampling
  noise (method of moments, floored at 0); `residual_sd` the residual sd (dof corrected).
  A worker's skill is minus their standardised intercept (faster = more skilled).
- give up: maximum likelihood of P(fix complete) = (1 - p)^difficulty with
  logit p = give_up_logit + give_up_skill * skill of the fix's worker.
- edits: LogNormal of the translation of moved seed-unreachable steps (fixes without an approach
  change); `direction_noise` by matching the median angle between those displacements and the
  direction toward the arm's shoulder (the noise model's median angle is monotone in the noise,
  found by bisection on a fixed sample); rotation share and LogNormal of the turned ones;
  approach share among fixes with a landmark-relative unreachable step; neighbour and other
  shares as the moved share of those steps.
- confidence: multinomial logit (0 / in between / 100) by maximum likelihood (scipy BFGS);
  in-between answers: Beta by moments, the share of multiples of 5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy import optimize

from pbd_model.crowd.confidence import confidence_design
from pbd_model.crowd.observations import ROTATION_EPS_RAD, CrowdObservations
from pbd_model.crowd.params import (
    ConfidenceParameters,
    CrowdParameters,
    EditParameters,
    TimeParameters,
)
from pbd_model.crowd.timing import task_design
from pbd_model.errors import ValidationError

__all__ = ["CrowdFit", "fit_parameters", "median_noise_angle", "worker_skill"]

_NOISE_SAMPLE = 20_000  # draws of the fixed sample the direction-noise median is computed on


@dataclass(frozen=True, slots=True)
class CrowdFit:
    """Fitted parameters and the size of what each part was fitted on."""

    parameters: CrowdParameters
    n_fixes: int
    n_workers: int
    n_timed_tasks: int
    n_moved_unreachable_steps: int
    n_confidences: int
    time_r2: float
    skill: dict[str, float]

    def summary_rows(self) -> list[dict[str, object]]:
        """One row per fitted parameter: group, name, value (for a report)."""
        rows: list[dict[str, object]] = []
        rec = self.parameters.as_record()
        for group in ("edit", "time", "confidence"):
            for name, value in rec[group].items():
                rows.append({"group": group, "parameter": name, "value": value})
        return rows


def _time_fit(obs: CrowdObservations) -> tuple[TimeParameters, dict[str, float], int, float]:
    ok = np.isfinite(obs.seconds) & (obs.seconds > 0)
    if ok.sum() < 8:
        raise ValidationError.from_problems("fit time", [("timed tasks", int(ok.sum()), ">= 8 needed")])
    x = task_design(obs.markers_edited[ok], obs.position[ok], obs.switch()[ok])[:, 1:]
    y = np.log(obs.seconds[ok])
    workers, w = np.unique(obs.worker[ok], return_inverse=True)
    dummies = np.eye(len(workers))[w]
    design = np.concatenate([dummies, x], axis=1)
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    resid = y - design @ coef
    dof = max(y.size - design.shape[1], 1)
    s2 = float(resid @ resid / dof)
    a_w = coef[: len(workers)]
    n_w = np.bincount(w)
    between = float(np.var(a_w, ddof=1)) if len(workers) > 1 else 0.0
    worker_var = max(between - s2 * float(np.mean(1.0 / n_w)), 0.0)
    r2 = 1.0 - float(resid @ resid) / float(((y - y.mean()) ** 2).sum())
    sd_w = math.sqrt(worker_var)
    centred = a_w - a_w.mean()
    skill = {str(k): (float(-c / sd_w) if sd_w > 0 else 0.0) for k, c in zip(workers, centred, strict=True)}
    params = TimeParameters(
        intercept=float(a_w.mean()),
        per_marker=float(coef[-3]),
        practice=float(coef[-2]),
        switch=float(coef[-1]),
        worker_sd=sd_w,
        residual_sd=math.sqrt(s2),
    )
    return params, skill, int(ok.sum()), r2


def worker_skill(obs: CrowdObservations, skill: dict[str, float]) -> np.ndarray:
    """(N,) skill of each fix's worker (0 for a worker without timed tasks)."""
    return np.array([skill.get(str(k), 0.0) for k in obs.worker])


def _give_up_fit(obs: CrowdObservations, sk: np.ndarray) -> tuple[float, float]:
    d = obs.difficulty.astype(np.float64)
    c = obs.complete.astype(np.float64)
    use = d > 0

    def nll(theta: np.ndarray) -> float:
        p = 1.0 / (1.0 + np.exp(-(theta[0] + theta[1] * sk[use])))
        log_keep = d[use] * np.log1p(-np.clip(p, 1e-12, 1 - 1e-12))
        ll = c[use] * log_keep + (1 - c[use]) * np.log(np.clip(-np.expm1(log_keep), 1e-300, None))
        return -float(ll.sum())

    res = optimize.minimize(
        nll,
        np.array([-2.0, 0.0]),
        method="Nelder-Mead",
        options={"xatol": 1e-6, "fatol": 1e-9, "maxiter": 4000},
    )
    return float(np.clip(res.x[0], -20, 20)), float(np.clip(res.x[1], -20, 20))


def median_noise_angle(noise: float) -> float:
    """Median angle [rad] between a unit vector u and normalise(u + noise * N(0, I3)), computed
    on a fixed sample (so the fit is deterministic)."""
    g = np.random.default_rng(12345).standard_normal((_NOISE_SAMPLE, 3))
    v = np.array([1.0, 0.0, 0.0]) + noise * g
    cos = v[:, 0] / np.linalg.norm(v, axis=1)
    return float(np.median(np.arccos(np.clip(cos, -1, 1))))


def _noise_for_angle(target: float) -> float:
    lo, hi = 0.0, 10.0
    if target <= 0:
        return 0.0
    if median_noise_angle(hi) < target:
        return hi
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if median_noise_angle(mid) < target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _lognormal(v: np.ndarray, where: str) -> tuple[float, float]:
    v = v[np.isfinite(v) & (v > 0)]
    if v.size < 3:
        raise ValidationError.from_problems(where, [("samples", int(v.size), ">= 3 needed")])
    lv = np.log(v)
    return float(lv.mean()), float(max(lv.std(ddof=1), 1e-3))


def _share(mask: np.ndarray) -> float:
    return float(mask.mean()) if mask.size else 0.0


def _edit_fit(obs: CrowdObservations, sk: np.ndarray, base: EditParameters) -> tuple[EditParameters, int]:
    st = obs.steps
    no_app = ~st.approach_changed_fix[st.step_fix]
    dragged = st.moved & st.seed_unreachable & no_app
    mu, sd = _lognormal(st.translation_m[dragged], "fit drag length")
    ang = st.shoulder_angle_rad[dragged]
    noise = _noise_for_angle(float(np.nanmedian(ang))) if np.isfinite(ang).any() else base.direction_noise
    moved = st.moved & no_app
    turned = moved & (st.rotation_rad > ROTATION_EPS_RAD)
    if turned.sum() >= 3:
        rmu, rsd = _lognormal(st.rotation_rad[turned], "fit rotation")
    else:
        rmu, rsd = base.rotate_log_mean_rad, base.rotate_log_sd_rad
    gl, gs = _give_up_fit(obs, sk)
    has_rel = obs.difficulty > 0
    return replace(
        base,
        drag_log_mean_m=mu,
        drag_log_sd_m=sd,
        direction_noise=float(noise),
        p_rotate=_share(turned[moved]) if moved.any() else base.p_rotate,
        rotate_log_mean_rad=rmu,
        rotate_log_sd_rad=rsd,
        p_approach=_share(st.approach_changed_fix[has_rel]),
        p_neighbour=_share(st.moved[st.adjacent & no_app]),
        p_other=_share(st.moved[~st.adjacent & ~st.seed_unreachable & no_app]),
        give_up_logit=gl,
        give_up_skill=gs,
    ), int(dragged.sum())


def _confidence_fit(obs: CrowdObservations, base: ConfidenceParameters) -> tuple[ConfidenceParameters, int]:
    ok = np.isfinite(obs.confidence)
    c = obs.confidence[ok]
    if c.size < 10:
        raise ValidationError.from_problems("fit confidence", [("confidences", int(c.size), ">= 10 needed")])
    x = confidence_design(obs.difficulty[ok], obs.complete[ok])
    kind = np.where(c <= 0, 0, np.where(c >= 100, 2, 1))
    onehot = np.eye(3)[kind]

    def nll(theta: np.ndarray) -> float:
        eta = np.stack([x @ theta[:3], np.zeros(len(x)), x @ theta[3:]], axis=1)
        m = eta.max(axis=1, keepdims=True)
        lse = m[:, 0] + np.log(np.exp(eta - m).sum(axis=1))
        return float(lse.sum() - (onehot * eta).sum()) + 1e-4 * float(
            theta @ theta
        )  # tiny ridge: finite if separable

    res = optimize.minimize(nll, np.zeros(6), method="BFGS")
    mid = c[kind == 1] / 100.0
    if mid.size >= 2 and mid.var() > 0:
        m, v = float(mid.mean()), float(mid.var(ddof=1))
        k = max(m * (1 - m) / v - 1.0, 1e-3)
        a, b = m * k, (1 - m) * k
        p5 = _share(np.isclose(np.mod(c[kind == 1], 5.0), 0.0))
    else:
        a, b, p5 = base.mid_a, base.mid_b, base.p_round5
    th = np.clip(res.x, -50, 50)
    return ConfidenceParameters(
        zero_coef=tuple(th[:3]), full_coef=tuple(th[3:]), mid_a=float(a), mid_b=float(b), p_round5=p5
    ), int(c.size)


def fit_parameters(
    obs: CrowdObservations, *, fitted_on: str, base: CrowdParameters | None = None
) -> CrowdFit:
    """Fit every FITTED parameter (module docstring) to `obs`; STATED ones come from `base`.

    Raises:
        ValidationError: too little data for a part of the fit (named).
    """
    base = base or CrowdParameters()
    tp, skill, n_timed, r2 = _time_fit(obs)
    tp = replace(tp, instructions_s=base.time.instructions_s)
    sk = worker_skill(obs, skill)
    ep, n_drag = _edit_fit(obs, sk, base.edit)
    cp, n_conf = _confidence_fit(obs, base.confidence)
    params = CrowdParameters(
        edit=ep, time=tp, confidence=cp, questionnaire=base.questionnaire, fitted_on=fitted_on
    )
    return CrowdFit(
        parameters=params,
        n_fixes=obs.n_fixes,
        n_workers=len(np.unique(obs.worker)),
        n_timed_tasks=n_timed,
        n_moved_unreachable_steps=n_drag,
        n_confidences=n_conf,
        time_r2=r2,
        skill=skill,
    )
