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


def _n95(part: pl.DataFrame) -> int | None:
    hit = part.sort("n").filter(pl.col("mean") >= 0.95)
    return int(hit["n"][0]) if hit.height else None


def _protocol_rows(frame: pl.DataFrame, protocol: str) -> pl.DataFrame:
    c = frame.filter(pl.col("test_set") == "all") if "test_set" in frame.columns else frame
    if "protocol" in c.columns:
        c = c.filter(pl.col("protocol") == protocol)
    elif protocol != "ours":
        return c.clear()
    return c


def _ours_curve(curve: pl.DataFrame) -> tuple[list[tuple[str, str]], str]:
    """Rows per protocol and the explanation, from the numbers (nothing fixed in advance)."""
    rows: list[tuple[str, str]] = []
    texts = []
    for protocol in F.protocols_of(curve):
        c = _protocol_rows(curve, protocol)
        word = "stratum" if protocol == "study_2014" else "difficulty"
        tag = "2014 protocol" if protocol == "study_2014" else "our protocol"
        first_group: dict[str, int | None] = {}
        low: dict[tuple[str, int], float] = {}
        for (a, d), part in c.sort("n").group_by(["action_id", "difficulty"], maintain_order=True):
            n95 = _n95(part)
            rows.append((f"{tag}: {F.action_label(a)}, {word} {d}: demos for 95 %",
                         str(n95) if n95 is not None else f"not within {part['n'].max()}"))
            if d == 1:
                first_group[F.action_label(a)] = n95
            low[(F.action_label(a), int(d))] = float(part.sort("n")["mean"][0])
        got = [v for v in first_group.values() if v is not None]
        smallest = int(c["n"].to_numpy().min()) if c.height else None
        if got:
            lo, hi = min(got), max(got)
            span = str(lo) if lo == hi else f"{lo}-{hi}"
            cmp = ("about the paper's ~40" if lo >= 25 and hi <= 60 else
                   "fewer than the paper's ~40" if hi < 25 else "more than the paper's ~40")
            firsts = [low[(a, 1)] for a in first_group if (a, 1) in low]
            at_first = (f"; at the smallest size ({smallest} demonstrations) they stand at "
                        f"{_pct(min(firsts))}-{_pct(max(firsts))}" if firsts and lo == smallest else "")
            texts.append(f"{tag}: the {word}-1 tests reach 95 % with {span} crowd demonstrations, {cmp}"
                         f"{at_first}.")
        elif first_group:
            texts.append(f"{tag}: the {word}-1 tests do not reach 95 % with all crowd demonstrations.")
        pairs = [(d, low[("Action 2", d)], low[("Action 3", d)])
                 for (a, d) in low if a == "Action 2" and ("Action 3", d) in low]
        if pairs:
            above = sum(1 for _d, m2, m3 in pairs if m2 > m3)
            texts.append(f"At the smallest sample Action 2's curve lies above Action 3's in {above} of "
                         f"{len(pairs)} {word} groups (the paper: Action 2 rises faster).")
    if not rows:
        return rows, "No curve: the store holds no crowd demonstrations with test scenarios."
    return rows, " ".join(texts)


def _agreement_with_strata(agree: pl.DataFrame | None) -> dict[str, tuple[int, int, int]]:
    """Per action from the `strata_agreement` table (assets.crowd): (test scenarios that are 2014
    files, of them with our seed difficulty equal to the file's target, seed-reachable ones)."""
    if agree is None or agree.height == 0:
        return {}
    return {a: (int(n), int(k), int(z)) for a, n, k, z in
            agree.sort("action_id").select("action_id", "tests", "equal", "seed_reachable").iter_rows()}


def _ours_coverage(
    cov: pl.DataFrame, strata: pl.DataFrame | None = None
) -> tuple[list[tuple[str, str]], str]:
    rows: list[tuple[str, str]] = []
    texts = []
    for protocol in F.protocols_of(cov):
        c = _protocol_rows(cov, protocol)
        word = "stratum" if protocol == "study_2014" else "difficulty"
        tag = "2014 protocol" if protocol == "study_2014" else "our protocol"
        got = {}
        for a, d, n, s_ in c.select("action_id", "difficulty", "scenarios", "covered_share").iter_rows():
            rows.append((f"{tag}: {F.action_label(a)}, {word} {d} ({n} tests)", _pct(s_)))
            if d == 5:
                got[F.action_label(a)] = s_
        if "Action 2" in got and "Action 3" in got:
            s2, s3 = got["Action 2"], got["Action 3"]
            ok2, ok3 = abs(s2 - 0.8) <= 0.1, s3 < 0.4
            verdict = ("both hold" if ok2 and ok3 else
                       "Action 2's holds, Action 3's does not" if ok2 else
                       "Action 3's holds, Action 2's does not" if ok3 else "neither holds")
            gap = f" (Action 3: {100 * (s3 - 0.4):+.0f} points from the bound)." if not ok3 else "."
            texts.append(f"{tag}, {word} 5: {_pct(s2)} of Action 2's tests and {_pct(s3)} of Action 3's "
                         f"are reachable with all crowd data, against the paper's 80 % and < 40 %: {verdict}"
                         + gap)
    agree = _agreement_with_strata(strata)
    if agree:
        parts = [f"{F.action_label(a)} {k} of {n}" + (f", {z} seed-reachable" if z else "")
                 for a, (n, k, z) in agree.items()]
        texts.append("Our engine gives the seed exactly its file's target number of unreachable poses in "
                     + "; ".join(parts) + " test scenarios: where these differ, the two protocols group "
                     "the same tests differently.")
    if not rows:
        return rows, "No coverage: no crowd demonstrations with test scenarios."
    return rows, " ".join(texts)


