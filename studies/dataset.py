"""Expert data for the general policy: SCA/BCD's plans on seeded random layouts, as actions.

`build_dataset` is a study (`studies.grid`): one cell per training layout, each solved by
SCA/BCD and replayed through the general policy's environment (`drl.general.demonstration`),
so it runs on local workers or Ray, writes each layout atomically the moment it is solved,
checks every stored cell when it reads it and resumes where it stopped. A directory holds one
scheme and one configuration; asking for more layouts than it holds adds the missing ones.

Per layout the study keeps SCA/BCD's plan (``plan.csv``), its per-iteration history and the
demonstration (``demo.csv``: per replayed slot the observation ``obs_<i>`` and the action
``act_<j>``, float32 written with 9 significant digits, which reads back to the same float32),
and a row with SCA/BCD's cost and time and the replay's cost. `load_dataset` reads it back,
checks every layout seed is a training seed and returns the arrays and a SHA-256 of them.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from model.evaluate import evaluate
from model.scenario import Scenario
from model.scenario_file import load_scenario, scenario_from_mapping
from model.transition import check_scheme
from studies.files import json_text, write_together
from studies.grid import (
    DEFAULT_EXECUTION,
    Cell,
    CellResult,
    Execution,
    cell_file,
    read_cells,
    run_study,
)

__all__ = [
    "DATASET_FILE",
    "EXPERT_METHOD",
    "ExpertData",
    "build_dataset",
    "dataset_cells",
    "expert_cell",
    "load_dataset",
]

EXPERT_METHOD = "sca-expert"  # the cells' method name: SCA/BCD, replayed as a demonstration
DATASET_FILE = "dataset.json"  # the manifest: sizes, checksum, the command that built it


def dataset_cells(layouts: int, scheme: str) -> list[Cell]:
    """The cells of a dataset of `layouts` layouts: the first training layout seeds."""
    from drl.general import TRAINING_LAYOUT_SEEDS

    if layouts < 1:
        raise ValueError(f"layouts = {layouts!r}; allowed: an integer >= 1")
    first = TRAINING_LAYOUT_SEEDS.start
    return [Cell(EXPERT_METHOD, scheme, f"random-{first + i}", 0) for i in range(layouts)]


def _frame_text(observations: np.ndarray, actions: np.ndarray) -> str:
    columns = [f"obs_{i}" for i in range(observations.shape[1])]
    columns += [f"act_{j}" for j in range(actions.shape[1])]
    table = np.hstack([observations, actions]).astype(np.float32).astype(float)
    buffer = io.StringIO()
    buffer.write(",".join(columns) + "\n")
    np.savetxt(buffer, table, fmt="%.9g", delimiter=",")
    return buffer.getvalue()


def expert_cell(cell: Cell, config: dict, scenario_toml: str) -> CellResult:
    """Solve one layout with SCA/BCD and replay its plan as a demonstration."""
    from drl.general import check_training_seed, demonstration, general_environment
    from solvers.baselines import NoFeasiblePlanError
    from solvers.sca import SCASettings, optimize

    check_training_seed(int(cell.layout.removeprefix("random-")))
    scenario = cell.scenario(scenario_from_mapping(tomllib.loads(scenario_toml), "dataset"))
    row = cell.describe()
    start = time.perf_counter()
    try:
        result = optimize(scenario, cell.scheme, SCASettings(**config["sca"]))
    except NoFeasiblePlanError as error:
        row.update(
            expert_cost=math.nan, replay_cost=math.nan, replay_feasible=False, slots=0,
            solve_time_s=time.perf_counter() - start, no_plan=str(error),
        )  # fmt: skip
        return CellResult(row=row, files={})
    solve_s = result.timings.total_s
    env = general_environment(scenario, cell.scheme, max_slots=config["max_slots"])
    demo = demonstration(env, result.plan)
    expert = evaluate(scenario, result.plan, cell.scheme)
    row.update(
        expert_cost=expert.cost,
        expert_feasible=bool(expert.feasible),
        replay_cost=demo.evaluation.cost,
        replay_feasible=bool(demo.evaluation.feasible),
        slots=len(demo.actions),
        solve_time_s=solve_s,
        no_plan="",
    )
    plan_text = io.StringIO()
    result.plan.to_frame().to_csv(plan_text, index=False)
    history = io.StringIO()
    result.history_frame().to_csv(history, index=False)
    files = {
        "plan.csv": plan_text.getvalue(),
        "history.csv": history.getvalue(),
        "demo.csv": _frame_text(demo.observations, demo.actions),
    }
    return CellResult(row=row, files=files)


def dataset_config(scheme: str, max_iter: int, max_slots: int) -> dict:
    """What a dataset directory is built with; a directory holds one."""
    from drl.env import SILENCE_THRESHOLD
    from drl.general import GENERAL_POWER_ACTION

    return {
        "kind": "expert-dataset",
        "scheme": check_scheme(scheme),
        "observation": "general",
        "silence_threshold": SILENCE_THRESHOLD,
        "power_action": GENERAL_POWER_ACTION,
        "max_slots": int(max_slots),
        "sca": {"max_iter": int(max_iter)},
    }


def build_dataset(
    out_dir,
    layouts: int,
    scheme: str,
    *,
    scenario: Scenario | None = None,
    max_iter: int = 20,
    max_slots: int | None = None,
    execution: Execution = DEFAULT_EXECUTION,
    command: str | None = None,
    echo: Callable[[str], None] = print,
) -> Path:
    """Solve `layouts` training layouts with SCA/BCD and keep them as demonstrations.

    Parameters
    ----------
    out_dir : path
        The dataset directory (rerun to resume, or with more layouts to extend it).
    layouts : int
        Training layouts, seeds `drl.general.TRAINING_LAYOUT_SEEDS` from its start on.
    scheme : {"noma", "tdma"}
    scenario : Scenario, optional
        Everything but the users (drawn per layout); the paper's by default.
    max_iter : int
        SCA/BCD's rounds per layout (its default, 20, the paper preset's).
    max_slots : int, optional
        The replay environment's time limit; `drl.env.DEFAULT_MAX_SLOTS` by default.
    execution : studies.grid.Execution
        Workers, backend and progress bar, as for every study.
    command : str, optional
        The command line to record in the manifest.

    Returns
    -------
    Path
        The directory; its ``dataset.json`` holds the sizes and checksum (`load_dataset`).
    """
    from drl.env import DEFAULT_MAX_SLOTS

    scenario = Scenario() if scenario is None else scenario
    config = dataset_config(scheme, max_iter, DEFAULT_MAX_SLOTS if max_slots is None else max_slots)
    cells = dataset_cells(layouts, config["scheme"])
    start = time.perf_counter()
    study, rows = run_study(
        out_dir, scenario, config, cells, expert_cell, execution,
        description=f"SCA/BCD {scheme} layouts",
    )  # fmt: skip
    data = load_dataset(study)
    table = pd.DataFrame(rows)
    manifest = {
        "scheme": config["scheme"],
        "layouts": data.layouts,
        "layouts_without_plan": int((table["no_plan"].fillna("") != "").sum()),
        "transitions": len(data.actions),
        "observation_size": int(data.observations.shape[1]),
        "action_size": int(data.actions.shape[1]),
        "sha256": data.sha256,
        "sca_solve_s_total": float(table["solve_time_s"].sum()),
        "build_wall_s_this_run": time.perf_counter() - start,
        "command": command,
    }
    # Strict JSON (studies.files), written with layouts.csv: both are replaced, or neither.
    texts = {
        study / "layouts.csv": table.to_csv(index=False),
        study / DATASET_FILE: json_text(manifest, indent=2),
    }
    write_together(
        {
            path: (lambda temporary, text=text: temporary.write_text(text, encoding="utf-8"))
            for path, text in texts.items()
        }
    )
    echo(
        f"{study}: {data.layouts} layouts, {len(data.actions)} slots, sha256 {data.sha256[:16]}..."
    )
    return study


@dataclass(frozen=True, eq=False)
class ExpertData:
    """A dataset's demonstrations, slot by slot."""

    observations: np.ndarray  # (M, obs) float32
    actions: np.ndarray  # (M, act) float32
    layout_index: np.ndarray  # (M,) which layout each slot belongs to
    layout_seeds: tuple[int, ...]  # per layout index
    expert_costs: tuple[float, ...]  # SCA/BCD's cost per layout index
    scheme: str
    scenario: Scenario
    sha256: str  # of the arrays, in layout order

    @property
    def layouts(self) -> int:
        return len(self.layout_seeds)


