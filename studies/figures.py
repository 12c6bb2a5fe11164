"""The paper's figures, each a study: a grid of cells, a tidy CSV and a PNG.

- `convergence` (Fig. 3): DDPG's episode return and cost over training, for w_1 in
  {0.2, 0.5, 0.8}, NOMA and TDMA;
- `weights` (Fig. 4): each method's weighted energy and delay cost for each w_1;
- `trajectory` (Fig. 5): the UAV's 3-D and 2-D paths with the users, the jammer and E's disk;
- `data-size` (Fig. 6): cost against the task size L_k;
- `secrecy` (Fig. 7): cost against the threshold R^sec_min, one line per radius r_E.

Every cell is judged by `model.evaluate`; a run that leaves data unfinished or breaks a
constraint is kept in the CSV with ``feasible = False`` and drawn hollow.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from model.atomic import atomic_path
from model.cost import average_cost
from model.plan import Plan
from model.scenario import Scenario
from studies.files import named_write, write_together
from studies.grid import DEFAULT_EXECUTION, Cell, Execution, cell_file, run_study
from studies.methods import method_spec, require_methods, run_cell, schemes_of
from studies.presets import method_settings

__all__ = [
    "FIGURES",
    "held_figures",
    "plot_convergence",
    "plot_lines",
    "run_figure",
    "save_figure",
    "write_with_figures",
]


@dataclass(frozen=True)
class Figure:
    """One of the paper's figures as a study."""

    name: str
    methods: tuple[str, ...]  # the methods drawn by default
    grid: Callable[[str, dict], list[Cell]]  # (preset, methods' schemes) -> cells
    draw: Callable[[Path, list[Cell], pd.DataFrame, Scenario], pd.DataFrame]


def _sweep(methods, parameter: str, values, seeds=(0,), schemes=None) -> list[Cell]:
    cells = []
    for method in methods:
        for scheme in schemes or schemes_of(method):
            for value in values:
                for seed in seeds:
                    cells.append(Cell(method, scheme, "paper", seed, ((parameter, value),)))
    return cells


# While `held_figures` runs: the PNGs `save_figure` was asked for, as (path, bytes), not written.
_held: list[tuple[Path, bytes]] | None = None


def save_figure(figure, path: Path) -> None:
    """Lay out, write the PNG atomically (an error names `path`) and close the figure; inside
    `held_figures`, keep the PNG for the caller to write with its tables instead."""
    figure.tight_layout()
    try:
        if _held is not None:
            buffer = io.BytesIO()
            figure.savefig(buffer, dpi=130, format="png")
            _held.append((Path(path), buffer.getvalue()))
            return
        with named_write(path), atomic_path(path) as temporary:
            figure.savefig(temporary, dpi=130, format="png")
    finally:
        plt.close(figure)


@contextlib.contextmanager
def held_figures() -> Iterator[list[tuple[Path, bytes]]]:
    """Hold the PNGs drawn meanwhile (`save_figure`) as (path, bytes), so that a study writes
    them and its tables together (`studies.files.write_together`): all or none."""
    global _held
    previous, _held = _held, []
    try:
        yield _held
    finally:
        _held = previous


def write_with_figures(tables: dict, figures) -> list[Path]:
    """Write `tables` (``{path: DataFrame}``) and the held `figures` together."""
    writers = {
        path: (lambda temporary, table=table: table.to_csv(temporary, index=False))
        for path, table in tables.items()
    }
    for path, data in figures:
        writers[path] = lambda temporary, data=data: temporary.write_bytes(data)
    return write_together(writers)


def _method_label(method: str, scheme: str) -> str:
    return method if scheme == "none" else f"{method} {scheme.upper()}"


