"""Every run's optimality gap: the certified lower bound of its cell's scenario beside its cost.

`solvers.bound.lower_bound` holds for every feasible plan of a scenario and scheme, so a
feasible run's ``gap_to_bound = cost / lower_bound - 1`` says how far it can be from the best
possible plan, at most. A scheme-less plan (all-local) is judged against the lower of the two
schemes' bounds: no plan in either scheme beats it. The bound is `lower_bound`'s default
method: the exact argument up to `solvers.bound.EXACT_MAX_USERS` users (every study's K today),
the relaxed one beyond, so a cell of any accepted K gets a bound.
"""

from __future__ import annotations

import functools
import json

import numpy as np
import pandas as pd

from model.scenario import Scenario

__all__ = ["with_lower_bounds"]


@functools.lru_cache(maxsize=256)
def _bound_value(scenario_json: str, scheme: str) -> float:
    """The bound of a scenario (as canonical JSON) once per process: studies that share
    scenarios (every compare has the paper's) pay for it once."""
    from solvers.bound import lower_bound

    return lower_bound(Scenario(**json.loads(scenario_json)), scheme).value


def with_lower_bounds(runs: pd.DataFrame, cells, scenario: Scenario) -> pd.DataFrame:
    """`runs` (one row per cell, in the order `run_grid` returns them) with ``lower_bound``
    (every row) and ``gap_to_bound`` (feasible rows only; empty otherwise)."""
    cells = list(dict.fromkeys(cells))
    if len(cells) != len(runs):
        raise ValueError(f"with_lower_bounds: {len(runs)} rows for {len(cells)} cells")

    def bound(cell_scenario: Scenario, scheme: str) -> float:
        return _bound_value(json.dumps(cell_scenario.to_dict(), sort_keys=True), scheme)

    bounds = []
    for cell, method in zip(cells, runs["method"], strict=True):
        if cell.method != method:
            raise ValueError(f"with_lower_bounds: row of {method} where the cell is {cell.method}")
        cell_scenario = cell.scenario(scenario)
        schemes = ("noma", "tdma") if cell.scheme == "none" else (cell.scheme,)
        bounds.append(min(bound(cell_scenario, scheme) for scheme in schemes))
    bounds = np.asarray(bounds, dtype=float)
    feasible = runs["feasible"].fillna(False).astype(bool).to_numpy()
    cost = runs["cost"].to_numpy(dtype=float)
    from solvers.bound import certified_gap

    gap = np.where(feasible, certified_gap(cost, bounds), np.nan)
    return runs.assign(lower_bound=bounds, gap_to_bound=gap)