def _ours_success(
    tests: pl.DataFrame, agree: pl.DataFrame | None = None, ties: pl.DataFrame | None = None,
    is_2014: bool = False,
) -> tuple[list[tuple[str, str]], str]:
    """Fig. 6 rows and text; `agree` and `ties` are the `execution_agreement` and `top1_ties`
    summaries (assets.crowd) when the report asset computed them."""
    counts = F.success_counts(tests)
    rows = [
        (f"{F.action_label(a)}, {s}: top-1 / success in top-5", f"{t1} / {t5} of {n}")
        for a, s, n, t1, t5 in counts.select("action_id", "score", "tests", "top1", "top5").iter_rows()
    ]
    if not rows:
        return rows, "No success tests (executions chosen by a score) in the store."
    src = ", ".join(sorted(tests["source"].drop_nulls().unique().to_list()))
    texts = [
        f"Counted from the recorded executions ({src}); a test counts for top-5 when any of its "
        "ranked demonstrations succeeded"
        + (", and empty cells of the 2014 files are tests not run." if is_2014 else ".")
    ]
    if "demo_source" in tests.columns:
        n = tests.height
        rec = int((tests["demo_source"] == "reconstructed").sum())
        recorded = int((tests["demo_source"] == "recorded").sum())
        tied = int(((tests["demo_source"] == "reconstructed") & (tests["tied"] > 1)).sum())
        missing = n - rec - recorded
        fns = ", ".join(sorted(tests["score_function"].drop_nulls().unique().to_list())) or "none"
        rows.append(("executions: demonstration recorded / reconstructed / not found",
                     f"{recorded} / {rec} / {missing} of {n}"))
        rows.append(("reconstructed picks drawn among tied scores", f"{tied} of {rec}"))
        if rec:
            texts.append(
                f"{rec} of {n} executions name no demonstration; each is reconstructed as the r-th "
                f"demonstration reachable in its test scenario under its score (score variant: {fns}); "
                f"{tied} of them were a random draw among demonstrations with the same score, so the "
                "reconstruction is one of the equally likely picks."
                + (f" {missing} find fewer demonstrations reachable by our engine than their rank."
                   if missing else "")
            )
    if agree is not None and agree.height:
        for a, which, rep, ok, bad in agree.select("action_id", "which", "repeated", "agreements",
                                                   "conflicts").iter_rows():
            rows.append((f"{F.action_label(a)}: repeated demonstrations ({which}) agree / conflict",
                         f"{ok} / {bad} of {rep}"))
        if agree.height:
            al = agree.filter(pl.col("which") == "all")
            texts.append(
                f"A demonstration executed twice in one test should succeed or fail alike: "
                f"{int(al['agreements'].sum())} such repeats agree and {int(al['conflicts'].sum())} "
                "conflict (all reconstructions; the rows give the untied ones)."
            )
    if ties is not None and ties.height:
        phys = bool(tests.filter(pl.col("source") == "physical").height)
        for a, sc, n_s, t in ties.select("action_id", "score", "scenarios", "tied_top1").iter_rows():
            rows.append((f"{F.action_label(a)}, {sc}: top-1 tied with another reachable demo",
                         f"{t} of {n_s} {'physical tests' if phys else 'test scenarios'}"))
        so = ties.filter(pl.col("score") == "s_o")
        if so.height:
            texts.append(f"s_o's top-1 pick was tied in {int(so['tied_top1'].sum())} of "
                         f"{int(so['scenarios'].sum())} {'physical tests' if phys else 'test scenarios'} "
                         "(the paper: ties in s_o were common).")
    return rows, " ".join(texts)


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


