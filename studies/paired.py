"""Comparisons that separate methods, from a study's ``runs.csv`` (nothing is rerun).

The summary (`studies.tables.summarize_runs`) gives each method a mean over layouts and seeds
with a Student-t interval; that interval is mostly the spread of how hard the layouts are, so
two methods whose intervals overlap may still differ in the same direction on every layout.
Here every comparison is made on the same layout first and aggregated after, as Agarwal et al.
(2021, "Deep reinforcement learning at the edge of the statistical precipice", library
rliable) do for learners:

- `normalised_scores`: each run's cost over the best feasible cost found on its layout (any
  method, any scheme), and over its own certified lower bound where ``runs.csv`` has one;
- `normalised_summary`: per method and scheme the mean and interquartile mean (IQM) of that
  ratio with bootstrap intervals, and its ``wins`` (runs that are the cheapest of their scheme);
- `paired_comparison`: for each pair of methods in a scheme the mean paired difference with its
  interval, how often the first is cheaper, and the probability of improvement;
- `performance_profile`: the fraction of a method's runs within tau of the best, tau >= 1.

Rules
-----
Tasks are layouts: a run's difficulty is its layout's, so the best cost, the strata of the
bootstrap and the tasks of the probability of improvement are per layout.

Schemes. Pairs are made within a scheme. A method without one (``local``, scheme ``none``: its
plan sends nothing, so it is the same plan in NOMA and TDMA) is compared in every scheme.

Pairing. On a layout, two methods' runs are paired by seed; a method with a single run on the
layout (a seedless method, which the compare runs with the first seed only) is paired with each
run of the other. Layouts where either method has no run are left out of that pair.

Infeasible runs (data unfinished, a constraint broken, or no plan handed over) are no
achievement: their cost counts as +inf. Such a run loses to every feasible run and ties with
another infeasible one (wins, probability of improvement), its normalised cost is ``inf`` (so
a group's mean is ``inf`` if it has one and its IQM once more than a quarter of its runs are;
``feasible_runs`` says how many were), it never counts in a profile, and the mean paired
difference is over the pairs whose runs are both feasible (``both_feasible_pairs``).

Intervals are 95% percentile intervals of `BootstrapSettings.reps` resamples drawn with
``numpy.random.default_rng`` from the settings' seed and the group's name (so a group's interval
does not move when a study gains a method). ``resample="layouts"`` (the default) draws the
layouts with replacement, then the runs within each drawn layout: rliable's
``task_bootstrap=True``, the estimate "if we had used a larger unknown population of tasks".
The random layouts are such draws, and the default compare has one seed per layout, where
resampling runs alone has nothing to vary. ``resample="runs"`` keeps the layouts and draws runs
within each: rliable's default stratified bootstrap. Where the resampling cannot vary (one
layout with one run; with ``"runs"``, one run on every layout) the bounds are left empty and
``interval_note`` says "not enough runs for an interval".

Why not rliable itself: rliable 1.2 pins ``arch<8``, which fails to import under pandas 3 (the
pandas this project resolves to), and with arch 8 its bootstrap passes an argument arch has
renamed; it would also bring statsmodels, seaborn and absl. What it computes here is a few
lines of numpy: the IQM is scipy's ``trim_mean`` with a quarter cut at each end over all runs,
the probability of improvement rliable's per-task Mann-Whitney statistic (ties count a half)
averaged over tasks; `tests/test_paired.py` checks both against those formulas (and they were
checked once against ``rliable.metrics`` 1.2.0 installed beside the project). Means are pooled
over runs, which is rliable's mean of task means whenever every layout has the same number of
runs (as in a compare).
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd

from studies.tables import format_table, summarize_runs, write_csv

__all__ = [
    "NOT_ENOUGH_RUNS",
    "BootstrapSettings",
    "PairedTables",
    "effective_cost",
    "format_paired",
    "interquartile_mean",
    "normalised_scores",
    "normalised_summary",
    "oriented_pairs",
    "paired_comparison",
    "paired_tables",
    "performance_profile",
    "plot_profile",
    "probability_of_improvement",
    "profile_taus",
    "read_runs",
    "run_profile",
    "run_tables",
    "write_paired_tables",
]

NOT_ENOUGH_RUNS = "not enough runs for an interval"
SCHEMELESS = "none"
CONFIDENCE = 0.95
RESAMPLE_CHOICES = ("layouts", "runs")
REQUIRED_COLUMNS = ("method", "scheme", "layout", "seed", "cost", "feasible")
PAIRED_COLUMNS = [
    "scheme",
    "method_a",
    "method_b",
    "layouts",
    "pairs",
    "a_cheaper",
    "b_cheaper",
    "ties",
    "a_cheaper_fraction",
    "both_feasible_pairs",
    "mean_difference",
    "mean_difference_ci95_low",
    "mean_difference_ci95_high",
    "probability_of_improvement",
    "probability_of_improvement_ci95_low",
    "probability_of_improvement_ci95_high",
    "interval_note",
    "bootstrap_resample",
    "bootstrap_reps",
    "bootstrap_seed",
]


@dataclass(frozen=True, kw_only=True)
class BootstrapSettings:
    """How the intervals are drawn (see the module's docstring)."""

    reps: int = 10_000
    """Bootstrap resamples per interval (rliable's default for intervals is 50 000)."""
    seed: int = 0
    """Seed of the resamples; the same seed gives the same tables."""
    resample: str = "layouts"
    """``"layouts"``: layouts, then runs within each (rliable's ``task_bootstrap=True``);
    ``"runs"``: runs within each layout, the layouts kept (rliable's default)."""

    def __post_init__(self) -> None:
        if not isinstance(self.reps, int) or self.reps < 100:
            raise ValueError(
                f"reps = {self.reps!r} is not allowed: an integer >= 100 (fewer resamples "
                "cannot place a 2.5% percentile)"
            )
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed = {self.seed!r} is not allowed: an integer >= 0")
        if self.resample not in RESAMPLE_CHOICES:
            raise ValueError(
                f"resample = {self.resample!r} is not known; allowed: {', '.join(RESAMPLE_CHOICES)}"
            )

    def columns(self) -> dict:
        """The settings as columns of the tables they made."""
        return {
            "bootstrap_resample": self.resample,
            "bootstrap_reps": self.reps,
            "bootstrap_seed": self.seed,
        }


class PairedTables(NamedTuple):
    """The tables of `paired_tables`."""

    scores: pd.DataFrame
    """One row per run: its normalised cost and whether it wins (`normalised_scores`)."""
    normalised: pd.DataFrame
    """Per method, scheme and reference (`normalised_summary`): ``normalised.csv``."""
    paired: pd.DataFrame
    """Per pair of methods in a scheme (`paired_comparison`): ``paired.csv``."""


# --- reading and checking runs -------------------------------------------------------------------
def check_runs(runs: pd.DataFrame, source="runs") -> pd.DataFrame:
    """`runs` with ``cost`` as numbers and ``feasible`` as booleans, refused (ValueError naming
    what is wrong) if a column is missing, it is empty, a cost is not a number, or a method has
    two runs with the same scheme, layout and seed."""
    missing = [column for column in REQUIRED_COLUMNS if column not in runs]
    if missing:
        raise ValueError(
            f"{source}: no column {', '.join(missing)}; a study's runs.csv has "
            f"{', '.join(REQUIRED_COLUMNS)}"
        )
    if runs.empty:
        raise ValueError(f"{source}: no runs: nothing to compare")
    keys = ["method", "scheme", "layout", "seed"]
    repeated = runs[runs.duplicated(keys, keep=False)]
    if not repeated.empty:
        first = repeated.iloc[0]
        # The rows of the first repeated run only, not of every repeated one.
        count = int((repeated[keys] == first[keys]).all(axis=1).sum())
        raise ValueError(
            f"{source}: {count} rows for method "
            f"{first['method']}, scheme {first['scheme']}, layout {first['layout']}, seed "
            f"{first['seed']}: one run per method, scheme, layout and seed"
        )
    checked = runs.copy()
    cost = pd.to_numeric(checked["cost"], errors="coerce")
    unreadable = cost.isna() & checked["cost"].notna()
    if unreadable.any():
        row = int(np.flatnonzero(unreadable)[0])
        raise ValueError(
            f"{source}: cost = {checked['cost'].iloc[row]!r} in row {row + 1} is not a number "
            "(an empty cost is a run without a plan)"
        )
    checked["cost"] = cost
    # An empty cell is a run without a plan; `where`, not `fillna`, so that an all-empty
    # column (read as floats) is not downcast, which pandas deprecates.
    checked["feasible"] = checked["feasible"].where(checked["feasible"].notna(), False).astype(bool)
    checked["layout"] = checked["layout"].astype(str)
    return checked.reset_index(drop=True)


def read_runs(study_dir) -> pd.DataFrame:
    """A study's ``runs.csv``, checked (`check_runs`); ValueError naming the file if there is
    none or it cannot be read."""
    path = Path(study_dir) / "runs.csv"
    if not path.is_file():
        raise ValueError(
            f"{Path(study_dir)} holds no runs.csv: point --study at a finished study such as "
            "results/compare (`uavmec study compare` writes it)"
        )
    try:
        runs = pd.read_csv(path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as error:
        raise ValueError(f"{path}: cannot be read as a table ({error})") from None
    return check_runs(runs, str(path))


def effective_cost(runs: pd.DataFrame) -> np.ndarray:
    """Each run's cost as the comparisons see it: its cost if feasible, +inf otherwise (an
    infeasible run, or one without a plan, achieved nothing)."""
    cost = runs["cost"].to_numpy(dtype=float)
    feasible = runs["feasible"].to_numpy(dtype=bool) & np.isfinite(cost)  # checked: booleans
    return np.where(feasible, cost, np.inf)


def _schemes(runs: pd.DataFrame) -> list[str]:
    """The schemes compared, in the order runs.csv has them; ``none`` only if alone."""
    schemes = [s for s in dict.fromkeys(runs["scheme"]) if s != SCHEMELESS]
    return schemes or [SCHEMELESS]


def _in_scheme(runs: pd.DataFrame, scheme: str) -> pd.Series:
    """The rows compared in `scheme`: its own and the scheme-less methods'."""
    return (runs["scheme"] == scheme) | (runs["scheme"] == SCHEMELESS)


# --- normalised costs ----------------------------------------------------------------------------
def normalised_scores(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per run: ``method``, ``scheme``, ``layout``, ``seed``, ``feasible``, its
    ``effective_cost`` (+inf if infeasible), ``best_cost`` (the lowest feasible cost on its
    layout, any method and scheme), ``ratio_to_best`` (>= 1; inf if infeasible), where runs.csv
    has ``lower_bound`` ``ratio_to_bound`` (cost over the run's own certified bound, = 1 +
    ``gap_to_bound``), and ``wins``: whether the run is the cheapest feasible run on its layout
    among its scheme's and the scheme-less methods' (a scheme-less run: among all runs).

    A layout without a feasible run has no best cost: every ratio there is inf.
    """
    runs = check_runs(runs)
    cost = effective_cost(runs)
    frame = runs[["method", "scheme", "layout", "seed", "feasible"]].assign(effective_cost=cost)
    best = frame.groupby("layout")["effective_cost"].transform("min").to_numpy()
    if np.any(best <= 0.0):
        layout = frame.loc[best <= 0.0, "layout"].iloc[0]
        raise ValueError(f"best cost on layout {layout} is {best[best <= 0.0][0]:g}: <= 0")
    with np.errstate(invalid="ignore"):  # inf / inf on a layout without a feasible run
        ratio = np.where(np.isfinite(cost), cost / best, np.inf)
    frame = frame.assign(best_cost=np.where(np.isfinite(best), best, np.nan), ratio_to_best=ratio)
    if "lower_bound" in runs:
        bound = runs["lower_bound"].to_numpy(dtype=float)
        if np.all(np.isfinite(bound) & (bound > 0.0)):
            frame = frame.assign(ratio_to_bound=cost / bound)
    frame["wins"] = _wins(frame)
    return frame


def _wins(frame: pd.DataFrame) -> np.ndarray:
    """Whether each run is the cheapest feasible run of its comparison on its layout."""
    cost = frame["effective_cost"].to_numpy()
    wins = np.zeros(len(frame), dtype=bool)
    for scheme in _schemes(frame):
        members = _in_scheme(frame, scheme).to_numpy()
        best = frame[members].groupby("layout")["effective_cost"].min()
        lowest = frame["layout"].map(best).to_numpy()
        own = (frame["scheme"] == scheme).to_numpy()
        wins |= own & np.isfinite(cost) & (cost <= lowest)
    # A scheme-less run is judged against every run on its layout.
    overall = frame.groupby("layout")["effective_cost"].transform("min").to_numpy()
    schemeless = (frame["scheme"] == SCHEMELESS).to_numpy()
    wins |= schemeless & np.isfinite(cost) & (cost <= overall)
    return wins


def interquartile_mean(values: np.ndarray) -> np.ndarray:
    """The mean of the middle half of each row, NaN entries left out (padding): the cut is
    ``int(0.25 * n)`` values at each end, as ``scipy.stats.trim_mean(x, 0.25)`` (rliable's
    IQM). inf values sort last, so a row's IQM is finite while they are within its top
    quarter."""
    values = np.atleast_2d(values)
    ordered = np.sort(values, axis=1)  # NaN after inf
    count = np.sum(~np.isnan(values), axis=1)
    cut = (0.25 * count).astype(int)
    position = np.arange(values.shape[1])
    kept = (position >= cut[:, None]) & (position < (count - cut)[:, None])
    return np.where(kept, ordered, 0.0).sum(axis=1) / (count - 2 * cut)


def _row_mean(values: np.ndarray) -> np.ndarray:
    """The mean of each row, NaN entries (padding) left out; inf stays inf."""
    return np.nansum(values, axis=1) / np.sum(~np.isnan(values), axis=1)


# --- bootstrap -----------------------------------------------------------------------------------
def _generator(settings: BootstrapSettings, *names) -> np.random.Generator:
    """The resamples of one group: from the seed and the group's name only."""
    return np.random.default_rng([settings.seed, zlib.crc32("\x1f".join(names).encode())])


def _strata(values, layouts, categories=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`values` grouped by layout (in the order of `categories`, by default of appearance):
    the values in that order, the count and the offset of each layout's block."""
    layouts = pd.Series(list(layouts), dtype=object)
    categories = list(dict.fromkeys(layouts)) if categories is None else list(categories)
    codes = pd.Categorical(layouts, categories=categories).codes
    order = np.argsort(codes, kind="stable")
    counts = np.bincount(codes, minlength=len(categories))
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
    return np.asarray(values, dtype=float)[order], counts, offsets


def _draw_layouts(layouts: int, settings: BootstrapSettings, rng) -> np.ndarray:
    """(reps, layouts): which layout fills each slot of each resample."""
    if settings.resample == "layouts":
        return rng.integers(0, layouts, size=(settings.reps, layouts))
    return np.broadcast_to(np.arange(layouts), (settings.reps, layouts))


def _draw_runs(ordered, counts, offsets, drawn, rng) -> np.ndarray:
    """(reps, slots, most runs): the runs drawn with replacement within each slot's layout,
    NaN where that layout has fewer runs than the most."""
    most = int(counts.max())
    n = counts[drawn][..., None]
    within = rng.integers(0, n, size=(*drawn.shape, most))
    values = ordered[offsets[drawn][..., None] + within]
    return np.where(np.arange(most) < n, values, np.nan)


def _can_vary(counts, settings: BootstrapSettings) -> bool:
    """Whether resampling can give anything but the data back."""
    counts = np.asarray(counts)
    return bool(np.any(counts > 1) or (settings.resample == "layouts" and len(counts) > 1))


def _quantile(ordered: np.ndarray, q: float) -> float:
    """numpy's linear quantile of sorted values, inf where it would interpolate towards inf
    (numpy's gives NaN there)."""
    position = q * (len(ordered) - 1)
    low, high = math.floor(position), math.ceil(position)
    fraction = position - low
    if fraction == 0.0 or ordered[low] == ordered[high]:
        return float(ordered[low])
    if math.isinf(ordered[high]):
        return math.inf
    return float(ordered[low] + (ordered[high] - ordered[low]) * fraction)


def _percentile_interval(replicates: np.ndarray) -> tuple[float, float]:
    ordered = np.sort(replicates)
    tail = (1.0 - CONFIDENCE) / 2.0
    return _quantile(ordered, tail), _quantile(ordered, 1.0 - tail)


def _interval_columns(prefix: str, point: float, interval) -> dict:
    low, high = (math.nan, math.nan) if interval is None else interval
    return {prefix: point, f"{prefix}_ci95_low": low, f"{prefix}_ci95_high": high}


def _mean_and_iqm(values, layouts, settings: BootstrapSettings, *names) -> dict:
    """Pooled mean and IQM of `values` with their intervals (None where they cannot vary)."""
    ordered, counts, offsets = _strata(values, layouts)
    point = ordered[None, :]
    intervals = (None, None)
    varies = _can_vary(counts, settings)
    if varies:
        rng = _generator(settings, *names)
        drawn = _draw_layouts(len(counts), settings, rng)
        resampled = _draw_runs(ordered, counts, offsets, drawn, rng).reshape(settings.reps, -1)
        intervals = (
            _percentile_interval(_row_mean(resampled)),
            _percentile_interval(interquartile_mean(resampled)),
        )
    return {
        **_interval_columns("ratio_mean", float(_row_mean(point)[0]), intervals[0]),
        **_interval_columns("ratio_iqm", float(interquartile_mean(point)[0]), intervals[1]),
        "interval_note": "" if varies else NOT_ENOUGH_RUNS,
    }


def normalised_summary(scores: pd.DataFrame, settings: BootstrapSettings | None = None):
    """Per method, scheme and reference (``best``: the best feasible cost on the layout;
    ``bound``: the run's lower bound, where `scores` has ``ratio_to_bound``): ``runs``,
    ``feasible_runs``, ``layouts``, ``wins`` (runs that are the cheapest of their scheme on
    their layout), ``ratio_mean`` and ``ratio_iqm`` with 95% bootstrap intervals, and
    ``interval_note`` (empty, or why there is no interval, or how many runs count as inf)."""
    settings = BootstrapSettings() if settings is None else settings
    references = [("best", "ratio_to_best")]
    if "ratio_to_bound" in scores:
        references.append(("bound", "ratio_to_bound"))
    rows = []
    for reference, column in references:
        for (method, scheme), members in scores.groupby(["method", "scheme"], sort=False):
            row = {
                "method": method,
                "scheme": scheme,
                "reference": reference,
                "runs": len(members),
                "feasible_runs": int(members["feasible"].sum()),
                "layouts": members["layout"].nunique(),
                "wins": int(members["wins"].sum()),
            }
            row.update(
                _mean_and_iqm(
                    members[column].to_numpy(),
                    members["layout"],
                    settings,
                    reference,
                    method,
                    scheme,
                )
            )
            infeasible = row["runs"] - row["feasible_runs"]
            if infeasible:
                note = f"{infeasible} infeasible run(s) count as inf"
                row["interval_note"] = "; ".join(filter(None, [row["interval_note"], note]))
            rows.append(row | settings.columns())
    return pd.DataFrame(rows)


# --- pairs ---------------------------------------------------------------------------------------
def _pair_runs(first: pd.DataFrame, second: pd.DataFrame) -> pd.DataFrame:
    """The pairs of two methods' runs (module docstring, Pairing): ``layout``, ``seed_a``,
    ``seed_b``, ``cost_a``, ``cost_b`` (their ``effective`` column: +inf if infeasible)."""
    sides = []
    for side, runs in (("a", first), ("b", second)):
        sides.append(
            pd.DataFrame(
                {
                    "layout": runs["layout"].to_numpy(),
                    f"seed_{side}": runs["seed"].to_numpy(),
                    f"cost_{side}": runs["effective"].to_numpy(),
                    f"alone_{side}": runs.groupby("layout")["seed"]
                    .transform("size")
                    .eq(1)
                    .to_numpy(),
                }
            )
        )
    pairs = sides[0].merge(sides[1], on="layout", sort=False)
    same_seed = pairs["seed_a"] == pairs["seed_b"]
    kept = pairs[same_seed | pairs["alone_a"] | pairs["alone_b"]]
    return kept[["layout", "seed_a", "seed_b", "cost_a", "cost_b"]].reset_index(drop=True)


def probability_of_improvement(cost_a, cost_b) -> float:
    """On one task: the probability that a run of A is cheaper than a run of B, ties a half
    (rliable's per-task Mann-Whitney U / (n_a n_b), lower cost better); +inf ties +inf."""
    a = np.asarray(cost_a, dtype=float)[:, None]
    b = np.asarray(cost_b, dtype=float)[None, :]
    return float(np.mean((a < b) + 0.5 * (a == b)))


def _improvement_probabilities(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(reps,) from resampled (reps, slots, runs) costs of A and B (NaN padding): per slot the
    probability of improvement of its layout's draws, averaged over the slots."""
    a, b = a[..., :, None], b[..., None, :]
    present = ~np.isnan(a) & ~np.isnan(b)
    score = np.where(present, (a < b) + 0.5 * (a == b), 0.0)
    return (score.sum(axis=(-2, -1)) / present.sum(axis=(-2, -1))).mean(axis=-1)


def _improvement(first, second, layouts, settings: BootstrapSettings, *names):
    """Probability of improvement of A over B on `layouts`, with its interval; and whether
    there is one."""
    per_task = [
        probability_of_improvement(
            first.loc[first["layout"] == layout, "effective"],
            second.loc[second["layout"] == layout, "effective"],
        )
        for layout in layouts
    ]
    point = float(np.mean(per_task))
    strata = []
    for side in (first, second):
        kept = side[side["layout"].isin(layouts)]
        strata.append(_strata(kept["effective"], kept["layout"], categories=layouts))
    counts = np.maximum(strata[0][1], strata[1][1])
    if not _can_vary(counts, settings):
        return _interval_columns("probability_of_improvement", point, None), False
    rng = _generator(settings, "improvement", *names)
    drawn = _draw_layouts(len(layouts), settings, rng)
    # A and B are drawn independently within each drawn layout (rliable's
    # StratifiedIndependentBootstrap), the layouts once for both.
    resampled = [_draw_runs(*stratum, drawn, rng) for stratum in strata]
    interval = _percentile_interval(_improvement_probabilities(*resampled))
    return _interval_columns("probability_of_improvement", point, interval), True


def _difference(pairs: pd.DataFrame, settings: BootstrapSettings, *names):
    """Mean paired difference A - B over the pairs both feasible, with its interval; and
    whether there is a mean, and an interval."""
    both = pairs[np.isfinite(pairs["cost_a"]) & np.isfinite(pairs["cost_b"])]
    if both.empty:
        return _interval_columns("mean_difference", math.nan, None), False, False
    values = (both["cost_a"] - both["cost_b"]).to_numpy()
    ordered, counts, offsets = _strata(values, both["layout"])
    point = float(values.mean())
    if not _can_vary(counts, settings):
        return _interval_columns("mean_difference", point, None), True, False
    rng = _generator(settings, "difference", *names)
    drawn = _draw_layouts(len(counts), settings, rng)
    resampled = _draw_runs(ordered, counts, offsets, drawn, rng).reshape(settings.reps, -1)
    interval = _percentile_interval(_row_mean(resampled))
    return _interval_columns("mean_difference", point, interval), True, True


def paired_comparison(runs: pd.DataFrame, settings: BootstrapSettings | None = None):
    """For each pair of methods (``method_a`` before ``method_b`` in runs.csv's order) in each
    scheme: ``layouts`` in common, ``pairs`` (module docstring, Pairing), ``a_cheaper``,
    ``b_cheaper``, ``ties`` (equal costs, or both infeasible) and ``a_cheaper_fraction``;
    ``both_feasible_pairs`` and the ``mean_difference`` (cost A - cost B over them; negative:
    A cheaper) with its interval; ``probability_of_improvement`` (that a run of A is cheaper
    than a run of B on the same layout, averaged over the layouts) with its interval; and
    ``interval_note`` (empty, or what is missing and why)."""
    settings = BootstrapSettings() if settings is None else settings
    runs = check_runs(runs)
    runs = runs.assign(effective=effective_cost(runs))
    rows = []
    for scheme in _schemes(runs):
        members = runs[_in_scheme(runs, scheme)]
        methods = list(dict.fromkeys(members["method"]))
        for i, method_a in enumerate(methods):
            first = members[members["method"] == method_a]
            for method_b in methods[i + 1 :]:
                second = members[members["method"] == method_b]
                names = (scheme, method_a, method_b)
                rows.append(_pair_row(first, second, settings, names) | settings.columns())
    return pd.DataFrame(rows, columns=PAIRED_COLUMNS)


def _pair_row(first, second, settings, names) -> dict:
    scheme, method_a, method_b = names
    layouts = [
        layout for layout in dict.fromkeys(first["layout"]) if layout in set(second["layout"])
    ]
    pairs = _pair_runs(first, second)
    a, b = pairs["cost_a"].to_numpy(), pairs["cost_b"].to_numpy()
    row = {
        "scheme": scheme,
        "method_a": method_a,
        "method_b": method_b,
        "layouts": len(layouts),
        "pairs": len(pairs),
        "a_cheaper": int(np.sum(a < b)),
        "b_cheaper": int(np.sum(b < a)),
        "ties": int(np.sum(a == b)),
        "a_cheaper_fraction": float(np.mean(a < b)) if len(pairs) else math.nan,
        "both_feasible_pairs": int(np.sum(np.isfinite(a) & np.isfinite(b))),
    }
    if not layouts:
        empty = _interval_columns("mean_difference", math.nan, None)
        empty |= _interval_columns("probability_of_improvement", math.nan, None)
        return row | empty | {"interval_note": "no layout in common: nothing to pair"}
    difference, has_mean, difference_interval = _difference(pairs, settings, *names)
    improvement, improvement_interval = _improvement(first, second, layouts, settings, *names)
    notes = []
    if pairs.empty:
        notes.append("no runs to pair (no common seed): no wins or mean difference")
    elif not has_mean:
        notes.append("no pair with both runs feasible: no mean difference")
    if not improvement_interval and (difference_interval or not has_mean):
        notes.append(f"probability of improvement: {NOT_ENOUGH_RUNS}")
    elif not improvement_interval:
        notes.append(NOT_ENOUGH_RUNS)
    elif has_mean and not difference_interval:
        notes.append(f"mean difference: {NOT_ENOUGH_RUNS}")
    return row | difference | improvement | {"interval_note": "; ".join(notes)}


def oriented_pairs(paired: pd.DataFrame, method: str) -> pd.DataFrame:
    """The rows of `paired` that involve `method`, each turned so that `method` is
    ``method_a`` (the difference and its interval negated, the counts swapped, the probability
    of improvement p and its interval turned into 1 - p)."""
    as_a = paired[paired["method_a"] == method]
    as_b = paired[paired["method_b"] == method].copy()
    swaps = [("method_a", "method_b"), ("a_cheaper", "b_cheaper")]
    for left, right in swaps:
        as_b[[left, right]] = as_b[[right, left]].to_numpy()
    as_b["a_cheaper_fraction"] = as_b["a_cheaper"] / as_b["pairs"]
    low, high = "mean_difference_ci95_low", "mean_difference_ci95_high"
    as_b["mean_difference"] = -as_b["mean_difference"]
    as_b[[low, high]] = -as_b[[high, low]].to_numpy()
    p = "probability_of_improvement"
    as_b[p] = 1.0 - as_b[p]
    as_b[[f"{p}_ci95_low", f"{p}_ci95_high"]] = (
        1.0 - as_b[[f"{p}_ci95_high", f"{p}_ci95_low"]].to_numpy()
    )
    return pd.concat([as_a, as_b]).sort_index().reset_index(drop=True)


# --- performance profiles ------------------------------------------------------------------------
def profile_taus(scores: pd.DataFrame, tau_max: float | None = None, points: int = 200):
    """Thresholds from 1 to `tau_max` (default: the largest finite ratio to the best, at least
    2), evenly spaced in log: the profile's x axis."""
    if tau_max is None:
        finite = scores["ratio_to_best"].to_numpy()[np.isfinite(scores["ratio_to_best"])]
        tau_max = max(2.0, float(finite.max()) * 1.05) if finite.size else 2.0
    if not math.isfinite(tau_max) or tau_max <= 1.0:
        raise ValueError(f"tau_max = {tau_max!r} is not allowed: a number > 1")
    return np.geomspace(1.0, tau_max, points)


def performance_profile(scores: pd.DataFrame, taus) -> pd.DataFrame:
    """Per scheme (the scheme-less methods in each), method and tau: the ``fraction`` of the
    method's runs whose cost is within ``tau`` times the best feasible cost on their layout
    (an infeasible run never is). Columns ``scheme``, ``method``, ``tau``, ``fraction``."""
    taus = np.asarray(taus, dtype=float)
    tables = []
    for scheme in _schemes(scores):
        members = scores[_in_scheme(scores, scheme)]
        for method, runs in members.groupby("method", sort=False):
            ratio = runs["ratio_to_best"].to_numpy()
            fraction = np.mean(ratio[None, :] <= taus[:, None], axis=1)
            tables.append(
                pd.DataFrame(
                    {"scheme": scheme, "method": method, "tau": taus, "fraction": fraction}
                )
            )
    return pd.concat(tables, ignore_index=True)


def plot_profile(profile: pd.DataFrame, path) -> None:
    """One panel per scheme: each method's fraction of runs within tau of the best, as steps."""
    import matplotlib.pyplot as plt

    from studies.figures import save_figure

    schemes = list(dict.fromkeys(profile["scheme"]))
    methods = list(dict.fromkeys(profile["method"]))
    # One colour and line style per method, the same in every panel (more than 10 methods
    # would repeat matplotlib's default colours).
    colours = plt.get_cmap("tab20").colors
    styles = {
        method: {"color": colours[(2 * i) % 20 + (i // 10) % 2], "linestyle": ("-", "--")[i % 2]}
        for i, method in enumerate(methods)
    }
    figure, axes = plt.subplots(1, len(schemes), figsize=(5.5 * len(schemes), 4.2), squeeze=False)
    for axis, scheme in zip(axes[0], schemes, strict=True):
        for method, curve in profile[profile["scheme"] == scheme].groupby("method", sort=False):
            axis.step(curve["tau"], curve["fraction"], where="post", label=method, **styles[method])
        axis.set(
            xscale="log",
            xlabel="tau (cost / best feasible cost on the layout)",
            ylabel="fraction of runs within tau of the best",
            title=scheme.upper() if scheme != SCHEMELESS else "no scheme",
            ylim=(-0.02, 1.02),
        )
        axis.legend(fontsize=7, loc="lower right")
    save_figure(figure, Path(path))


# --- the tables of a study -----------------------------------------------------------------------
def paired_tables(runs: pd.DataFrame, settings: BootstrapSettings | None = None) -> PairedTables:
    """The normalised scores, their summary and the pairwise table of a study's runs."""
    settings = BootstrapSettings() if settings is None else settings
    scores = normalised_scores(runs)
    return PairedTables(
        scores=scores,
        normalised=normalised_summary(scores, settings),
        paired=paired_comparison(runs, settings),
    )


def write_paired_tables(tables: PairedTables, out_dir) -> list[Path]:
    """Write ``normalised.csv`` and ``paired.csv`` into `out_dir`, each atomically."""
    paths = [Path(out_dir) / "normalised.csv", Path(out_dir) / "paired.csv"]
    write_csv(tables.normalised, paths[0])
    write_csv(tables.paired, paths[1])
    return paths


def _number(value: float) -> str:
    return f"{value:.4g}"  # inf and nan print as such


def _interval_text(row, prefix: str) -> str:
    low, high = getattr(row, f"{prefix}_ci95_low"), getattr(row, f"{prefix}_ci95_high")
    return "-" if math.isnan(low) else f"[{_number(low)}, {_number(high)}]"


def format_paired(tables: PairedTables) -> str:
    """Per scheme, its leader (lowest mean ratio to the best) against every other method: how
    often it is cheaper, the mean paired difference and the probability of improvement."""
    best = tables.normalised[tables.normalised["reference"] == "best"]
    lines = [
        "paired (leader vs other, same layout and seed): cheaper k/n; mean difference leader - "
        "other over the pairs both feasible [95% bootstrap]; P(leader cheaper) [95% bootstrap]"
    ]
    for scheme in _schemes(tables.scores):
        group = best[(best["scheme"] == scheme) | (best["scheme"] == SCHEMELESS)]
        leader = group.loc[group["ratio_mean"].idxmin(), "method"]
        rows = oriented_pairs(tables.paired[tables.paired["scheme"] == scheme], leader)
        if rows.empty:
            continue
        width = max([8, *(len(name) for name in rows["method_b"])])
        for row in rows.itertuples(index=False):
            difference = "-" if math.isnan(row.mean_difference) else f"{row.mean_difference:.4g}"
            line = (
                f"{scheme:<5} {leader} vs {row.method_b:<{width}} cheaper {row.a_cheaper}/"
                f"{row.pairs}  diff {difference:>8} {_interval_text(row, 'mean_difference'):>20}"
                f"  P {row.probability_of_improvement:.3g} "
                f"{_interval_text(row, 'probability_of_improvement')}"
            )
            lines.append(line + (f"  ({row.interval_note})" if row.interval_note else ""))
    return "\n".join(lines)


def _output_dir(study_dir, out_dir) -> Path:
    return Path(study_dir if out_dir is None else out_dir)


def run_tables(
    study_dir="results/compare",
    out_dir=None,
    settings: BootstrapSettings | None = None,
    echo=print,
) -> PairedTables:
    """From a finished study's ``runs.csv``, nothing rerun: write ``summary.csv``,
    ``normalised.csv`` and ``paired.csv`` into `out_dir` (the study's directory by default)
    and print the summary table and the paired comparison of each scheme's leader."""
    runs = read_runs(study_dir)
    tables = paired_tables(runs, settings)
    out = _output_dir(study_dir, out_dir)
    summary = summarize_runs(runs)
    write_csv(summary, out / "summary.csv")
    paths = write_paired_tables(tables, out)
    echo(format_table(summary, tables.normalised))
    echo(format_paired(tables))
    echo(f"wrote {out / 'summary.csv'}, {paths[0]} and {paths[1]}")
    return tables


def run_profile(study_dir="results/compare", out_dir=None, tau_max=None, echo=print):
    """From a finished study's ``runs.csv``: the performance profile of each scheme, written
    as ``profile.csv`` (``scheme``, ``method``, ``tau``, ``fraction``) and ``profile.png``
    into `out_dir` (the study's directory by default)."""
    scores = normalised_scores(read_runs(study_dir))
    profile = performance_profile(scores, profile_taus(scores, tau_max))
    out = _output_dir(study_dir, out_dir)
    write_csv(profile, out / "profile.csv")
    plot_profile(profile, out / "profile.png")
    echo(f"wrote {out / 'profile.csv'} and {out / 'profile.png'}")
    return profile
