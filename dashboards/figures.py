"""The papers' figures re-drawn from the derived tables with matplotlib (Agg), each returned as a
base64 PNG so the report opens from the file with no server. Every figure of a simulated study
carries a SIMULATED banner. A figure with no data draws a panel that says so."""

from __future__ import annotations

import base64
import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import polars as pl

__all__ = [
    "PROTOCOL_TITLES",
    "action_label",
    "fig_confidence",
    "fig_coverage",
    "fig_curve",
    "fig_effort",
    "fig_learning",
    "fig_questionnaire",
    "fig_success",
    "fig_times",
    "protocols_of",
]

_DPI = 90


def action_label(action_id: str) -> str:
    """`crowd-pbd-2014/action2` -> `Action 2`; other ids as they are."""
    tail = action_id.rsplit("/", 1)[-1]
    return f"Action {tail[6:]}" if tail.startswith("action") and tail[6:].isdigit() else action_id


def _png(fig, simulated: bool) -> str:
    if simulated:
        fig.text(
            0.5,
            0.5,
            "SIMULATED",
            fontsize=40,
            color="red",
            alpha=0.18,
            ha="center",
            va="center",
            rotation=20,
            transform=fig.transFigure,
        )
        fig.suptitle("simulated study", color="red", y=1.04)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=_DPI, bbox_inches="tight")
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _empty(text: str, simulated: bool) -> str:
    fig, ax = plt.subplots(figsize=(6, 1.6))
    ax.axis("off")
    ax.text(0.5, 0.5, text, ha="center", va="center", wrap=True)
    return _png(fig, simulated)


# What each protocol of the Fig. 4 / Fig. 5 tables is (assets.crowd's `protocol` column).
PROTOCOL_TITLES = {
    "study_2014": "2014 protocol: tests grouped by their file's stratum (target), all tests",
    "ours": "our protocol: tests grouped by our engine's difficulty, seed-reachable ones left out",
}
_GROUP_WORD = {"study_2014": "stratum", "ours": "difficulty"}


def protocols_of(frame: pl.DataFrame) -> list[str]:
    """The protocols a Fig. 4 / 5 table holds, the 2014 one first (tables without the column:
    one protocol, "ours")."""
    if "protocol" not in frame.columns:
        return ["ours"] if frame.height else []
    got = frame["protocol"].unique().to_list()
    return [p for p in ("study_2014", "ours") if p in got] + sorted(set(got) - {"study_2014", "ours"})


def _of_protocol(frame: pl.DataFrame, protocol: str) -> pl.DataFrame:
    c = frame.filter(pl.col("test_set") == "all") if "test_set" in frame.columns else frame
    return c.filter(pl.col("protocol") == protocol) if "protocol" in c.columns else c


def _actions(frame: pl.DataFrame) -> list[str]:
    return frame["action_id"].unique().sort().to_list() if frame.height else []


