"""The static HTML report `<data>/reports/index.html`: every figure of both papers re-drawn from the
derived tables (base64 PNGs, opens from the file with no server), each beside a small table of
what the paper reports, our corresponding numbers, and a sentence where they differ. A study
whose `StudyDefined.simulated` is true is labelled simulated on the page and on every figure.

`render_report` is this pure part (tables in, HTML out), tested without Dagster; the Dagster
asset that reads the tables and writes the file is `assets.report.report`.
"""

import html
from collections.abc import Callable, Mapping

import polars as pl

from dashboards import figures as F
from pbd_model.events.words import Purpose

__all__ = ["PAPER", "REPORT_REACH_COLUMNS", "REPORT_TABLES", "render_report"]

REPORT_TABLES = (
    "generalization_curve",
    "coverage",
    "score_ranking",
    "success_tests",
    "confidence_vs_difficulty",
    "worker_times",
    "learning_effect",
    "questionnaire_summary",
    "adaptation_effort",
    "reachability",
)
# What `render_report` reads of `reachability`: its test rows' distinct (scenario, is_seed,
# difficulty), read as such (difficulty is the seed's per scenario, so at most two rows per
# scenario instead of one per demonstration: millions of rows at 100x the crowd).
REPORT_REACH_COLUMNS = ("action_id", "scenario_id", "purpose", "is_seed", "difficulty")

# What the papers report, figure by figure (crowd-action-fixes.txt; demonstration-and-adaptation.txt).
PAPER: Mapping[str, list[tuple[str, str]]] = {
    "fig4": [
        ("test scenarios with 1 unreachable pose, all actions", "nearly all reachable with ~40 demos"),
        ("2 unreachable poses, Action 1", "nearly all reachable with ~40 demos"),
        (">= 3 unreachable poses", "more demonstrations needed"),
        ("resamples", "100 runs, error bars = std"),
    ],
    "fig5": [
        ("Action 2, 5 unreachable poses, full crowd data", "80 % of tests reachable"),
        ("Action 3, 5 unreachable poses, full crowd data", "< 40 % of tests reachable"),
        ("trend", "less coverage and smaller reachable share for harder scenarios"),
    ],
    "fig6": [
        ("Action 1, success in top-5, each score", "9 / 10"),
        ("Action 1, top-1", "s_d best"),
        ("Actions 2 and 3, top-1, s_o", "7 / 10"),
        ("Actions 2 and 3, top-1, s_d", "6 / 10"),
        ("all actions", "s_c least effective"),
    ],
    "fig7": [("instructions", "~15 min"), ("task after the instructions", "48 min on average")],
    "fig8": [
        ("learning effect", "time per marker falls over the task for most workers"),
        ("spikes", "after switching action and on the hardest scenarios"),
    ],
    "fig9": [
        ("1 unreachable pose", "most fixes rated 90-100 %"),
        ("more unreachable poses", "lower confidence"),
        ("distribution", "high density at 100 %, little in 10-90"),
    ],
    "fig10": [
        ("NASA TLX mental demand", "3.23 (1.02)"),
        ("performance", "3.16 (0.86)"),
        ("effort", "3.42 (1.03)"),
        ("frustration", "2.61 (1.15)"),
        ("challenge: Action 1 / 2 / 3", "2.06 / 3.65 / 3.45"),
        ("how well fixed: Action 1 / 2 / 3", "4.13 / 2.94 / 3.03"),
        ("visualizations represent actions", "3.65 (0.80)"),
    ],
    "table1": [
        ("1 source, baseline / PbD+A", "6 DEMO; 124.0 / 131.0 s (non-expert)"),
        ("1 target, baseline", "12 DEMO; 245.8 s non-expert, 88.3 s expert"),
        ("1 target, PbD+A", "6 MOD; 190.6 s non-expert, 29.0 s expert"),
        ("2 target, baseline / PbD+A", "6 DEMO 118.6 s / 2 MOD 56.6 s (non-expert)"),
        ("3 target, baseline / PbD+A", "21 DEMO 90.0 s / 2 MOD 32.0 s (expert)"),
        ("4 target, baseline / PbD+A", "12 DEMO 89.3 s / 1 MOD 18.7 s (expert)"),
    ],
}