def plot_lines(axis, table: pd.DataFrame, x: str, y: str, group, label) -> None:
    """Mean over seeds per group, labelled by ``label(*group_values)``; hollow markers where a
    run was infeasible."""
    for keys, members in table.groupby(list(group), sort=False):
        means = members.groupby(x, sort=True).agg(value=(y, "mean"), feasible=("feasible", "all"))
        (line,) = axis.plot(means.index, means["value"], marker="o", label=label(*keys))
        hollow = means[~means["feasible"]]
        axis.plot(
            hollow.index,
            hollow["value"],
            "o",
            color=line.get_color(),  # given, so the colour cycle does not move on
            markerfacecolor="white",
        )


# --- Fig. 3: convergence -------------------------------------------------------------------------
def _convergence_grid(preset: str, methods) -> list[Cell]:
    weights = (0.5,) if preset == "quick" else (0.2, 0.5, 0.8)
    return _sweep([m for m in methods if not method_spec(m).schemeless], "energy_weight", weights)


def _draw_convergence(study, cells, runs, scenario) -> pd.DataFrame:
    logs = []
    for cell in cells:
        path = cell_file(study, cell, "train_log.csv")
        if not path.exists():
            continue
        log = pd.read_csv(path)
        log.insert(0, "energy_weight", dict(cell.overrides)["energy_weight"])
        log.insert(0, "scheme", cell.scheme)
        log.insert(0, "method", cell.method)
        logs.append(log[["method", "scheme", "energy_weight", "episode", "return", "cost"]])
    if not logs:
        raise RuntimeError("convergence needs a trained method (ddpg) that writes a training log")
    table = pd.concat(logs, ignore_index=True)
    labels = [
        f"{_method_label(method, scheme)}, w1 = {weight:g}"
        for method, scheme, weight in table[["method", "scheme", "energy_weight"]].itertuples(
            index=False
        )
    ]
    plot_convergence(table.assign(label=labels), study / "convergence.png")
    return table


