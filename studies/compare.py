"""`compare`: every method on the same scenarios, judged by the same `evaluate`.

On the paper's layout and a set of seeded random layouts, each method runs for each scheme and
seed; `runs.csv` has one row per run and `summary.csv` the mean, standard deviation and 95%
confidence interval per method and scheme with the ratio to the best; `normalised.csv` and
`paired.csv` compare the methods layout by layout (`studies.paired`). Presets size the run:
``quick`` is a smoke test, ``default`` fits a 2-core machine in minutes, ``paper`` uses the
paper's budgets.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from model.scenario import Scenario
from studies.bounds import with_lower_bounds
from studies.grid import DEFAULT_EXECUTION, Cell, Execution, run_study
from studies.methods import (
    METHODS,
    method_spec,
    optional_methods_missing,
    require_methods,
    run_cell,
)
from studies.paired import format_paired, paired_tables
from studies.presets import method_settings
from studies.tables import format_table, summarize_runs, write_csvs

__all__ = [
    "COMPARE_GROUPS",
    "PRESETS",
    "ComparePreset",
    "compare_cells",
    "compare_methods",
    "run_compare",
]


@dataclass(frozen=True)
class ComparePreset:
    """How big a comparison is: random layouts and seeds (each method's settings are its
    `MethodSpec`'s at the preset of the same name)."""

    name: str
    random_layouts: int
    seeds: tuple[int, ...]


PRESETS: dict[str, ComparePreset] = {
    "quick": ComparePreset("quick", 1, (0,)),
    "default": ComparePreset("default", 2, (0,)),
    "paper": ComparePreset("paper", 10, (0, 1, 2)),
}


# The compare's two tables. "main": the methods that plan a layout without training on it (the
# heuristics, SCA/BCD, the shipped policies); "from-scratch": the learners that train inside
# each cell at the preset's budget (30 DDPG episodes at the default preset), a table of their
# own because their cost says how far that budget gets, not what learning can reach.
COMPARE_GROUPS = ("main", "from-scratch")


def compare_methods(group: str = "main") -> tuple[str, ...]:
    """The methods a comparison of `group` runs by default: every registered one marked
    ``in_compare`` whose ``trains_in_cell`` is the group's."""
    if group not in COMPARE_GROUPS:
        raise ValueError(f"group = {group!r} is not known; allowed: {', '.join(COMPARE_GROUPS)}")
    scratch = group == "from-scratch"
    return tuple(
        name for name, spec in METHODS.items() if spec.in_compare and spec.trains_in_cell == scratch
    )


def compare_cells(preset: ComparePreset, methods=None, group: str = "main") -> list[Cell]:
    """The grid of a comparison: method x scheme x layout x seed.

    A seedless method runs with the preset's first seed, one with ``fixed_seeds`` with those;
    one tied to the paper's layout runs on it alone.
    """
    layouts = ["paper"] + [f"random-{i}" for i in range(preset.random_layouts)]
    cells = []
    for method in compare_methods(group) if methods is None else methods:
        spec = method_spec(method)
        seeds = preset.seeds if spec.seeded else preset.seeds[:1]
        if spec.fixed_seeds is not None:
            seeds = spec.fixed_seeds
        for scheme in spec.schemes:
            for layout in layouts[:1] if spec.paper_layout_only else layouts:
                for seed in seeds:
                    cells.append(Cell(method, scheme, layout, seed))
    return cells


def run_compare(
    out_dir,
    scenario: Scenario | None = None,
    preset: str = "default",
    *,
    methods=None,
    group: str = "main",
    execution: Execution = DEFAULT_EXECUTION,
    echo=print,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Run (or resume) a comparison and write runs.csv, summary.csv, normalised.csv and
    paired.csv under `out_dir`.

    Parameters
    ----------
    methods : sequence of str, optional
        The methods to compare, refused up front if one cannot run here; by default
        `compare_methods(group)`, skipping (with a line saying so) those whose optional
        dependency is missing.
    group : {"main", "from-scratch"}
        Which default methods (`COMPARE_GROUPS`); ignored where `methods` is given.

    Returns
    -------
    (pandas.DataFrame, pandas.DataFrame)
        The runs and the summary.
    """
    if preset not in PRESETS:
        raise ValueError(f"preset = {preset!r} is not known; allowed: {', '.join(PRESETS)}")
    chosen = PRESETS[preset]
    scenario = Scenario() if scenario is None else scenario
    if methods is None:
        methods = compare_methods(group)
        missing = optional_methods_missing(methods)
        for method, reason in missing.items():
            echo(f"skipping {method}: {reason}")
        methods = [m for m in methods if m not in missing]
    else:
        methods = list(dict.fromkeys(methods))
        method_settings(chosen.name, methods)  # an unknown name is refused before anything runs
        require_methods(methods)
    config = {
        "study": "compare",
        "preset": chosen.name,
        "random_layouts": chosen.random_layouts,
        "seeds": list(chosen.seeds),
        "methods": method_settings(chosen.name, methods),
    }
    cells = compare_cells(chosen, methods)
    study, rows = run_study(
        out_dir,
        scenario,
        config,
        cells,
        run_cell,
        execution,
        description="compare",
    )
    runs = with_lower_bounds(pd.DataFrame(rows), cells, scenario)
    summary = summarize_runs(runs)
    # The per-layout comparisons (studies.paired): normalised.csv and paired.csv beside them.
    tables = paired_tables(runs)
    # One result: the four tables are replaced together, or (a write error) none of them.
    write_csvs(
        {
            Path(study) / "runs.csv": runs,
            Path(study) / "summary.csv": summary,
            Path(study) / "normalised.csv": tables.normalised,
            Path(study) / "paired.csv": tables.paired,
        }
    )
    echo(format_table(summary, tables.normalised))
    echo(format_paired(tables))
    return runs, summary