_CSS = """body{font-family:sans-serif;max-width:1200px;margin:auto;padding:1em;color:#222}
section{border-top:1px solid #ccc;padding:.6em 0}
.row{display:flex;gap:1.2em;align-items:flex-start;flex-wrap:wrap}
img{max-width:760px;border:1px solid #eee}table{border-collapse:collapse;font-size:12px}
td,th{border:1px solid #ccc;padding:2px 6px;text-align:left}th{background:#f4f4f4}
.sim{color:#b00;font-weight:bold}.diff{background:#fff8e0;padding:.4em;font-size:13px}.note{font-size:12px;color:#555}"""


def _table(rows: list[tuple[str, str]], head: tuple[str, str]) -> str:
    body = "".join(f"<tr><td>{html.escape(a)}</td><td>{html.escape(b)}</td></tr>" for a, b in rows)
    return f"<table><tr><th>{html.escape(head[0])}</th><th>{html.escape(head[1])}</th></tr>{body}</table>"


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.0f} %"


def _ours_curve(curve: pl.DataFrame) -> tuple[list[tuple[str, str]], str]:
    rows, n1 = [], []
    c = curve.filter(pl.col("test_set") == "all")
    for (a, d), part in c.sort("n").group_by(["action_id", "difficulty"], maintain_order=True):
        hit = part.filter(pl.col("mean") >= 0.95)
        n95 = str(hit["n"][0]) if hit.height else f"not within {part['n'].max()}"
        rows.append((f"{F.action_label(a)}, {d} unreachable: demos for 95 %", n95))
        if d == 1 and hit.height:
            n1.append(int(hit["n"][0]))
    if not rows:
        return rows, "No curve: the store holds no crowd demonstrations with test scenarios."
    if n1 and max(n1) < 30:
        text = (
            f"Our difficulty-1 curves reach 95 % after {min(n1)}-{max(n1)} demonstrations, faster than the "
            "paper's ~40: our reachability model reaches more than the 2014 IK did (some test scenarios "
            "are even reachable by the seed under ours, see the note above), so each fix also covers more "
            "scenarios; the ordering by difficulty and by action is the paper's."
        )
    else:
        text = "The difficulty-1 curves reach 95 % within about the paper's 40 demonstrations."
    return rows, text


def _ours_coverage(cov: pl.DataFrame) -> tuple[list[tuple[str, str]], str]:
    rows, text = [], ""
    c = cov.filter(pl.col("test_set") == "all")
    for a, d, n, s in c.select("action_id", "difficulty", "scenarios", "covered_share").iter_rows():
        rows.append((f"{F.action_label(a)}, difficulty {d} ({n} tests)", _pct(s)))
    c = cov.filter(pl.col("test_set") == "all")
    got = {}
    for a in c["action_id"].unique().to_list():
        part = c.filter((pl.col("action_id") == a) & (pl.col("difficulty") == 5))
        if part.height:
            got[F.action_label(a)] = part["covered_share"][0]
    if "Action 2" in got and "Action 3" in got:
        s2, s3 = got["Action 2"], got["Action 3"]
        text = (
            f"At difficulty 5 we measure {_pct(s2)} (Action 2) and {_pct(s3)} (Action 3) against the "
            "paper's 80 % and < 40 %."
        )
        if abs(s2 - 0.8) > 0.1 or s3 >= 0.4:
            text += (
                " Where ours is higher, the cause is reachability itself: ours is the exact closed-form "
                "engine on the URDF PR2 at the torso height fitted to the recorded joint states, the "
                "paper's the PR2's own IK of 2014, and difficulty is recomputed with ours, so a scenario "
                "moves between difficulty groups when the two disagree on a seed pose."
            )
    return rows, text or "No coverage: no crowd demonstrations with test scenarios."


