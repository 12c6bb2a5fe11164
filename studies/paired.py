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

import copy
import csv
import math
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd

from studies.files import named_write
from studies.grid import reading_study
from studies.tables import SUMMARY_METRICS, format_table, summarize_runs, write_csvs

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
# Columns of runs.csv that hold numbers (besides cost and seed, checked on their own); a cell of
# one of them that is not a number is refused. Other columns (a sweep's parameter) are numbers
# where every cell is one, text otherwise.
NUMBER_COLUMNS = (
    *(name for name in SUMMARY_METRICS if name != "cost"),
    "num_slots",
    "lower_bound",
    "gap_to_bound",
)
TEXT_COLUMNS = ("method", "scheme", "layout", "no_plan")
_TRUTH = {"True": True, "False": False, "true": True, "false": False}


def _place(lines, row: int) -> str:
    """Where row `row` (from 0) is: its line of the file, or its row of a table (from 1)."""
    return f"row {row + 1}" if lines is None else f"line {lines[row]}"


def _numbers(column: pd.Series, name: str, source, lines, finite=False) -> pd.Series:
    """`column` as floats (an empty cell NaN), refused naming the first cell that is not a
    number (or, with `finite`, that is written as inf or NaN)."""
    text = column.astype(object)
    values = pd.to_numeric(text.where(text.astype(str).str.strip() != "", None), errors="coerce")
    unreadable = values.isna() & text.notna() & (text.astype(str).str.strip() != "")
    words = text.astype(str).str.strip().str.lower()
    written_nan = words.isin(["nan", "-nan", "+nan"]) & text.map(
        lambda value: isinstance(value, str)
    )
    infinite = pd.Series(np.isinf(values.to_numpy(dtype=float)), index=values.index)
    unreadable &= ~written_nan
    if finite and (written_nan | infinite).any():
        bad = written_nan | infinite
        row = int(np.flatnonzero(bad.to_numpy())[0])
        raise ValueError(
            f"{source}: {name} = {text.iloc[row]!r} in {_place(lines, row)} is not a finite "
            "number: inf and NaN are no result (a run without a plan leaves it empty)"
        )
    if unreadable.any() or written_nan.any():
        row = int(np.flatnonzero((unreadable | written_nan).to_numpy())[0])
        hint = " (an empty cost is a run without a plan)" if name == "cost" else ""
        raise ValueError(
            f"{source}: {name} = {text.iloc[row]!r} in {_place(lines, row)} is not a number{hint}"
        )
    return values.astype(float)


def _truths(column: pd.Series, source, lines) -> pd.Series:
    """`feasible` as booleans: True or False (an empty cell is False: a run without a plan);
    anything else is refused, naming it (it used to make the column text, where "False" is
    true)."""

    def truth(value):
        if isinstance(value, bool | np.bool_):
            return bool(value)
        if value is None or (isinstance(value, float) and math.isnan(value)) or value == "":
            return False
        if isinstance(value, str) and value.strip() in _TRUTH:
            return _TRUTH[value.strip()]
        if isinstance(value, int | np.integer) and value in (0, 1):
            return bool(value)
        return None

    values = column.astype(object).map(truth)
    bad = values.isna().to_numpy()
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"{source}: feasible = {column.iloc[row]!r} in {_place(lines, row)} is not True or "
            "False"
        )
    return values.astype(bool)