def _ours_learning(fits: pl.DataFrame, is_2014: bool = False) -> tuple[list[tuple[str, str]], str]:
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
    per_marker = ("the scenario's time divided by its file's target, the 2014 protocol" if is_2014
                  else "the scenario's time divided by its difficulty under our engine")
    text = (f"Per unreachable marker ({per_marker}; the seconds_per_marker_difficulty rows divide "
            f"by our engine's difficulty) we "
            f"find {learning}; {spikes}.")
    return rows, text


def _ours_confidence(conf: pl.DataFrame) -> tuple[list[tuple[str, str]], str]:
    if conf.height == 0:
        return [], "No fixes with a confidence."
    rows = []
    trend = []
    for protocol in F.protocols_of(conf):
        c = _protocol_rows(conf, protocol)
        word = "stratum" if protocol == "study_2014" else "difficulty"
        tag = "2014 protocol" if protocol == "study_2014" else "our protocol"
        shares = []
        for (d,), part in c.sort("difficulty").group_by(["difficulty"], maintain_order=True):
            tot = int(part["fixes"].sum())  # counts of fixes
            high = int(part.filter(pl.col("bin_low") >= 90)["fixes"].sum())
            rows.append((f"{tag}: {word} {d}: fixes rated 90-100 %",
                         f"{high} of {tot} ({_pct(high / tot if tot else None)})"))
            if tot:
                shares.append((d, high / tot))
        if len(shares) >= 2:
            lo, hi = shares[0], shares[-1]
            way = "falls" if hi[1] < lo[1] else "does not fall"
            trend.append(f"in the {tag} the share rated 90-100 % {way} from {_pct(lo[1])} at {word} "
                         f"{lo[0]} to {_pct(hi[1])} at {word} {hi[0]}")
    text = ("Shares per group of the fixes' own confidence (the paper shows a heat map); "
            + ("; ".join(trend) + "." if trend else "too few groups for a trend."))
    return rows, text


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


def _ours_effort(e: pl.DataFrame, is_2014: bool = False) -> tuple[list[tuple[str, str]], str]:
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
            "These are locally programmed demonstrations outside a PbD+A study"
            + (" (for the 2014 data: the seeds)" if is_2014 else "")
            + "; Table I needs an adaptation study with baseline and PbD+A sessions."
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


# The 2014 study's own images (dataset folders figures/, experimentCrowd/snapshots/,
# experimentTesting/graphing/snapshots/), and where ours are drawn differently. No Fig. 4 or
# Fig. 5 image is in the release, so those two are compared with the paper's text only.
STUDY_IMAGES_2014: Mapping[str, tuple[str, str]] = {
    "fig6": (
        "experimentTesting/graphing/snapshots/success_t1.png .. success_t3.png (and "
        "figures/success/task*_top1.pdf)",
        "one panel per task, stacked bars (top-1, then top-5 on top of it, task 1 only), "
        "counts out of 10; ours puts top-1 and top-5 side by side for every action, from the same "
        "files, so the counts are the same bars drawn differently.",
    ),
    "fig8": (
        "experimentCrowd/snapshots/seconds_per_fix.png",
        "the mean and std over workers of seconds per unreachable marker for each of the 15 "
        "scenarios in scenario order (1-15); ours plots single workers against their own order of "
        "work with the pooled power-law fit, and divides by the file's target in the 2014 "
        "protocol as that figure does.",
    ),
    "fig9": (
        "experimentCrowd/snapshots/unreachable_vs_confidence.png, n-unreachable-vs-conf_lines.png",
        "a heat map of confidence (y, 10-point bins) against the start number of unreachable "
        "poses (x, 1-5, all tasks pooled), and per task the mean and std of confidence; ours "
        "transposes the heat map (difficulty on y) and is drawn twice: grouped by the query "
        "file's stratum (the 2014 protocol) and by our engine's difficulty.",
    ),
}


def _test_sets_note(test_note: str, names: str) -> str:
    """The test-set note of a study other than the 2014 one: its own test scenarios (counted from
    its events), not the 2014 folders."""
    return (
        "<p class='note'>Test sets: "
        f"{html.escape(test_note) or 'none'}. The paper speaks of 100 test scenarios per action; "
        f"these counts are this store's ({html.escape(names)}), from its ScenarioSampled events. "
        "Tests are grouped by the seed's unreachable count under our engine (its difficulty), the "
        "seed-reachable ones left out, one draw order per run. Scores are the paper's equations "
        "(pbd_model.scoring).</p>"
    )


def questionnaire_reason_for(studies: pl.DataFrame, reason_2014: str) -> str:
    """Why the questionnaire table is empty, in the words of the study the report is of."""
    if _is_2014(studies):
        return reason_2014
    names = ", ".join(studies["name"].to_list()) if studies.height else "the store"
    return (f"no QuestionnaireAnswered events in the store: the study ({names}) recorded no "
            "questionnaire answers, so this table stays empty rather than inventing numbers")


