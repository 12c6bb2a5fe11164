"""`generalise`: the shipped general policy on layouts it never saw, against SCA/BCD.

Every method plans the paper's layout and the random layouts ``random-0`` ... (their seeds are
in `drl.general.HELD_OUT_LAYOUT_SEEDS`, so no training layout is among them), both schemes, one
seed. Beside the study's ``runs.csv`` (with each cell's certified lower bound), the per-layout
comparisons the studies already have (`studies.paired`: ``normalised.csv``, ``paired.csv``),
and two of its own:

- ``generalise.csv``: per method and scheme, each feasible run's cost over SCA/BCD's on the same
  layout (mean, median, worst), the share of layouts where the method is at or below SCA/BCD and
  where it is below shared-hover, its time to a plan against SCA/BCD's, its decision time and its
  one-off training time;
- ``generalise.png``: cost over SCA/BCD's against the time to a plan (log scale), one point per
  layout and method, the bound's ratio drawn as the floor no plan can go under.

A method's time to a plan is its ``solve_time_s``: SCA/BCD's solve, the heuristics' planning,
the general policy's decisions on the layout (its training was paid once, before the study, and
is ``training_time_s``).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from model.scenario import Scenario
from studies.bounds import with_lower_bounds
from studies.compare import ComparePreset, compare_cells
from studies.figures import held_figures, save_figure, write_with_figures
from studies.grid import DEFAULT_EXECUTION, Execution, run_study
from studies.methods import require_methods, run_cell
from studies.paired import effective_cost, paired_tables
from studies.presets import method_settings

__all__ = ["GENERALISE_METHODS", "HELD_OUT_LAYOUTS", "generalisation_table", "run_generalise"]

GENERALISE_METHODS = ("general", "general+sca", "sca", "shared-hover")
# Random layouts per preset, besides the paper's.
HELD_OUT_LAYOUTS = {"quick": 1, "default": 20, "paper": 50}
REFERENCE = "sca"
HEURISTIC = "shared-hover"


def _per_layout(runs: pd.DataFrame, method: str, scheme: str) -> pd.Series:
    """A method's effective cost (+inf where infeasible) per layout in `scheme`."""
    members = runs[(runs["method"] == method) & (runs["scheme"] == scheme)]
    return pd.Series(effective_cost(members), index=members["layout"].to_numpy())


def generalisation_table(runs: pd.DataFrame) -> pd.DataFrame:
    """Per method and scheme, each run against SCA/BCD's run on the same layout.

    Columns: ``layouts``, ``feasible_runs``, ``cost_over_sca_mean`` / ``_median`` / ``_max``
    (over the layouts where both are feasible; inf where the method's run is infeasible),
    ``at_or_below_sca`` and ``below_shared_hover`` (shares of the method's layouts; an
    infeasible run is never below), ``solve_time_s_mean``, ``time_over_sca_mean`` (the mean of
    the per-layout ratios of time to a plan), ``decision_time_us_mean`` and
    ``training_time_s``. A layout where SCA/BCD found no feasible plan is left out of the ratios.
    """
    rows = []
    for scheme in dict.fromkeys(runs["scheme"]):
        reference = _per_layout(runs, REFERENCE, scheme)
        heuristic = _per_layout(runs, HEURISTIC, scheme)
        reference_time = runs[(runs["method"] == REFERENCE) & (runs["scheme"] == scheme)]
        reference_time = reference_time.set_index("layout")["solve_time_s"]
        for method in dict.fromkeys(runs.loc[runs["scheme"] == scheme, "method"]):
            members = runs[(runs["method"] == method) & (runs["scheme"] == scheme)]
            cost = pd.Series(effective_cost(members), index=members["layout"].to_numpy())
            judged = reference.reindex(cost.index)
            usable = np.isfinite(judged.to_numpy())
            with np.errstate(invalid="ignore"):
                ratio = (cost / judged).to_numpy()[usable]
            below_heuristic = cost.to_numpy() < heuristic.reindex(cost.index).to_numpy()
            time = members.set_index("layout")["solve_time_s"]
            time_ratio = (time / reference_time.reindex(time.index)).to_numpy(dtype=float)
            rows.append(
                {
                    "method": method,
                    "scheme": scheme,
                    "layouts": len(members),
                    "feasible_runs": int(np.isfinite(cost.to_numpy()).sum()),
                    "cost_over_sca_mean": float(np.mean(ratio)) if ratio.size else np.nan,
                    "cost_over_sca_median": float(np.median(ratio)) if ratio.size else np.nan,
                    "cost_over_sca_max": float(np.max(ratio)) if ratio.size else np.nan,
                    "at_or_below_sca": float(np.mean(ratio <= 1.0)) if ratio.size else np.nan,
                    "below_shared_hover": float(np.mean(below_heuristic)),
                    "solve_time_s_mean": float(members["solve_time_s"].mean()),
                    "time_over_sca_mean": float(np.nanmean(time_ratio)),
                    "decision_time_us_mean": float(members["decision_time_us"].mean()),
                    "training_time_s": float(members["training_time_s"].max()),
                }
            )
    return pd.DataFrame(rows)


