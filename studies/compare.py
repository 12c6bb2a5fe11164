"""`compare`: every method on the same scenarios, judged by the same `evaluate`.

On the paper's layout and a set of seeded random layouts, each method runs for each scheme and
seed; `runs.csv` has one row per run and `summary.csv` the mean, standard deviation and 95%
confidence interval per method and scheme with the ratio to the best. Presets size the run:
``quick`` is a smoke test, ``default`` fits a 2-core machine in minutes, ``paper`` uses the
paper's budgets.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from model.scenario import Scenario
from studies.grid import Cell, run_study
from studies.methods import optional_methods_missing, run_cell, schemes_of
from studies.presets import method_settings
from studies.tables import format_table, summarize_runs, write_csv

__all__ = ["PRESETS", "ComparePreset", "compare_cells", "run_compare"]

# Methods whose plan does not depend on the seed run once per layout and scheme (SCA's seed only
# shifts its window grid).
SEEDLESS = frozenset({"local", "fly-and-serve", "shared-hover", "sca"})
# Methods that transmit nothing run once, not per scheme.
# Methods tied to the paper's layout: the shipped policies were trained on it.
PAPER_LAYOUT_ONLY = frozenset({"ddpg-shipped"})

COMPARE_METHODS = (
    "local",
    "fly-and-serve",
    "shared-hover",
    "sca",
    "ddpg",
    "ddpg-shipped",
    "td3",
    "sac",
)


@dataclass(frozen=True)
class ComparePreset:
    """How big a comparison is: layouts, seeds, and each method's settings."""

    name: str
    random_layouts: int
    seeds: tuple[int, ...]
    methods: dict[str, dict]


PRESETS: dict[str, ComparePreset] = {
    "quick": ComparePreset("quick", 1, (0,), method_settings("quick", COMPARE_METHODS)),
    "default": ComparePreset("default", 2, (0,), method_settings("default", COMPARE_METHODS)),
    "paper": ComparePreset("paper", 10, (0, 1, 2), method_settings("paper", COMPARE_METHODS)),
}
# ddpg-shipped has three policies per scheme, one per training seed.
SHIPPED_SEEDS = (0, 1, 2)


def compare_cells(preset: ComparePreset, methods=None) -> list[Cell]:
    """The grid of a comparison: method x scheme x layout x seed."""
    layouts = ["paper"] + [f"random-{i}" for i in range(preset.random_layouts)]
    cells = []
    for method in preset.methods if methods is None else methods:
        seeds = preset.seeds[:1] if method in SEEDLESS else preset.seeds
        if method in PAPER_LAYOUT_ONLY:
            seeds = SHIPPED_SEEDS
        for scheme in schemes_of(method):
            for layout in layouts[:1] if method in PAPER_LAYOUT_ONLY else layouts:
                for seed in seeds:
                    cells.append(Cell(method, scheme, layout, seed))
    return cells


def run_compare(
    out_dir,
    scenario: Scenario | None = None,
    preset: str = "default",
    *,
    workers: int = 1,
    backend: str = "local",
    address: str | None = None,
    progress: bool = True,
    echo=print,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Run (or resume) a comparison and write runs.csv and summary.csv under `out_dir`.

    Returns
    -------
    (pandas.DataFrame, pandas.DataFrame)
        The runs and the summary.
    """
    if preset not in PRESETS:
        raise ValueError(f"preset = {preset!r} is not known; allowed: {', '.join(PRESETS)}")
    chosen = PRESETS[preset]
    scenario = Scenario() if scenario is None else scenario
    missing = optional_methods_missing(chosen.methods)
    for method, reason in missing.items():
        echo(f"skipping {method}: {reason}")
    methods = {m: s for m, s in chosen.methods.items() if m not in missing}
    config = {
        "study": "compare",
        "preset": chosen.name,
        "random_layouts": chosen.random_layouts,
        "seeds": list(chosen.seeds),
        "methods": methods,
    }
    cells = compare_cells(dataclasses.replace(chosen, methods=methods))
    study, rows = run_study(
        out_dir,
        scenario,
        config,
        cells,
        run_cell,
        workers=workers,
        backend=backend,
        address=address,
        progress=progress,
        description="compare",
    )
    runs = pd.DataFrame(rows)
    summary = summarize_runs(runs)
    write_csv(runs, Path(study) / "runs.csv")
    write_csv(summary, Path(study) / "summary.csv")
    echo(format_table(summary))
    return runs, summary