def _is_2014(studies: pl.DataFrame) -> bool:
    return bool(studies.height and "study_id" in studies.columns
                and (studies["study_id"] == "crowd-pbd-2014").any())


def _study_images_note(studies: pl.DataFrame) -> str:
    if not _is_2014(studies):
        return ""
    return ("<p class='note'>The 2014 release ships some of the study's own figures; each section "
            "that has one names it and says how ours is drawn differently.</p>")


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
    is_2014 = _is_2014(studies)  # the 2014 study's own sentences only in a report of it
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
        agree = _agreement_with_strata(get("strata_agreement"))
        test_note = "; ".join(
            f"{F.action_label(a)}: {n} test scenarios, {z} of them reachable by the seed under our engine"
            + (f", {agree[a][1]} with the seed's unreachable count equal to the file's target"
               if a in agree else "")
            for a, n, z in per.sort("action_id").iter_rows()
        )
    empty = pl.DataFrame()

    def col(name: str) -> pl.DataFrame:
        f = get(name)
        return f if f.height else empty

    curve = get("generalization_curve")
    cov = get("coverage")
    conf = col("confidence_vs_difficulty")
    curve_pngs = [F.fig_curve(curve, simulated, p) for p in F.protocols_of(curve)] or [
        F._empty("no generalization curve", simulated)
    ]
    cov_pngs = [F.fig_coverage(cov, simulated, p) for p in F.protocols_of(cov)] or [
        F._empty("no coverage", simulated)
    ]
    sections = [
        (
            "fig4",
            "Fig. 4: generalization of reachability vs number of crowd demonstrations",
            curve_pngs,
            _ours_curve(curve) if curve.height else ([], "No curve."),
        ),
        (
            "fig5",
            "Fig. 5: full-data coverage and reachable share per difficulty",
            cov_pngs,
            _ours_coverage(cov, get("strata_agreement")) if cov.height else ([], "No coverage."),
        ),
        (
            "fig6",
            "Fig. 6: success of the demonstration chosen by s_o, s_d, s_c",
            F.fig_success(col("success_tests"), simulated),
            _ours_success(col("success_tests"), get("execution_agreement"), get("top1_ties"), is_2014),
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
            _ours_learning(get("learning_effect"), is_2014)
            if get("learning_effect").height
            else ([], "No fit."),
        ),
        (
            "fig9",
            "Fig. 9: difficulty vs the worker's confidence",
            [F.fig_confidence(conf, simulated, p) for p in F.protocols_of(conf)]
            or [F._empty("no fixes with a confidence", simulated)],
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
            _ours_effort(col("adaptation_effort"), is_2014),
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
        _test_sets_note(test_note, names) if not is_2014 else
        "<p class='note'>Test sets: "
        f"{html.escape(test_note) or 'none'}. The paper speaks of 100 test scenarios per action; the "
        "2014 data holds 100 test folders with 5 scenarios per action each, and each file was generated "
        "for a target number of unreachable seed poses that depends only on its position in the folder "
        "(its stratum, robots.scenes.stratum_2014), i.e. 100 test scenarios per stratum. Figs. 4 and 5 "
        "are drawn twice where both apply: the 2014 protocol (the default for the 2014 study: tests "
        "grouped by stratum, all of them; Fig. 4 as the 2014 analysis drew it, 10 sizes of 10-100 % of "
        "the fixes, 100 runs, a subset drawn independently per test scenario) and our protocol (tests "
        "grouped by the seed's unreachable count under our engine, the seed-reachable ones left out, one "
        "draw order per run). Scores are the 2014 code's for the 2014 study "
        "(pbd_model.scoring.STUDY_CODE_2014), the paper's equations otherwise.</p>",
        _study_images_note(studies),
    ]
    for key, title, png, (ours, diff) in sections:
        parts.append(f"<section id='{key}'><h2>{html.escape(title)}</h2><div class='row'>")
        for one in [png] if isinstance(png, str) else png:
            parts.append(f"<img alt='{html.escape(title)}' src='data:image/png;base64,{one}'>")
        parts.append("<div>" + _table(PAPER[key], ("the paper reports", "")) + "<br>")
        parts.append(_table(ours, ("ours", "")) if ours else "<p class='note'>(no numbers of ours)</p>")
        parts.append("</div></div>")
        if diff:
            parts.append(f"<p class='diff'>{html.escape(diff)}</p>")
        if key in STUDY_IMAGES_2014 and _is_2014(studies):
            img, differs = STUDY_IMAGES_2014[key]
            parts.append(f"<p class='note'>The study's own figure <code>{html.escape(img)}</code>: "
                         f"{html.escape(differs)}</p>")
        parts.append("</section>")
    parts.append("</body></html>")
    return "\n".join(parts)
