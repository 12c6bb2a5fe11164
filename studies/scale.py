"""`scale`: cost and runtime of the optimiser and the agent as the system grows.

Two sweeps on one grid: the number of users K (seeded random layouts of K users, every other
parameter the scenario's) and the UAV's energy budget E_S^max - E_S^min (the paper's layout).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import pandas as pd

from model.scenario import Scenario
from studies.bounds import with_lower_bounds
from studies.figures import plot_lines, save_figure
from studies.grid import DEFAULT_EXECUTION, Cell, Execution, run_study
from studies.methods import require_methods, run_cell, schemes_of
from studies.presets import method_settings
from studies.tables import write_csv

__all__ = ["run_scale", "scale_cells"]

USERS = {"quick": (2, 4), "default": (2, 4, 6, 8, 10), "paper": (2, 4, 6, 8, 10)}
BUDGETS_J = {
    "quick": (15e3, 20e3),
    "default": (10e3, 15e3, 20e3, 30e3),
    "paper": (10e3, 15e3, 20e3, 30e3),
}


def _scheme(method: str, scheme: str) -> str:
    return scheme if scheme in schemes_of(method) else "none"


def scale_cells(preset: str, methods, scheme: str = "noma") -> list[Cell]:
    """K on random layout 0, and the energy budget on the paper's layout."""
    cells = [
        Cell(method, _scheme(method, scheme), "random-0", 0, (("num_users", k),))
        for method in methods
        for k in USERS[preset]
    ]
    cells += [
        Cell(method, _scheme(method, scheme), "paper", 0, (("uav_energy_budget_j", budget),))
        for method in methods
        for budget in BUDGETS_J[preset]
    ]
    return cells


def _draw(study: Path, runs: pd.DataFrame) -> None:
    """Cost and runtime against K and against the budget, the cost beside the certified lower
    bound; hollow where a run is infeasible. A method that found no plan has no point: its time
    to give up is no solve time."""
    found = runs.get("no_plan", pd.Series("", index=runs.index)).fillna("").astype(str) == ""
    runs = runs.assign(plotted_time_s=runs["solve_time_s"].where(found))
    figure, axes = plt.subplots(2, 2, figsize=(10, 7))
    for column, (cost_axis, time_axis), unit in (
        ("num_users", axes[:, 0], 1.0),
        ("uav_energy_budget_j", axes[:, 1], 1e3),
    ):
        sweep = runs.dropna(subset=[column])
        sweep = sweep.assign(x=sweep[column] / unit)
        plot_lines(cost_axis, sweep, "x", "cost", ("method",), str)
        if "lower_bound" in sweep:
            bound = sweep.groupby("x")["lower_bound"].min()
            cost_axis.plot(bound.index, bound.to_numpy(), "k--", label="lower bound")
        plot_lines(time_axis, sweep, "x", "plotted_time_s", ("method",), str)
        label = "users K" if column == "num_users" else "UAV energy budget (kJ)"
        cost_axis.set(xlabel=label, ylabel="average cost U_c", yscale="log")
        time_axis.set(xlabel=label, ylabel="solve / training time (s)", yscale="log")
        cost_axis.legend(fontsize=8)
    save_figure(figure, study / "scale.png")


def run_scale(
    out_dir="results/scale",
    scenario: Scenario | None = None,
    preset: str = "default",
    *,
    methods=("sca", "ddpg"),
    execution: Execution = DEFAULT_EXECUTION,
    echo=print,
) -> pd.DataFrame:
    """Run (or resume) the scale study; writes ``scale.csv`` and ``scale.png``."""
    scenario = Scenario() if scenario is None else scenario
    require_methods(methods)
    config = {"study": "scale", "preset": preset, "methods": method_settings(preset, methods)}
    cells = scale_cells(preset, methods)
    study, rows = run_study(
        out_dir,
        scenario,
        config,
        cells,
        run_cell,
        execution,
        description="scale",
    )
    runs = with_lower_bounds(pd.DataFrame(rows), cells, scenario)
    _draw(study, runs)
    write_csv(runs, study / "scale.csv")
    echo(f"wrote {study / 'scale.csv'} and {study / 'scale.png'}")
    return runs