def check_runs(runs: pd.DataFrame, source="runs", lines=None) -> pd.DataFrame:
    """`runs` with ``cost`` as numbers and ``feasible`` as booleans, refused (ValueError naming
    `source`, the row, or with `lines` (the file's line of each row) the line, and the column)
    if a column is missing, it is empty, a cost is not a finite number (empty is a run without
    a plan, which must be infeasible), ``feasible`` is not True or False, a seed is not an
    integer >= 0, a method, scheme or layout is empty, a number column holds text, or a method
    has two runs with the same scheme, layout and seed."""
    missing = [column for column in REQUIRED_COLUMNS if column not in runs]
    if missing:
        raise ValueError(
            f"{source}: no column {', '.join(missing)}; a study's runs.csv has "
            f"{', '.join(REQUIRED_COLUMNS)}"
        )
    if runs.empty:
        raise ValueError(f"{source}: no runs: nothing to compare")
    runs = runs.reset_index(drop=True)
    for name in ("method", "scheme", "layout"):
        empty = runs[name].isna() | (runs[name].astype(str).str.strip() == "")
        if empty.any():
            row = int(np.flatnonzero(empty.to_numpy())[0])
            raise ValueError(f"{source}: {name} is empty in {_place(lines, row)}")
    seed = _numbers(runs["seed"], "seed", source, lines, finite=True)
    bad_seed = (seed < 0) | (seed != np.floor(seed))
    if bad_seed.any():
        row = int(np.flatnonzero(bad_seed.to_numpy())[0])
        raise ValueError(
            f"{source}: seed = {runs['seed'].iloc[row]!r} in {_place(lines, row)} is not an "
            "integer >= 0"
        )
    keys = ["method", "scheme", "layout", "seed"]
    checked = runs.copy()
    checked["seed"] = seed.astype(np.int64)
    checked["layout"] = checked["layout"].astype(str)
    repeated = checked[checked.duplicated(keys, keep=False)]
    if not repeated.empty:
        first = repeated.iloc[0]
        # The rows of the first repeated run only, not of every repeated one.
        count = int((repeated[keys] == first[keys]).all(axis=1).sum())
        raise ValueError(
            f"{source}: {count} rows for method "
            f"{first['method']}, scheme {first['scheme']}, layout {first['layout']}, seed "
            f"{first['seed']}: one run per method, scheme, layout and seed"
        )
    # A cost of inf or NaN is no result: `evaluate` gives finite figures, and a run without a
    # plan leaves the cost empty.
    checked["cost"] = _numbers(checked["cost"], "cost", source, lines, finite=True)
    checked["feasible"] = _truths(checked["feasible"], source, lines)
    planless = checked["feasible"] & checked["cost"].isna()
    if planless.any():
        row = int(np.flatnonzero(planless.to_numpy())[0])
        raise ValueError(
            f"{source}: cost is empty in {_place(lines, row)} but feasible is True: a feasible "
            "run has a cost"
        )
    for name in checked.columns:
        if name in NUMBER_COLUMNS or name.startswith("violations_"):
            checked[name] = _numbers(checked[name], name, source, lines)
    return checked


def _row_lines(path: Path, width: int, source) -> np.ndarray:
    """The line of the file each data row starts on, every row checked to have `width` fields
    (a row cut short would otherwise be read as a run with empty fields)."""
    lines = []
    with open(path, newline="", encoding="utf-8") as handle:
        reader = csv.reader(handle)
        start = 1
        for number, fields in enumerate(reader):
            if number > 0 and fields:  # blank lines are skipped, as pandas does
                if len(fields) != width:
                    raise ValueError(
                        f"{source}: line {start} has {len(fields)} fields; the header has "
                        f"{width} (a row cut short?)"
                    )
                lines.append(start)
            start = reader.line_num + 1
    return np.asarray(lines, dtype=np.int64)