def _draw(study: Path, runs: pd.DataFrame) -> None:
    """Cost over SCA/BCD's against the time to a plan, one panel per scheme."""
    schemes = list(dict.fromkeys(runs["scheme"]))
    figure, axes = plt.subplots(1, len(schemes), figsize=(5.5 * len(schemes), 4.2), squeeze=False)
    for axis, scheme in zip(axes[0], schemes, strict=True):
        reference = _per_layout(runs, REFERENCE, scheme)
        in_scheme = runs[runs["scheme"] == scheme]
        for method, members in in_scheme.groupby("method", sort=False):
            cost = pd.Series(effective_cost(members), index=members["layout"].to_numpy())
            ratio = (cost / reference.reindex(cost.index)).to_numpy()
            shown = np.isfinite(ratio)
            axis.scatter(
                members["solve_time_s"].to_numpy()[shown], ratio[shown], s=14, label=method
            )
        bound = in_scheme.drop_duplicates("layout").set_index("layout")["lower_bound"]
        floor = (bound / reference.reindex(bound.index)).to_numpy()
        if np.isfinite(floor).any():
            axis.axhline(np.nanmean(floor), color="k", ls="--", lw=1, label="lower bound (mean)")
        axis.axhline(1.0, color="grey", lw=0.8)
        axis.set(
            xscale="log",
            xlabel="time to a plan on the layout (s)",
            ylabel="cost / SCA/BCD's cost on the layout",
            title=scheme.upper(),
        )
        axis.legend(fontsize=8)
    save_figure(figure, study / "generalise.png")


def run_generalise(
    out_dir="results/generalise",
    scenario: Scenario | None = None,
    preset: str = "default",
    *,
    methods=GENERALISE_METHODS,
    execution: Execution = DEFAULT_EXECUTION,
    echo=print,
) -> pd.DataFrame:
    """Run (or resume) the generalisation study; writes ``runs.csv``, ``normalised.csv``,
    ``paired.csv``, ``generalise.csv`` and ``generalise.png`` and returns the generalisation
    table. `methods` must include ``sca`` (the reference) and ``shared-hover``."""
    if preset not in HELD_OUT_LAYOUTS:
        allowed = ", ".join(HELD_OUT_LAYOUTS)
        raise ValueError(f"preset = {preset!r} is not known; allowed: {allowed}")
    methods = list(dict.fromkeys(methods))
    missing = [m for m in (REFERENCE, HEURISTIC) if m not in methods]
    if missing:
        raise ValueError(
            f"methods: {', '.join(missing)} missing; the generalisation study compares every "
            f"method with {REFERENCE} and {HEURISTIC} on each layout"
        )
    method_settings(preset, methods)  # an unknown name is refused before anything runs
    require_methods(methods)
    scenario = Scenario() if scenario is None else scenario
    layouts = ComparePreset(preset, HELD_OUT_LAYOUTS[preset], (0,))
    config = {
        "study": "generalise",
        "preset": preset,
        "random_layouts": layouts.random_layouts,
        "methods": method_settings(preset, methods),
    }
    cells = compare_cells(layouts, methods)
    study, rows = run_study(
        out_dir,
        scenario,
        config,
        cells,
        run_cell,
        execution,
        description="generalise",
    )
    runs = with_lower_bounds(pd.DataFrame(rows), cells, scenario)
    tables = paired_tables(runs)
    table = generalisation_table(runs)
    # The tables and the figure are one result: replaced together, or (an error) none of them.
    with held_figures() as figures:
        _draw(study, runs)
    write_with_figures(
        {
            study / "runs.csv": runs,
            study / "normalised.csv": tables.normalised,
            study / "paired.csv": tables.paired,
            study / "generalise.csv": table,
        },
        figures,
    )
    with pd.option_context("display.width", 160, "display.max_columns", 20):
        echo(table.round(4).to_string(index=False))
    echo(f"wrote {study / 'generalise.csv'} and {study / 'generalise.png'} beside runs.csv")
    return table