def plot_convergence(logs: pd.DataFrame, path: Path) -> None:
    """Fig. 3's two panels from training logs: return and cost per episode, one line per
    ``label``, smoothed by a running mean over a twentieth of the episodes.

    ``logs`` has the columns ``label``, ``episode``, ``return`` and ``cost`` (a `drl.runs`
    training log with a label added); `runs/plot_convergence.py` draws the paper-budget runs
    with it.
    """
    figure, axes = plt.subplots(1, 2, figsize=(11, 4))
    for label, log in logs.groupby("label", sort=False):
        window = max(1, len(log) // 20)
        for axis, column in zip(axes, ("return", "cost"), strict=True):
            smooth = log[column].rolling(window, min_periods=1).mean()
            axis.plot(log["episode"], smooth, label=label)
    axes[0].set(xlabel="episode", ylabel="accumulated reward", title="(a) accumulated reward")
    axes[1].set(xlabel="episode", ylabel="average cost U_c", title="(b) average cost")
    axes[1].legend(fontsize=8)
    save_figure(figure, path)


# --- Fig. 4: weights ---------------------------------------------------------------------------
def _weights_grid(preset: str, methods) -> list[Cell]:
    weights = (0.2, 0.8) if preset == "quick" else (0.2, 0.5, 0.8)
    return _sweep(methods, "energy_weight", weights)


def _draw_weights(study, cells, runs, scenario) -> pd.DataFrame:
    table = runs.copy()
    # The two terms of eq. (25) (AverCost), each from the model's own cost with the other set to 0.
    for weight, rows in table.groupby("energy_weight"):
        weighted = dataclasses.replace(scenario, energy_weight=weight)
        table.loc[rows.index, "energy_cost"] = average_cost(rows["energy_J"], 0.0, weighted)
        table.loc[rows.index, "delay_cost"] = average_cost(0.0, rows["delay_s"], weighted)
    weights = sorted(table["energy_weight"].unique())
    figure, axes = plt.subplots(1, len(weights), figsize=(4 * len(weights), 4), squeeze=False)
    for axis, weight in zip(axes[0], weights, strict=True):
        at = table[table["energy_weight"] == weight]
        means = at.groupby(["method", "scheme"], sort=False)[["energy_cost", "delay_cost"]].mean()
        labels = [_method_label(m, s).replace(" ", "\n") for m, s in means.index]
        axis.bar(labels, means["delay_cost"], label="delay cost")
        axis.bar(labels, means["energy_cost"], bottom=means["delay_cost"], label="energy cost")
        axis.set(title=f"w1 = {weight:g}", ylabel="cost", yscale="log", ylim=(1.0, None))
        axis.tick_params(axis="x", labelsize=8)
    axes[0][0].legend(fontsize=8)
    save_figure(figure, study / "weights.png")
    return table


# --- Fig. 5: trajectory ------------------------------------------------------------------------
def _trajectory_grid(preset: str, methods) -> list[Cell]:
    return [Cell(m, "noma", "paper", 0) for m in methods if "noma" in schemes_of(m)]


def _draw_trajectory(study, cells, runs, scenario) -> pd.DataFrame:
    paths = []
    for cell in cells:
        plan_file = cell_file(study, cell, "plan.csv")
        if not plan_file.exists():  # the method found no plan (its row says why)
            continue
        plan = Plan.from_csv(plan_file)
        positions = plan.positions_m
        paths.append(
            pd.DataFrame(
                {
                    "method": cell.method,
                    "scheme": cell.scheme,
                    "slot": np.arange(len(positions)),
                    "x_m": positions[:, 0],
                    "y_m": positions[:, 1],
                    "z_m": positions[:, 2],
                }
            )
        )
    if not paths:
        raise RuntimeError("trajectory: no method handed over a plan; cells/*.json say why")
    table = pd.concat(paths, ignore_index=True)
    figure = plt.figure(figsize=(11, 4.8))
    axis3 = figure.add_subplot(1, 2, 1, projection="3d")
    axis2 = figure.add_subplot(1, 2, 2)
    for (method, scheme), path in table.groupby(["method", "scheme"], sort=False):
        label = _method_label(method, scheme)
        axis3.plot(path["x_m"], path["y_m"], path["z_m"], label=label)
        axis2.plot(path["x_m"], path["y_m"], label=label)
    users = scenario.users_xy
    angle = np.linspace(0, 2 * np.pi, 100)
    eve = scenario.eve_disk
    disk = eve.centre_xy_m + eve.radius_m * np.stack([np.cos(angle), np.sin(angle)], 1)
    jammer = scenario.jammer_xy
    axis2.scatter(users[:, 0], users[:, 1], marker="^", color="black", label="users")
    axis2.scatter(*jammer, marker="s", color="tab:green", label="jammer J")
    axis2.plot(disk[:, 0], disk[:, 1], color="tab:red", label="E's disk")
    axis3.scatter(users[:, 0], users[:, 1], 0.0, marker="^", color="black")
    axis3.scatter(*jammer, 0.0, marker="s", color="tab:green")
    axis3.plot(disk[:, 0], disk[:, 1], eve.altitude_m, color="tab:red")
    for k, (x, y) in enumerate(users, start=1):
        axis2.annotate(f"U{k}", (x, y), textcoords="offset points", xytext=(4, 4))
    axis3.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)", title="(a) 3-D trajectory")
    axis2.set(xlabel="x (m)", ylabel="y (m)", title="(b) 2-D trajectory", aspect="equal")
    axis2.legend(fontsize=7)
    save_figure(figure, study / "trajectory.png")
    return table


# --- Fig. 6: data size -------------------------------------------------------------------------
def _data_size_grid(preset: str, methods) -> list[Cell]:
    sizes = (50e6, 100e6) if preset == "quick" else (40e6, 60e6, 80e6, 100e6, 120e6)
    return _sweep(methods, "task_bits", sizes)