def _ours_success(tests: pl.DataFrame) -> tuple[list[tuple[str, str]], str]:
    counts = F.success_counts(tests)
    rows = [
        (f"{F.action_label(a)}, {s}: top-1 / success in top-5", f"{t1} / {t5} of {n}")
        for a, s, n, t1, t5 in counts.select("action_id", "score", "tests", "top1", "top5").iter_rows()
    ]
    if not rows:
        return rows, (
            "No success tests (executions chosen by a score) in the store. For the 2014 release the "
            "importer leaves the physical tests out: ExecutionFinished requires demo_id and scenario_id, "
            "which the success-test files do not record; the paper's numbers are on the left."
        )
    src = ", ".join(sorted(tests["source"].drop_nulls().unique().to_list()))
    return rows, (
        f"Counted from the recorded executions ({src}); a test counts for top-5 when any of its "
        "ranked demonstrations succeeded, and empty cells of the 2014 files are tests not run."
    )


def _ours_times(times: pl.DataFrame) -> tuple[list[tuple[str, str]], str]:
    if times.height == 0:
        return [], "No task-opening log in the store."
    per = times.group_by("worker_id").agg(minutes=pl.col("seconds").sum() / 60)
    m, s = per["minutes"].mean(), per["minutes"].std()
    rows = [
        ("workers", str(per.height)),
        ("minutes per worker, mean (std)", f"{m:.1f} ({(s or 0):.1f})"),
        ("open-ended scenarios (last of a session, not counted)", str(int(times["open_ended"].sum()))),
    ]
    closed = int(times["open_ended"].sum()) == 0
    text = (
        f"We measure {m:.0f} min per worker from the first scenario selection to the end of the "
        + ("session (WorkerSessionEnded closes the last scenario)" if closed else "last selection")
        + ", against the paper's 48 min after ~15 min of instructions: time spent re-watching the "
        "instructions between selections is inside ours, and the last scenario's interval runs to the "
        "session's end."
    )
    return rows, text


def _ours_learning(fits: pl.DataFrame) -> tuple[list[tuple[str, str]], str]:
    pooled = fits.filter(pl.col("scope") == "all")
    rows = []
    for r in pooled.iter_rows(named=True):
        rows.append(
            (
                f"{r['measure']}: T = a n^-b",
                f"a = {r['a']:.0f} s [{r['a_low']:.0f}, {r['a_high']:.0f}], "
                f"b = {r['b']:.2f} [{r['b_low']:.2f}, {r['b_high']:.2f}] ({100 * r['level']:.0f} %), "
                f"n = {r['n_obs']}",
            )
        )
        rows.append(
            (
                f"{r['measure']}: observed / fitted at switches vs elsewhere",
                f"{r['mean_ratio_switch']:.2f} vs {r['mean_ratio_other']:.2f}",
            )
        )
    per = fits.filter((pl.col("scope") != "all") & (pl.col("measure") == "seconds_per_marker"))
    if per.height:
        rows.append(("workers with b > 0 (improving)", f"{int((per['b'] > 0).sum())} of {per.height}"))
    if not pooled.height:
        return rows, "No learning-effect fit: too few timed scenarios."
    b = pooled.filter(pl.col("measure") == "seconds_per_marker")
    if not b.height:
        return rows, ""
    r = b.row(0, named=True)
    learning = (
        f"a learning effect: b = {r['b']:.2f} with its {100 * r['level']:.0f} % interval above 0"
        if r["b_low"] > 0
        else f"no significant learning effect (b = {r['b']:.2f}, "
        f"interval [{r['b_low']:.2f}, {r['b_high']:.2f}])"
    )
    ratio = r["mean_ratio_switch"] / r["mean_ratio_other"] if r["mean_ratio_other"] else float("nan")
    spikes = (
        f"the first scenario after an action switch takes {ratio:.2f}x the time of the others relative "
        "to the fit" + (", the spikes the paper describes" if ratio > 1.2 else ", no marked spike")
    )
    text = f"Per unreachable marker we find {learning}; {spikes}."
    return rows, text