def fig_curve(curve: pl.DataFrame, simulated: bool, protocol: str = "ours") -> str:
    """Fig. 4: share of test scenarios with a reachable crowd demonstration vs n, one line per
    group (stratum or difficulty, by `protocol`), error bars one std over the runs."""
    c = _of_protocol(curve, protocol)
    acts = _actions(c)
    word = _GROUP_WORD.get(protocol, "difficulty")
    if not acts:
        return _empty("no generalization curve (no crowd demonstrations or test scenarios)", simulated)
    fig, axes = plt.subplots(1, len(acts), figsize=(4.2 * len(acts), 3.4), sharey=True, squeeze=False)
    for ax, a in zip(axes[0], acts, strict=True):
        for (d,), part in (
            c.filter(pl.col("action_id") == a).sort("n").group_by(["difficulty"], maintain_order=True)
        ):
            n, m, s = part["n"].to_numpy(), part["mean"].to_numpy(), part["std"].to_numpy()
            line = ax.plot(n, m, "o-" if len(n) <= 12 else "-", ms=3, label=f"{word} {d}")[0]
            step = max(1, len(n) // 15)
            ax.errorbar(n[::step], m[::step], yerr=s[::step], fmt="none", ecolor=line.get_color(), capsize=2)
        ax.set_title(action_label(a))
        ax.set_xlabel("crowd demonstrations sampled")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("share of test scenarios reachable")
    axes[0][-1].legend(fontsize=7, loc="lower right")
    fig.suptitle(PROTOCOL_TITLES.get(protocol, protocol), fontsize=9, y=1.0)
    return _png(fig, simulated)


def fig_coverage(cov: pl.DataFrame, simulated: bool, protocol: str = "ours") -> str:
    """Fig. 5: (left) share of test scenarios reachable with all crowd data, (right) share of
    crowd demonstrations reachable per test scenario (mean and std), per group (stratum or
    difficulty, by `protocol`)."""
    c = _of_protocol(cov, protocol)
    acts = _actions(c)
    if not acts:
        return _empty("no coverage (no crowd demonstrations or test scenarios)", simulated)
    fig, (l, r) = plt.subplots(1, 2, figsize=(10, 3.4))
    width = 0.8 / len(acts)
    for i, a in enumerate(acts):
        part = c.filter(pl.col("action_id") == a).sort("difficulty")
        x = part["difficulty"].to_numpy() + (i - (len(acts) - 1) / 2) * width
        l.bar(x, part["covered_share"].to_numpy(), width, label=action_label(a))
        r.bar(
            x,
            part["demo_share_mean"].to_numpy(),
            width,
            yerr=part["demo_share_std"].to_numpy(),
            capsize=2,
            label=action_label(a),
        )
    l.set_ylabel("share of test scenarios reachable")
    r.set_ylabel("share of crowd demos reachable")
    for ax in (l, r):
        ax.set_xlabel(
            "stratum: unreachable seed poses the file was generated for"
            if protocol == "study_2014"
            else "unreachable seed poses by our engine (difficulty)"
        )
        ax.set_ylim(0, 1.02)
        ax.grid(axis="y", alpha=0.3)
    l.legend(fontsize=7)
    fig.suptitle(PROTOCOL_TITLES.get(protocol, protocol), fontsize=9, y=1.0)
    return _png(fig, simulated)


def success_counts(tests: pl.DataFrame) -> pl.DataFrame:
    """Per (action, score): tests run, top-1 successes, tests with a success in the top 5."""
    if tests.height == 0:
        return pl.DataFrame(
            schema={
                "action_id": pl.String,
                "score": pl.String,
                "tests": pl.UInt32,
                "top1": pl.UInt32,
                "top5": pl.UInt32,
            }
        )
    per = tests.group_by("action_id", "score", "test_id").agg(
        top1=(pl.col("success") & (pl.col("rank") == 1)).any(),
        top5=(pl.col("success") & (pl.col("rank") <= 5)).any(),
    )
    return (
        per.group_by("action_id", "score")
        .agg(tests=pl.len(), top1=pl.col("top1").sum(), top5=pl.col("top5").sum())
        .sort("action_id", "score")
    )


def fig_success(tests: pl.DataFrame, simulated: bool) -> str:
    """Fig. 6: successes of the demonstration chosen by each score, top-1 and top-5."""
    counts = success_counts(tests)
    acts = _actions(counts)
    if not acts:
        return _empty("no success tests recorded", simulated)
    fig, axes = plt.subplots(1, len(acts), figsize=(3.6 * len(acts), 3.2), sharey=True, squeeze=False)
    for ax, a in zip(axes[0], acts, strict=True):
        part = counts.filter(pl.col("action_id") == a)
        x = np.arange(part.height)
        ax.bar(x - 0.2, part["top1"].to_numpy(), 0.4, label="top-1")
        ax.bar(x + 0.2, part["top5"].to_numpy(), 0.4, label="success in top-5")
        ax.set_xticks(x, part["score"].to_list())
        ax.set_title(f"{action_label(a)} ({int(part['tests'].to_numpy().max())} tests)")
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("successful tests")
    axes[0][-1].legend(fontsize=7)
    return _png(fig, simulated)


def fig_confidence(conf: pl.DataFrame, simulated: bool, protocol: str = "ours") -> str:
    """Fig. 9: fixes per (difficulty of the query scenario, confidence decile), all actions;
    difficulty is the query file's stratum (`study_2014`) or our engine's (`ours`)."""
    conf = _of_protocol(conf, protocol)
    if conf.height == 0 or conf["fixes"].sum() == 0:
        return _empty("no fixes with a confidence", simulated)
    pooled = conf.group_by("difficulty", "bin_low").agg(pl.col("fixes").sum())
    diffs = sorted(pooled["difficulty"].unique().to_list())
    grid = np.zeros((len(diffs), 10))
    for d, b, n in pooled.iter_rows():
        grid[diffs.index(d), int(b // 10)] = n
    fig, ax = plt.subplots(figsize=(6.5, 3.2))
    im = ax.imshow(grid, aspect="auto", origin="lower", cmap="viridis")
    ax.set_yticks(range(len(diffs)), [str(d) for d in diffs])
    ax.set_xticks(range(10), [f"{10 * i}-{10 * i + 10}" for i in range(10)], rotation=45, fontsize=7)
    ax.set_xlabel("worker's confidence s_o [%]")
    ax.set_ylabel("stratum (2014 protocol)" if protocol == "study_2014" else "unreachable seed poses (ours)")
    fig.colorbar(im, ax=ax, label="fixes")
    return _png(fig, simulated)


def fig_times(times: pl.DataFrame, simulated: bool) -> str:
    """Fig. 7: minutes per worker spent on each action (mean and std over workers)."""
    t = times.filter(pl.col("action_id").is_not_null())
    if t.height == 0:
        return _empty("no task-opening log", simulated)
    per = t.group_by("worker_id", "action_id").agg(minutes=pl.col("seconds").sum() / 60.0)
    s = (
        per.group_by("action_id")
        .agg(mean=pl.col("minutes").mean(), std=pl.col("minutes").std())
        .sort("action_id")
    )
    fig, ax = plt.subplots(figsize=(5.5, 3.0))
    y = np.arange(s.height)
    ax.barh(y, s["mean"].to_numpy(), xerr=s["std"].fill_null(0).to_numpy(), capsize=3)
    ax.set_yticks(y, [action_label(a) for a in s["action_id"].to_list()])
    ax.set_xlabel("minutes per worker")
    ax.grid(axis="x", alpha=0.3)
    return _png(fig, simulated)


def fig_learning(times: pl.DataFrame, fits: pl.DataFrame, simulated: bool, workers: int = 6) -> str:
    """Fig. 8: seconds per unreachable marker against position, for the workers with the most
    usable scenarios, with the pooled power-law fit; dashed lines at action switches."""
    t = times.filter(
        pl.col("seconds_per_marker").is_not_null() & ~pl.col("open_ended") & (pl.col("seconds") > 0)
    )
    if t.height == 0:
        return _empty("no timed scenarios with unreachable markers", simulated)
    top = (
        t.group_by("worker_id")
        .len()
        .sort(["len", "worker_id"], descending=[True, False])
        .head(workers)["worker_id"]
    )
    pooled = fits.filter((pl.col("scope") == "all") & (pl.col("measure") == "seconds_per_marker"))
    cols = min(3, len(top))
    rows = int(np.ceil(len(top) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.6 * rows), squeeze=False)
    for ax, w in zip(axes.ravel(), top.to_list(), strict=False):
        part = t.filter(pl.col("worker_id") == w).sort("position")
        ax.plot(part["position"].to_numpy(), part["seconds_per_marker"].to_numpy(), "o-", ms=3)
        for x in part.filter(pl.col("action_switch"))["position"].to_list():
            ax.axvline(x, ls="--", color="gray", lw=0.8)
        if pooled.height:
            a, b = pooled["a"][0], pooled["b"][0]
            n = np.linspace(1, max(2.0, float(part["position"].to_numpy().max())), 50)
            ax.plot(n, a * n ** (-b), color="red", lw=1, label=f"pooled {a:.0f} n^-{b:.2f}")
        ax.set_title(w, fontsize=8)
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(top) :]:
        ax.axis("off")
    axes[0][0].set_ylabel("s per unreachable marker")
    if pooled.height:
        axes[0][0].legend(fontsize=6)
    return _png(fig, simulated)


def fig_questionnaire(q: pl.DataFrame, simulated: bool, reason: str | None) -> str:
    """Fig. 10: mean and std per questionnaire item."""
    if q.height == 0:
        return _empty(reason or "no questionnaire answers", simulated)
    fig, ax = plt.subplots(figsize=(6, 0.35 * q.height + 1))
    y = np.arange(q.height)
    ax.barh(y, q["mean"].to_numpy(), xerr=q["std"].fill_null(0).to_numpy(), capsize=2)
    ax.set_yticks(y, [f"{i}: {t}" for i, t in zip(q["instrument"], q["item"], strict=True)], fontsize=7)
    ax.invert_yaxis()
    ax.grid(axis="x", alpha=0.3)
    return _png(fig, simulated)


def fig_effort(effort: pl.DataFrame, simulated: bool) -> str:
    """Table I as a chart: programming time per demonstration against its gestures."""
    if effort.height == 0:
        return _empty("no locally programmed or adapted demonstrations", simulated)
    fig, ax = plt.subplots(figsize=(5.5, 3.0))
    for kind, col in (("DEMO", "demo_gestures"), ("MOD", "mod_gestures")):
        ax.scatter(effort[col].to_numpy(), effort["seconds"].to_numpy(), label=kind, s=14)
    ax.set_xlabel("gestures")
    ax.set_ylabel("programming time [s]")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return _png(fig, simulated)
