"""Tables of a study: written atomically, summarised with confidence intervals, printed."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy import stats

from studies.files import write_together

__all__ = ["format_table", "summarize_runs", "write_csv", "write_csvs"]

# The time columns a study's run row has beside `Evaluation.table_row`'s (`studies.methods.
# run_cell`): the time to a plan, a policy's time per decision and one-off training.
TIMING_COLUMNS = ("solve_time_s", "decision_time_us", "training_time_s")

# The run columns a summary gives the mean and confidence interval of.
SUMMARY_METRICS = (
    "cost",
    "energy_J",
    "delay_s",
    "unfinished_bits",
    "uav_energy_J",
    *TIMING_COLUMNS,
)


def write_csv(table: pd.DataFrame, path) -> None:
    """Write a table as CSV in one rename: readers never see half a file; an error names
    `path`."""
    write_csvs({path: table})


def write_csvs(tables, last=None) -> list:
    """Write several tables (``{path: DataFrame}``) together, and `last` (a function that
    writes one more file atomically) before they are renamed (`studies.files.write_together`):
    all are replaced, or on an error none is and the error names the file."""
    writers = {
        path: (lambda temporary, table=table: table.to_csv(temporary, index=False))
        for path, table in tables.items()
    }
    return write_together(writers, last)


def _interval(values: np.ndarray) -> tuple[float, float, float, float]:
    """Mean, sample standard deviation and the two-sided 95% Student-t interval."""
    values = values[~np.isnan(values)]
    n = values.size
    if n == 0:
        return (math.nan,) * 4
    mean = float(values.mean())
    if n == 1:
        return mean, math.nan, math.nan, math.nan
    std = float(values.std(ddof=1))
    half = float(stats.t.ppf(0.975, n - 1)) * std / math.sqrt(n)
    return mean, std, mean - half, mean + half


def _no_plan_count(members: pd.DataFrame) -> int:
    """Runs whose method handed over no plan (a reason in ``no_plan``)."""
    if "no_plan" not in members:
        return 0
    # An all-empty column reads back from CSV as float NaN: cast before filling.
    return int(members["no_plan"].astype(object).fillna("").astype(str).str.len().gt(0).sum())


def summarize_runs(runs: pd.DataFrame, group=("method", "scheme")) -> pd.DataFrame:
    """Per method and scheme: mean, std and 95% CI of each metric over layouts and seeds.

    `cost_ratio_to_best` divides each group's mean cost by the lowest mean cost among the groups
    whose every run is feasible (infeasible runs leave data unfinished or break a constraint, so
    their cost is no achievement); `feasible_runs` says how many of the `runs` were feasible and
    `no_plan_runs` how many handed over no plan at all (left out of every mean). Where the runs
    carry ``gap_to_bound`` (`studies.bounds.with_lower_bounds`), `gap_to_bound_mean` is its mean
    over the group's feasible runs.
    """
    rows = []
    violation_columns = [c for c in runs.columns if c.startswith("violations_")]
    for keys, members in runs.groupby(list(group), sort=False):
        row = dict(zip(group, keys, strict=True))
        row["runs"] = len(members)
        row["feasible_runs"] = int(members["feasible"].astype(bool).sum())
        row["no_plan_runs"] = _no_plan_count(members)
        for metric in SUMMARY_METRICS:
            # A runs.csv of an older study may lack a metric: its statistics are empty.
            values = members[metric] if metric in members else pd.Series(math.nan, members.index)
            mean, std, low, high = _interval(values.to_numpy(dtype=float))
            row[f"{metric}_mean"] = mean
            row[f"{metric}_std"] = std
            row[f"{metric}_ci95_low"] = low
            row[f"{metric}_ci95_high"] = high
        # min_count keeps a run without a plan out of the mean instead of counting it as 0.
        per_run = members[violation_columns].sum(axis=1, min_count=1)
        row["violation_slots_mean"] = float(per_run.mean())
        if "gap_to_bound" in members:
            # Over the feasible runs only: an infeasible run has no gap (studies.bounds).
            gaps = members["gap_to_bound"].to_numpy(dtype=float)
            row["gap_to_bound_mean"] = (
                float(gaps[~np.isnan(gaps)].mean()) if (~np.isnan(gaps)).any() else math.nan
            )
        rows.append(row)
    summary = pd.DataFrame(rows)
    feasible = summary["feasible_runs"] == summary["runs"]
    best = summary.loc[feasible, "cost_mean"].min() if feasible.any() else math.nan
    summary["cost_ratio_to_best"] = summary["cost_mean"] / best
    return summary


def _gap_text(gap: float) -> str:
    """The mean gap to the lower bound as a percentage; "-" without a feasible run."""
    return f" {'-':>7}" if math.isnan(gap) else f" {100.0 * gap:>6.1f}%"


def _normalised_text(summary: pd.DataFrame, normalised: pd.DataFrame | None) -> list[str]:
    """Per summary row: its mean ratio to the best run on each layout and its wins
    (`studies.paired.normalised_summary`, reference ``best``), or nothing without one."""
    if normalised is None:
        return [""] * len(summary)
    best = normalised[normalised["reference"] == "best"].set_index(["method", "scheme"])
    texts = []
    for method, scheme in summary[["method", "scheme"]].itertuples(index=False):
        row = best.loc[(method, scheme)]
        wins = f"{row['wins']}/{row['runs']}"
        texts.append(f" {row['ratio_mean']:>7.3g} {wins:>6}")
    return texts


def format_table(summary: pd.DataFrame, normalised: pd.DataFrame | None = None) -> str:
    """The summary as a readable fixed-width table; with `normalised`
    (`studies.paired.normalised_summary`) also "norm.", the mean over runs of the cost over the
    best feasible cost on the run's layout, and "wins", the runs that are the cheapest of their
    scheme on their layout."""
    width = max([14, *(len(str(name)) for name in summary["method"])])
    paired_text = _normalised_text(summary, normalised)
    lines = [
        f"{'method':<{width}} {'scheme':<6} {'runs':>4} {'feasible':>8} {'cost mean':>10} "
        f"{'95% CI':>21} {'x best':>7} {'delay s':>9} {'energy J':>9} {'viol.':>6} "
        f"{'solve s':>9}"
        + (f" {'gap':>7}" if "gap_to_bound_mean" in summary else "")
        + (f" {'norm.':>7} {'wins':>6}" if normalised is not None else "")
    ]
    for row, paired in zip(summary.itertuples(index=False), paired_text, strict=True):
        ci = (
            f"[{row.cost_ci95_low:.4g}, {row.cost_ci95_high:.4g}]"
            if not math.isnan(row.cost_ci95_low)
            else "-"
        )
        lines.append(
            f"{row.method:<{width}} {row.scheme:<6} {row.runs:>4} {row.feasible_runs:>8} "
            f"{row.cost_mean:>10.4g} {ci:>21} {row.cost_ratio_to_best:>7.3g} "
            f"{row.delay_s_mean:>9.4g} {row.energy_J_mean:>9.4g} "
            f"{row.violation_slots_mean:>6.3g} {row.solve_time_s_mean:>9.3g}"
            + (_gap_text(row.gap_to_bound_mean) if "gap_to_bound_mean" in summary else "")
            + paired
        )
    if "no_plan_runs" in summary:
        for row in summary[summary["no_plan_runs"] > 0].itertuples(index=False):
            lines.append(
                f"{row.method} {row.scheme}: {row.no_plan_runs} of {row.runs} run(s) found no "
                "plan (runs.csv, column no_plan, says why)"
            )
    return "\n".join(lines)