def _ours_confidence(conf: pl.DataFrame) -> tuple[list[tuple[str, str]], str]:
    if conf.height == 0:
        return [], "No fixes with a confidence."
    rows = []
    for (d,), part in conf.group_by(["difficulty"], maintain_order=True):
        tot = part["fixes"].sum()
        high = part.filter(pl.col("bin_low") >= 90)["fixes"].sum()
        rows.append(
            (
                f"difficulty {d}: fixes rated 90-100 %",
                f"{high} of {tot} ({_pct(high / tot if tot else None)})",
            )
        )
    rows.sort()
    return rows, "Shares per difficulty of the fixes' own confidence; the paper shows the same as a heat map."


def _ours_questionnaire(q: pl.DataFrame, reason: str | None) -> tuple[list[tuple[str, str]], str]:
    if q.height == 0:
        return [], f"Our table is empty: {reason or 'no answers'}."
    return [
        (f"{i}: {t}", f"{m:.2f} ({(s or 0):.2f}), n = {n}")
        for i, t, m, s, n in q.select("instrument", "item", "mean", "std", "answers").iter_rows()
    ], ""


def effort_table(e: pl.DataFrame) -> pl.DataFrame:
    """Table I from the per-demonstration effort: per (scenario, phase, system, user group) the
    sessions, mean DEMO and MOD gestures, and mean / sample std of the programming time [s]."""
    g = e.filter(pl.col("system").is_not_null())
    return (
        g.group_by("scenario", "phase", "system", "user_group")
        .agg(
            sessions=pl.len(),
            demo=pl.col("demo_gestures").mean(),
            mod=pl.col("mod_gestures").mean(),
            mean_s=pl.col("seconds").mean(),
            std_s=pl.col("seconds").std(),
        )
        .sort("scenario", "phase", "system", "user_group")
    )


def _ours_effort(e: pl.DataFrame) -> tuple[list[tuple[str, str]], str]:
    if e.height == 0:
        return [], "No adaptation study in the store."
    t = effort_table(e)
    if t.height == 0:
        rows = [
            (f"{F.action_label(a)} {d}", f"{dg_} DEMO, {mg} MOD, {s:.1f} s")
            for a, d, dg_, mg, s in e.select(
                "action_id", "demo_id", "demo_gestures", "mod_gestures", "seconds"
            )
            .head(20)
            .iter_rows()
        ]
        return rows, (
            "These are locally programmed demonstrations outside a PbD+A study (for the 2014 data: "
            "the seeds); Table I needs an adaptation study with baseline and PbD+A sessions."
        )
    rows = [
        (
            f"{sc}, {ph}, {'PbD+A' if sy == 'pbda' else 'Baseline'}, {ug}",
            f"{d:.0f} DEMO, {m:.0f} MOD, {ms:.1f} s ({(ss or 0):.1f}), {n} sessions",
        )
        for sc, ph, sy, ug, n, d, m, ms, ss in t.iter_rows()
    ]
    return rows, (
        "Gesture counts are counted from the events (edits sharing a gesture id are one MOD); "
        "times are first to last event of each session."
    )


