"""The human side of the studies: crowd workers' time per scenario and their learning effect
(Figs. 7-8), questionnaire summaries (Fig. 10) and the PbD+A programming effort (Table I)."""

from __future__ import annotations

import polars as pl

from assets.crowd import scenario_stratum_2014
from pbd_model.analysis import fit_power_law, group_stats, programming_effort, scenario_times, switch_spikes
from pbd_model.errors import ValidationError

__all__ = [
    "NO_QUESTIONNAIRE_REASON",
    "build_adaptation_effort",
    "build_learning_effect",
    "build_questionnaire_summary",
    "build_worker_times",
]

WORKER_TIME_COLUMNS = {
    "worker_id": pl.String,
    "task_id": pl.String,
    "scenario_id": pl.String,
    "action_id": pl.String,
    "position": pl.Int64,
    "openings": pl.Int64,
    "seconds": pl.Float64,
    "open_ended": pl.Boolean,
    "difficulty": pl.Int64,
    "stratum_2014": pl.Int64,
    "markers": pl.Int64,
    "seconds_per_marker": pl.Float64,
    "seconds_per_marker_difficulty": pl.Float64,
    "action_switch": pl.Boolean,
}


def _epoch_s(col: str) -> pl.Expr:
    return pl.col(col).dt.epoch("us").cast(pl.Float64) / 1e6


def build_worker_times(
    opened: pl.DataFrame,
    tasks: pl.DataFrame,
    reach: pl.DataFrame,
    scenarios: pl.DataFrame,
    sessions_started: pl.DataFrame | None = None,
    sessions_ended: pl.DataFrame | None = None,
) -> pl.DataFrame:
    """Time per (worker, task) from the `TaskOpened` log: the intervals between a worker's
    consecutive openings summed per task (`pbd_model.analysis.scenario_times`); the session's
    last opening is closed by `WorkerSessionEnded` when recorded, else left uncounted
    (`open_ended`). `seconds_per_marker` divides by `markers`: for a 2014 query scenario file
    (`experimentN/objects/ActionK`) its target `stratum_2014` (the 2014 analysis' protocol: the
    unreachable count the file was generated for), else the difficulty our engine computes;
    `seconds_per_marker_difficulty` always divides by our difficulty (our protocol) (Fig. 8)."""
    if opened.height == 0 or tasks.height == 0:
        return pl.DataFrame(schema=WORKER_TIME_COLUMNS)
    o = opened.select("task_id", t=_epoch_s("occurred_at")).join(
        tasks.select("task_id", "worker_id", "scenario_id"), on="task_id", how="inner"
    )
    ends = None
    if sessions_started is not None and sessions_ended is not None and sessions_ended.height:
        e = sessions_ended.select("session_id", t=_epoch_s("occurred_at")).join(
            sessions_started.select("session_id", "worker_id"), on="session_id"
        )
        ends = dict(e.group_by("worker_id").agg(pl.col("t").max()).iter_rows())
    st = scenario_times(
        o["worker_id"].to_numpy(), o["task_id"].to_numpy(), o["t"].to_numpy(), session_end_s=ends
    )
    seed_diff = reach.filter(pl.col("is_seed")).select("scenario_id", "difficulty")
    scen = scenarios.unique("scenario_id").select("scenario_id", "action_id", "difficulty_recorded")
    out = (
        pl.DataFrame(
            {
                "worker_id": st.workers[st.worker].astype(str),
                "task_id": st.scenarios[st.scenario].astype(str),
                "position": st.position,
                "openings": st.openings,
                "seconds": st.seconds,
                "open_ended": st.open_ended,
            }
        )
        .join(tasks.select("task_id", "scenario_id"), on="task_id", how="left")
        .join(scen, on="scenario_id", how="left")
        .join(seed_diff, on="scenario_id", how="left")
        .with_columns(
            difficulty=pl.coalesce("difficulty", "difficulty_recorded"),
            stratum_2014=pl.col("scenario_id").map_elements(scenario_stratum_2014, return_dtype=pl.Int64),
        )
        .with_columns(markers=pl.coalesce("stratum_2014", "difficulty"))
        .sort("worker_id", "position")
        .with_columns(
            seconds_per_marker=pl.when(pl.col("markers") > 0).then(pl.col("seconds") / pl.col("markers")),
            seconds_per_marker_difficulty=pl.when(pl.col("difficulty") > 0).then(
                pl.col("seconds") / pl.col("difficulty")
            ),
            action_switch=(pl.col("action_id") != pl.col("action_id").shift(1).over("worker_id")).fill_null(
                False
            ),
        )
    )
    return out.select([pl.col(c).cast(t) for c, t in WORKER_TIME_COLUMNS.items()])