def _draw_data_size(study, cells, runs, scenario) -> pd.DataFrame:
    table = runs.assign(task_mbit=runs["task_bits"] / 1e6)
    figure, axis = plt.subplots(figsize=(6, 4))
    plot_lines(axis, table, "task_mbit", "cost", ("method", "scheme"), _method_label)
    axis.set(xlabel="task size L_k (Mbit)", ylabel="average cost U_c", yscale="log")
    axis.legend(fontsize=8)
    save_figure(figure, study / "data-size.png")
    return table


# --- Fig. 7: secrecy threshold and eavesdropper uncertainty -------------------------------------
def _secrecy_grid(preset: str, methods) -> list[Cell]:
    thresholds = (0.5e6, 0.9e6) if preset == "quick" else (0.5e6, 0.9e6, 1.3e6, 1.7e6)
    radii = (15.0, 25.0) if preset == "quick" else (15.0, 25.0, 35.0)
    cells = []
    for method in methods:
        for threshold in thresholds:
            for radius in radii:
                overrides = (("min_secrecy_rate_bps", threshold), ("eve_radius_m", radius))
                cells.append(Cell(method, "noma", "paper", 0, overrides))
    return cells


def _draw_secrecy(study, cells, runs, scenario) -> pd.DataFrame:
    table = runs.assign(min_secrecy_mbps=runs["min_secrecy_rate_bps"] / 1e6)
    figure, axis = plt.subplots(figsize=(6, 4))
    plot_lines(
        axis,
        table,
        "min_secrecy_mbps",
        "cost",
        ("method", "eve_radius_m"),
        lambda method, radius: f"{method}, r_E = {radius:g} m",
    )
    axis.set(xlabel="secrecy threshold R_min (Mbps)", ylabel="average cost U_c")
    axis.legend(fontsize=8)
    save_figure(figure, study / "secrecy.png")
    return table


FIGURES: dict[str, Figure] = {
    "convergence": Figure("convergence", ("ddpg",), _convergence_grid, _draw_convergence),
    "weights": Figure("weights", ("local", "sca", "ddpg"), _weights_grid, _draw_weights),
    # The paper's Fig. 5 shows its trained agent: the policies trained with the paper's budget.
    "trajectory": Figure("trajectory", ("sca", "ddpg-shipped"), _trajectory_grid, _draw_trajectory),
    "data-size": Figure("data-size", ("local", "sca", "ddpg"), _data_size_grid, _draw_data_size),
    "secrecy": Figure("secrecy", ("sca", "ddpg"), _secrecy_grid, _draw_secrecy),
}


def run_figure(
    name: str,
    out_dir=None,
    scenario: Scenario | None = None,
    preset: str = "default",
    *,
    methods=None,
    execution: Execution = DEFAULT_EXECUTION,
    echo=print,
) -> pd.DataFrame:
    """Run (or resume) one figure's study; writes ``<name>.csv`` and ``<name>.png``.

    Parameters
    ----------
    name : str
        One of `FIGURES`.
    out_dir : path, optional
        Study directory; ``results/<name>`` by default.
    methods : sequence of str, optional
        The methods to draw; the figure's own by default.
    """
    if name not in FIGURES:
        raise ValueError(f"figure {name!r} is not known; allowed: {', '.join(FIGURES)}")
    figure = FIGURES[name]
    methods = tuple(figure.methods if methods is None else methods)
    scenario = Scenario() if scenario is None else scenario
    require_methods(methods)
    config = {
        "study": name,
        "preset": preset,
        "methods": method_settings(preset, methods),
    }
    out_dir = Path("results") / name if out_dir is None else out_dir
    cells = figure.grid(preset, methods)
    study, rows = run_study(
        out_dir,
        scenario,
        config,
        cells,
        run_cell,
        execution,
        description=name,
    )
    # The table and the figure are one result: written together, or (an error) neither.
    with held_figures() as figures:
        table = figure.draw(study, cells, pd.DataFrame(rows), scenario)
    write_with_figures({study / f"{name}.csv": table}, figures)
    echo(f"wrote {study / f'{name}.csv'} and {study / f'{name}.png'}")
    return table