def load_dataset(dataset_dir) -> ExpertData:
    """Every demonstration in a dataset directory, in layout-seed order.

    Raises
    ------
    ValueError
        If the directory holds no dataset, a layout is not a training seed, or a demonstration
        file has the wrong columns.
    """
    from drl.env import action_size, observation_size
    from drl.general import check_training_seed

    study = Path(dataset_dir)
    config_path = study / "config.json"
    if not config_path.exists():
        raise ValueError(f"{study} holds no dataset (no config.json); build one first")
    config = json.loads(config_path.read_text())
    if config.get("kind") != "expert-dataset":
        raise ValueError(f"{study} holds a study, not an expert dataset")
    scenario = load_scenario(study / "scenario.toml")
    k = scenario.num_users
    n_obs, n_act = observation_size(k, "general"), action_size(k)
    cells, _broken = read_cells(study)
    solved = sorted(
        (int(cell.layout.removeprefix("random-")), cell, record["row"])
        for cell, record in cells
        if cell.method == EXPERT_METHOD and not record["row"].get("no_plan")
    )
    observations, actions, index, seeds, costs = [], [], [], [], []
    digest = hashlib.sha256()
    for i, (seed, cell, row) in enumerate(solved):
        check_training_seed(seed)
        path = cell_file(study, cell, "demo.csv")
        table = np.loadtxt(path, delimiter=",", skiprows=1, dtype=np.float32, ndmin=2)
        if table.shape[1] != n_obs + n_act:
            raise ValueError(
                f"{path}: {table.shape[1]} columns; a general observation of K = {k} users and "
                f"its action need {n_obs + n_act}"
            )
        observations.append(table[:, :n_obs])
        actions.append(table[:, n_obs:])
        index.append(np.full(len(table), i))
        seeds.append(seed)
        costs.append(float(row["expert_cost"]))
        digest.update(np.ascontiguousarray(table).tobytes())
    if not solved:
        raise ValueError(f"{study} holds no solved layout yet")
    return ExpertData(
        observations=np.concatenate(observations),
        actions=np.concatenate(actions),
        layout_index=np.concatenate(index),
        layout_seeds=tuple(seeds),
        expert_costs=tuple(costs),
        scheme=config["scheme"],
        scenario=scenario,
        sha256=digest.hexdigest(),
    )