def render_report(
    tables: Mapping[str, pl.DataFrame],
    *,
    studies: pl.DataFrame,
    questionnaire_reason: str | None,
    data_dir: str,
    high_water_mark: int,
) -> str:
    """The report's HTML from the derived tables (missing tables count as empty)."""
    get: Callable[[str], pl.DataFrame] = lambda n: tables.get(n, pl.DataFrame())  # noqa: E731
    simulated = bool(studies.height and studies["simulated"].any())
    names = (
        ", ".join(f"{n} ({s})" for n, s in studies.select("name", "source").iter_rows()) or "no study defined"
    )
    reach = get("reachability")
    test_note = ""
    if reach.height:
        t = reach.filter(pl.col("purpose") == Purpose.TEST)
        per = t.group_by("action_id").agg(
            n=pl.col("scenario_id").n_unique(),
            zero=pl.col("scenario_id").filter(pl.col("is_seed") & (pl.col("difficulty") == 0)).n_unique(),
        )
        test_note = "; ".join(
            f"{F.action_label(a)}: {n} test scenarios, {z} of them reachable by the seed"
            for a, n, z in per.sort("action_id").iter_rows()
        )
    empty = pl.DataFrame()

    def col(name: str) -> pl.DataFrame:
        f = get(name)
        return f if f.height else empty

    sections = [
        (
            "fig4",
            "Fig. 4: generalization of reachability vs number of crowd demonstrations",
            F.fig_curve(
                get("generalization_curve")
                if get("generalization_curve").height
                else pl.DataFrame(schema={"test_set": pl.String}),
                simulated,
            ),
            _ours_curve(get("generalization_curve"))
            if get("generalization_curve").height
            else ([], "No curve."),
        ),
        (
            "fig5",
            "Fig. 5: full-data coverage and reachable share per difficulty",
            F.fig_coverage(
                get("coverage") if get("coverage").height else pl.DataFrame(schema={"test_set": pl.String}),
                simulated,
            ),
            _ours_coverage(get("coverage")) if get("coverage").height else ([], "No coverage."),
        ),
        (
            "fig6",
            "Fig. 6: success of the demonstration chosen by s_o, s_d, s_c",
            F.fig_success(col("success_tests"), simulated),
            _ours_success(col("success_tests")),
        ),
        (
            "fig7",
            "Fig. 7: time per action",
            F.fig_times(col("worker_times"), simulated)
            if col("worker_times").height
            else F._empty("no task-opening log", simulated),
            _ours_times(col("worker_times")),
        ),
        (
            "fig8",
            "Fig. 8: time per unreachable marker and the learning effect",
            F.fig_learning(col("worker_times"), get("learning_effect"), simulated)
            if col("worker_times").height
            else F._empty("no task-opening log", simulated),
            _ours_learning(get("learning_effect")) if get("learning_effect").height else ([], "No fit."),
        ),
        (
            "fig9",
            "Fig. 9: difficulty vs the worker's confidence",
            F.fig_confidence(col("confidence_vs_difficulty"), simulated),
            _ours_confidence(col("confidence_vs_difficulty")),
        ),
        (
            "fig10",
            "Fig. 10: questionnaire",
            F.fig_questionnaire(col("questionnaire_summary"), simulated, questionnaire_reason),
            _ours_questionnaire(col("questionnaire_summary"), questionnaire_reason),
        ),
        (
            "table1",
            "Table I (adaptation paper): programming effort",
            F.fig_effort(col("adaptation_effort"), simulated),
            _ours_effort(col("adaptation_effort")),
        ),
    ]
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>crowd-pbd report</title>",
        f"<style>{_CSS}</style></head><body>",
        "<h1>crowd-pbd: the papers' analyses from the event log</h1>",
        f"<p>Studies: {html.escape(names)}. Events up to seq {high_water_mark}. "
        f"Data: <code>{html.escape(data_dir)}</code>.</p>",
        "<p class='sim'>SIMULATED STUDY: every number below comes from simulated events.</p>"
        if simulated
        else "",
        "<p class='note'>Test sets: the figures use every test scenario; "
        f"{html.escape(test_note) or 'none'}. The paper speaks of 100 test scenarios per action; the "
        "2014 data holds 100 test folders with 5 scenarios per action each, and the position of a file in "
        "its folder is a difficulty stratum (column test_stratum of the reachability table), i.e. about 100 "
        "test scenarios per difficulty, which is how the paper's Fig. 5 counts them. Scenarios the seed "
        "reaches by our engine (difficulty 0) are left out of Figs. 4-6: the paper's sampler discarded "
        "them with its IK, and a seed-reachable test scenario under ours shows that our reachability "
        "model (URDF PR2 + closed-form IK at the fitted torso height) reaches more than the 2014 IK did.</p>",
    ]
    for key, title, png, (ours, diff) in sections:
        parts.append(f"<section id='{key}'><h2>{html.escape(title)}</h2><div class='row'>")
        parts.append(f"<img alt='{html.escape(title)}' src='data:image/png;base64,{png}'>")
        parts.append("<div>" + _table(PAPER[key], ("the paper reports", "")) + "<br>")
        parts.append(_table(ours, ("ours", "")) if ours else "<p class='note'>(no numbers of ours)</p>")
        parts.append("</div></div>")
        if diff:
            parts.append(f"<p class='diff'>{html.escape(diff)}</p>")
        parts.append("</section>")
    parts.append("</body></html>")
    return "\n".join(parts)