LEARNING_COLUMNS = {
    "scope": pl.String,
    "measure": pl.String,
    "a": pl.Float64,
    "b": pl.Float64,
    "a_low": pl.Float64,
    "a_high": pl.Float64,
    "b_low": pl.Float64,
    "b_high": pl.Float64,
    "r2": pl.Float64,
    "n_obs": pl.Int64,
    "level": pl.Float64,
    "mean_ratio_switch": pl.Float64,
    "mean_ratio_other": pl.Float64,
}


def build_learning_effect(times: pl.DataFrame, *, level: float = 0.95) -> pl.DataFrame:
    """The power law of practice T = a n^-b fitted to seconds per scenario and per unreachable
    marker (`seconds_per_marker`: the 2014 protocol's markers; `seconds_per_marker_difficulty`:
    ours) against the position n: pooled over workers (`scope = "all"`) and per worker, with
    `level` confidence intervals, and the mean ratio observed / fitted at action switches vs
    elsewhere (the spikes of Fig. 8). Open-ended and zero-time rows are left out; a worker with
    fewer than 3 usable rows gets no fit."""
    rows = []
    t = times.filter(~pl.col("open_ended") & (pl.col("seconds") > 0))
    for measure in ("seconds", "seconds_per_marker", "seconds_per_marker_difficulty"):
        if measure not in t.columns:
            continue
        m = t.filter(pl.col(measure).is_not_null() & (pl.col(measure) > 0))
        scopes = [("all", m)] + [(w, part) for (w,), part in m.group_by(["worker_id"], maintain_order=True)]
        for scope, part in scopes:
            try:
                fit = fit_power_law(part["position"].to_numpy(), part[measure].to_numpy(), level=level)
            except ValidationError:
                continue
            sp = switch_spikes(
                part["worker_id"].to_numpy(),
                part["position"].to_numpy(),
                part["action_id"].fill_null("").to_numpy(),
                part[measure].to_numpy(),
                fit,
            )
            rows.append(
                {
                    "scope": scope,
                    "measure": measure,
                    "a": fit.a,
                    "b": fit.b,
                    "a_low": fit.a_ci[0],
                    "a_high": fit.a_ci[1],
                    "b_low": fit.b_ci[0],
                    "b_high": fit.b_ci[1],
                    "r2": fit.r2,
                    "n_obs": fit.n_obs,
                    "level": level,
                    "mean_ratio_switch": sp.mean_ratio_switch,
                    "mean_ratio_other": sp.mean_ratio_other,
                }
            )
    return pl.DataFrame(rows, schema=LEARNING_COLUMNS)


NO_QUESTIONNAIRE_REASON = (
    "no QuestionnaireAnswered events in the store: the public 2014 release holds no questionnaire "
    "answers (the paper reports only their means and standard deviations, Fig. 10), so this table "
    "stays empty rather than inventing numbers"
)
QUESTIONNAIRE_COLUMNS = {
    "instrument": pl.String,
    "item": pl.String,
    "answers": pl.Int64,
    "mean": pl.Float64,
    "std": pl.Float64,
    "scale_min": pl.Float64,
    "scale_max": pl.Float64,
}


def build_questionnaire_summary(answers: pl.DataFrame) -> tuple[pl.DataFrame, str | None]:
    """Fig. 10: mean and sample std per (instrument, item); an empty table and the reason when
    there are no answers. A worker answering an item twice counts with the last answer."""
    if answers.height == 0:
        return pl.DataFrame(schema=QUESTIONNAIRE_COLUMNS), NO_QUESTIONNAIRE_REASON
    a = answers.sort("seq").unique(["worker_id", "instrument", "item"], keep="last")
    key = (a["instrument"] + "\x1f" + a["item"]).to_numpy()
    gs = group_stats(key, a["value"].to_numpy())
    scale = a.group_by("instrument", "item").agg(pl.col("scale_min").min(), pl.col("scale_max").max())
    parts = [k.split("\x1f") for k in gs.keys]
    out = pl.DataFrame(
        {
            "instrument": [p[0] for p in parts],
            "item": [p[1] for p in parts],
            "answers": gs.count,
            "mean": gs.mean,
            "std": gs.std,
        }
    ).join(scale, on=["instrument", "item"], how="left")
    return out.select([pl.col(c).cast(t) for c, t in QUESTIONNAIRE_COLUMNS.items()]), None