def read_runs(study_dir) -> pd.DataFrame:
    """A study's ``runs.csv``, checked (`check_runs`); ValueError naming the file if there is
    none or it cannot be read, and the file, its line and the column for a row that is cut
    short or a cell that is not what its column holds."""
    path = Path(study_dir) / "runs.csv"
    if not path.is_file():
        raise ValueError(
            f"{Path(study_dir)} holds no runs.csv: point --study at a finished study such as "
            "results/compare (`uavmec study compare` writes it)"
        )
    try:
        # Every cell as its text: the checks decide what each column holds and name a cell
        # that does not fit, instead of pandas turning a column to text for one bad cell.
        runs = pd.read_csv(path, dtype=str, keep_default_na=False)
        lines = _row_lines(path, len(runs.columns), path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as error:
        raise ValueError(f"{path}: cannot be read as a table ({error})") from None
    except csv.Error as error:
        raise ValueError(f"{path}: cannot be read as a table ({error})") from None
    checked = check_runs(runs, str(path), lines)
    for name in checked.columns:  # a sweep's parameter: a number column if every cell is one
        if name in TEXT_COLUMNS or checked[name].dtype != object:
            continue
        values = pd.to_numeric(checked[name].replace("", None), errors="coerce")
        if not (values.isna() & (checked[name] != "")).any():
            checked[name] = values.astype(float)
    return checked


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


# Drawn run costs held at once, per side (8 bytes each): the bootstrap goes through its
# resamples in chunks of this many values, so its memory does not grow with the runs (a whole
# (reps, slots, runs) draw of 100 seeds on 2 layouts took gigabytes, 20 000 seeds ran out).
_DRAW_BUDGET = 1 << 20


def _chunks(reps: int, width: int) -> list[slice]:
    """Slices of the resamples, each of at most `_DRAW_BUDGET` values (at least one row) of
    `width` values a resample."""
    rows = max(1, _DRAW_BUDGET // max(1, width))
    return [slice(start, min(start + rows, reps)) for start in range(0, reps, rows)]


def _drawn_chunks(ordered, counts, offsets, drawn, rng, most=None):
    """`_draw_runs` of `drawn` resample by resample in `_chunks`, yielding (slice, values):
    the same values from the same stream (each draw is taken in turn, whatever the chunk),
    in bounded memory. `most` (at least the most runs of a layout) sizes the chunks, so that
    two sides drawn side by side go in the same chunks."""
    most = int(counts.max()) if most is None else most
    for rows in _chunks(len(drawn), drawn.shape[1] * most):
        yield rows, _draw_runs(ordered, counts, offsets, drawn[rows], rng)


def _replicates(ordered, counts, offsets, drawn, rng, statistics) -> list[np.ndarray]:
    """Each of `statistics` (functions of (resamples, values) with NaN padding, one value a
    resample) over the resamples `drawn`, computed chunk by chunk."""
    results = [np.empty(len(drawn)) for _ in statistics]
    for rows, values in _drawn_chunks(ordered, counts, offsets, drawn, rng):
        flat = values.reshape(values.shape[0], -1)
        for result, statistic in zip(results, statistics, strict=True):
            result[rows] = statistic(flat)
    return results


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
        means, iqms = _replicates(
            ordered, counts, offsets, drawn, rng, (_row_mean, interquartile_mean)
        )
        intervals = (_percentile_interval(means), _percentile_interval(iqms))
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
    ``seed_b``, ``cost_a``, ``cost_b`` (their ``effective`` column: +inf if infeasible), in the
    order of A's runs, then of B's.

    Built from the pairs that exist (same seed, or a run alone on its layout), not by pairing
    every run with every run of its layout first, which needs memory growing with the square
    of the runs a layout has.
    """
    sides = []
    for index, runs in (("i", first), ("j", second)):
        sides.append(
            pd.DataFrame(
                {
                    "layout": runs["layout"].to_numpy(),
                    "seed": runs["seed"].to_numpy(),
                    index: np.arange(len(runs)),
                    "alone": runs.groupby("layout")["seed"].transform("size").eq(1).to_numpy(),
                }
            )
        )
    left, right = sides
    found = [
        left.merge(right, on=["layout", "seed"])[["i", "j"]],
        left.merge(right.loc[right["alone"], ["layout", "j"]], on="layout")[["i", "j"]],
        left.loc[left["alone"], ["layout", "i"]].merge(right, on="layout")[["i", "j"]],
    ]
    found = pd.concat(found, ignore_index=True)
    # Each pair once, in A's order, then B's (the order of pandas' merge on the layout).
    keys = np.unique(found["i"].to_numpy(np.int64) * max(1, len(second)) + found["j"].to_numpy())
    i, j = keys // max(1, len(second)), keys % max(1, len(second))
    return pd.DataFrame(
        {
            "layout": first["layout"].to_numpy()[i],
            "seed_a": first["seed"].to_numpy()[i],
            "seed_b": second["seed"].to_numpy()[j],
            "cost_a": first["effective"].to_numpy()[i],
            "cost_b": second["effective"].to_numpy()[j],
        }
    )


def probability_of_improvement(cost_a, cost_b) -> float:
    """On one task: the probability that a run of A is cheaper than a run of B, ties a half
    (rliable's per-task Mann-Whitney U / (n_a n_b), lower cost better); +inf ties +inf."""
    a = np.asarray(cost_a, dtype=float)[None, None, :]
    b = np.asarray(cost_b, dtype=float)[None, None, :]
    return float(_improvement_probabilities(a, b)[0])


def _improvement_probabilities(a: np.ndarray, b: np.ndarray, levels=None) -> np.ndarray:
    """(reps,) from resampled (reps, slots, runs) costs of A and B (NaN padding): per slot the
    probability of improvement of its layout's draws, averaged over the slots.

    Counted by sorting, not by comparing every run of A with every run of B (which needs
    memory growing with the square of the runs): per slot, each run of A is cheaper than the
    runs of B above it and ties those equal to it. The sums are of halves, exact in floats.
    With `levels`, `a` and `b` hold ranks 0 .. levels - 1 (as floats) instead of costs.
    """
    reps, slots = a.shape[:2]
    a, b = a.reshape(reps * slots, -1), b.reshape(reps * slots, -1)
    present_a, present_b = ~np.isnan(a), ~np.isnan(b)
    # Costs as ranks among all of them (inf the highest), each slot's in a block of its own:
    # one sort and one search then serve every slot. B's padding sorts at its block's end.
    values = np.concatenate([a[present_a], b[present_b]])
    if levels is None:
        levels, codes = np.unique(values, return_inverse=True)
        levels = len(levels)
    else:
        codes = values.astype(np.int64)
    block = np.int64(levels + 1)
    row = np.arange(reps * slots, dtype=np.int64)[:, None]
    b_keys = np.where(present_b, 0, levels).astype(np.int64)
    b_keys[present_b] = codes[present_a.sum() :]
    b_sorted = np.sort((row * block + b_keys).ravel())
    a_rows = np.broadcast_to(row, a.shape)[present_a]
    a_keys = a_rows * block + codes[: present_a.sum()]
    start = a_rows * b.shape[1]
    below = np.searchsorted(b_sorted, a_keys, side="left") - start
    not_above = np.searchsorted(b_sorted, a_keys, side="right") - start
    n_b = present_b.sum(axis=1)
    score = (n_b[a_rows] - not_above) + 0.5 * (not_above - below)
    totals = np.bincount(a_rows, weights=score, minlength=reps * slots)
    pairs = present_a.sum(axis=1) * n_b
    return (totals / pairs).reshape(reps, slots).mean(axis=-1)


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
    # All of A's draws come before B's in the stream: B's generator starts where A's draws
    # end, found by drawing them once unused, so that both sides go chunk by chunk.
    most = int(max(stratum[1].max() for stratum in strata))
    # The draws only compare costs: draw their ranks among both sides' costs instead (exact
    # small integers in floats), which spares ranking every chunk of draws again.
    levels, ranks = np.unique(np.concatenate([strata[0][0], strata[1][0]]), return_inverse=True)
    split = len(strata[0][0])
    strata = [
        (ranks[:split].astype(float), *strata[0][1:]),
        (ranks[split:].astype(float), *strata[1][1:]),
    ]
    skipping = copy.deepcopy(rng)
    for _ in _drawn_chunks(*strata[0], drawn, skipping, most):
        pass
    probabilities = np.empty(len(drawn))
    for (rows, a), (_, b) in zip(
        _drawn_chunks(*strata[0], drawn, rng, most),
        _drawn_chunks(*strata[1], drawn, skipping, most),
        strict=True,
    ):
        probabilities[rows] = _improvement_probabilities(a, b, len(levels))
    interval = _percentile_interval(probabilities)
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
    (means,) = _replicates(ordered, counts, offsets, drawn, rng, (_row_mean,))
    interval = _percentile_interval(means)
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
    from studies.figures import save_figure

    save_figure(_profile_figure(profile), Path(path))


def _profile_figure(profile: pd.DataFrame):
    """The figure of `plot_profile`."""
    import matplotlib.pyplot as plt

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
    return figure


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
    """Write ``normalised.csv`` and ``paired.csv`` into `out_dir`, together (both or none)."""
    paths = [Path(out_dir) / "normalised.csv", Path(out_dir) / "paired.csv"]
    return write_csvs({paths[0]: tables.normalised, paths[1]: tables.paired})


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
    with reading_study(study_dir):
        runs = read_runs(study_dir)
        tables = paired_tables(runs, settings)
        out = _output_dir(study_dir, out_dir)
        summary = summarize_runs(runs)
        # The three tables are one result: replaced together, or (an error) none of them.
        paths = write_csvs(
            {
                out / "summary.csv": summary,
                out / "normalised.csv": tables.normalised,
                out / "paired.csv": tables.paired,
            }
        )
    echo(format_table(summary, tables.normalised))
    echo(format_paired(tables))
    echo(f"wrote {paths[0]}, {paths[1]} and {paths[2]}")
    return tables


def run_profile(study_dir="results/compare", out_dir=None, tau_max=None, echo=print):
    """From a finished study's ``runs.csv``: the performance profile of each scheme, written
    as ``profile.csv`` (``scheme``, ``method``, ``tau``, ``fraction``) and ``profile.png``
    into `out_dir` (the study's directory by default)."""
    with reading_study(study_dir):
        scores = normalised_scores(read_runs(study_dir))
        profile = performance_profile(scores, profile_taus(scores, tau_max))
        out = _output_dir(study_dir, out_dir)

        # profile.csv and profile.png together: the figure is written (atomically) after the
        # table's temporary file and before its rename, so an error leaves both as they were.
        def figure() -> None:
            with named_write(out / "profile.png"):
                plot_profile(profile, out / "profile.png")

        write_csvs({out / "profile.csv": profile}, last=figure)
    echo(f"wrote {out / 'profile.csv'} and {out / 'profile.png'}")
    return profile
