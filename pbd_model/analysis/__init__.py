"""The pure analysis math of the papers' figures, on numpy arrays (no I/O, no Dagster).

- `generalization`: Fig. 4, the curve of test-scenario coverage vs random crowd demonstrations
  (ours, and the 2014 analysis' protocol: 10 sizes, subsets drawn per test scenario).
- `coverage`: Fig. 5, full-data coverage and per-scenario reachable share per difficulty.
- `ranking`: Fig. 6, per-scenario ranking by a score with the domain's tie-breaks, top-k hits.
- `timing`, `learning`: Figs. 7-8, time per scenario from selection logs, the power law of
  practice with confidence intervals, spikes at action switches.
- `summaries`: Fig. 9's confidence-by-difficulty histogram, Fig. 10's grouped mean/std.
- `effort`: Table I's DEMO / MOD gesture counts and programming time.
"""

from pbd_model.analysis.coverage import Coverage, coverage_by_difficulty
from pbd_model.analysis.effort import ProgrammingEffort, programming_effort
from pbd_model.analysis.generalization import (
    FRACTIONS_2014,
    GeneralizationCurve,
    first_covering_draw,
    generalization_curve,
    generalization_curve_2014,
    sizes_2014,
)
from pbd_model.analysis.learning import PowerLawFit, SwitchSpikes, fit_power_law, switch_spikes
from pbd_model.analysis.ranking import rank_within_groups, tie_sizes, top_k_hits
from pbd_model.analysis.summaries import (
    CONFIDENCE_BIN_EDGES_PERCENT,
    GroupStats,
    confidence_histogram,
    group_stats,
)
from pbd_model.analysis.timing import ScenarioTimes, scenario_times

__all__ = [
    "CONFIDENCE_BIN_EDGES_PERCENT",
    "FRACTIONS_2014",
    "Coverage",
    "GeneralizationCurve",
    "GroupStats",
    "PowerLawFit",
    "ProgrammingEffort",
    "ScenarioTimes",
    "SwitchSpikes",
    "confidence_histogram",
    "coverage_by_difficulty",
    "first_covering_draw",
    "fit_power_law",
    "generalization_curve",
    "generalization_curve_2014",
    "group_stats",
    "programming_effort",
    "rank_within_groups",
    "scenario_times",
    "sizes_2014",
    "switch_spikes",
    "tie_sizes",
    "top_k_hits",
]