EFFORT_COLUMNS = {
    "study_id": pl.String,
    "action_id": pl.String,
    "demo_id": pl.String,
    "provider": pl.String,
    "actor_id": pl.String,
    "scenario": pl.Int64,
    "phase": pl.String,
    "system": pl.String,
    "user_group": pl.String,
    "trial": pl.Int64,
    "demo_gestures": pl.Int64,
    "mod_gestures": pl.Int64,
    "seconds": pl.Float64,
}
# Table I's grouping (scenario, source/target, system, user group) is not in the event vocabulary
# yet; PbD+A study sessions carry it in their demonstration id, the convention of
# pipelines/simulate/pbda.py: "<study>/.../s<scenario>/<phase>/<system>/<user>/t<trial>", user
# "expert" or a non-expert's id. Other demonstrations get nulls there.
_SESSION_ID_RE = (
    r"/s(?<scenario>\d+)/(?<phase>source|target)/(?<system>baseline|pbda)/(?<user>[^/]+)/t(?<trial>\d+)$"
)
_EDIT_VIEWS = ("step_moved", "step_frame_changed", "step_duplicated", "step_deleted", "steps_reordered")


def build_adaptation_effort(events: dict[str, pl.DataFrame]) -> pl.DataFrame:
    """Table I: per demonstration programmed by a local user or by adaptation (not crowd fixes),
    DEMO gestures (steps recorded), MOD gestures (distinct `gesture_id`s of its edit events) and
    programming time from its start to its last event [s], with the Table I grouping parsed from
    PbD+A session ids (`_SESSION_ID_RE`; null elsewhere). The report aggregates it per row of
    Table I (mean and sample std over sessions)."""
    started = events.get("demonstration_started", pl.DataFrame())
    if started.height == 0:
        return pl.DataFrame(schema=EFFORT_COLUMNS)
    keep = started.filter(pl.col("provider").is_in(["local_user", "adaptation"]))
    ids = keep["demo_id"]
    parts = [keep.select("demo_id", kind=pl.lit("other"), gesture=pl.lit(""), t=_epoch_s("occurred_at"))]
    # An undo / redo (`EditReverted`, the editor's) is one MOD gesture: its edit events share its
    # gesture id, and a step it restores (`StepRecorded` in the same batch: same demonstration
    # and time) is part of it, not a DEMO.
    rev = events.get("edit_reverted", pl.DataFrame())
    undo = (
        rev.select("demo_id", "occurred_at", undo_gesture="gesture_id").unique(["demo_id", "occurred_at"])
        if rev.height
        else None
    )
    for view, kind in [
        ("step_recorded", "demo"),
        ("demonstration_completed", "other"),
        ("edit_reverted", "mod"),
        *[(v, "mod") for v in _EDIT_VIEWS],
    ]:
        f = events.get(view, pl.DataFrame())
        if f.height == 0:
            continue
        f = f.filter(pl.col("demo_id").is_in(ids.implode()))
        g = pl.col("gesture_id") if "gesture_id" in f.columns else pl.lit("")
        k = pl.lit(kind)
        if view == "step_recorded" and undo is not None:
            f = f.join(undo, on=["demo_id", "occurred_at"], how="left")
            k = pl.when(pl.col("undo_gesture").is_null()).then(k).otherwise(pl.lit("mod"))
            g = pl.col("undo_gesture")
        parts.append(f.select("demo_id", kind=k, gesture=g.fill_null(""), t=_epoch_s("occurred_at")))
    ev = pl.concat(parts)
    eff = programming_effort(
        ev["demo_id"].to_numpy(), ev["kind"].to_numpy(), ev["gesture"].to_numpy(), ev["t"].to_numpy()
    )
    out = pl.DataFrame(
        {
            "demo_id": eff.demos.astype(str),
            "demo_gestures": eff.demo_gestures,
            "mod_gestures": eff.mod_gestures,
            "seconds": eff.seconds,
        }
    ).join(keep.select("demo_id", "study_id", "action_id", "provider", "actor_id"), on="demo_id", how="left")
    parsed = pl.col("demo_id").str.extract_groups(_SESSION_ID_RE)
    out = out.with_columns(
        scenario=parsed.struct.field("scenario").cast(pl.Int64),
        phase=parsed.struct.field("phase"),
        system=parsed.struct.field("system"),
        user_group=pl.when(parsed.struct.field("user").is_null())
        .then(None)
        .when(parsed.struct.field("user") == "expert")
        .then(pl.lit("expert"))
        .otherwise(pl.lit("non-expert")),
        trial=parsed.struct.field("trial").cast(pl.Int64),
    )
    return out.select([pl.col(c).cast(t) for c, t in EFFORT_COLUMNS.items()]).sort("action_id", "demo_id")
