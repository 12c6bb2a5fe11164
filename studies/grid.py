"""A study is a grid of independent cells; this module runs grids and keeps what they computed.

A `Cell` names one computation (method x scheme x layout x seed x scenario overrides). A cell
function turns a cell into a `CellResult`: a row of numbers for the study's tables and, if the
study wants them, text files (a plan, a training log). `run_grid` runs the cells that are not
finished yet, in this process, in worker processes or on a Ray cluster, and writes each result
atomically the moment it arrives, so a study that is stopped loses only the cells in flight and
a rerun picks up where it stopped. The numbers do not depend on the backend or the number of
workers: a cell is a pure function of the cell, the study's configuration and its scenario, and
every worker computes on one thread.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import json
import multiprocessing
import os
import re
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from tqdm.auto import tqdm

from model.atomic import atomic_write_text
from model.scenario import Scenario, with_random_users
from model.scenario_file import load_scenario, scenario_to_toml

__all__ = [
    "BACKENDS",
    "Cell",
    "CellResult",
    "StudyConfigError",
    "prepare_study_dir",
    "run_grid",
    "run_study",
]

BACKENDS = ("local", "ray")

# Libraries that start a thread pool of their own read these when they load; a worker that
# computed on several threads would slow its neighbours and make timings depend on the load.
_ONE_THREAD = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
}


class StudyConfigError(ValueError):
    """A study directory holds results of another configuration or scenario."""


@dataclass(frozen=True)
class Cell:
    """One computation of a study.

    Attributes
    ----------
    method : str
        The method's name in the study's registry ("local", "sca", "ddpg", ...).
    scheme : str
        "noma" or "tdma" ("none" for a method that transmits nothing).
    layout : str
        "paper" for the scenario's own users, or "random-<seed>" for a seeded random layout.
    seed : int
        The method's seed (training, exploration, start point).
    overrides : tuple of (field, value)
        Scenario fields changed for this cell (a sweep's parameter), applied before the layout.
    """

    method: str
    scheme: str
    layout: str = "paper"
    seed: int = 0
    overrides: tuple[tuple[str, float], ...] = ()

    @property
    def judged_scheme(self) -> str:
        """The scheme `evaluate` judges the plan in: a scheme-less plan sends nothing, so any."""
        return "noma" if self.scheme == "none" else self.scheme

    @property
    def key(self) -> str:
        """A readable, file-name-safe identity: the same cell always has the same key."""
        parts = [self.method, self.scheme, self.layout, f"seed{self.seed}"]
        parts += [f"{name}={value!r}" for name, value in self.overrides]
        return re.sub(r"[^A-Za-z0-9._=+-]", "-", "_".join(parts))

    def scenario(self, base: Scenario) -> Scenario:
        """The scenario this cell runs on: the overrides, then the layout.

        An override of ``num_users`` needs a random layout, which then draws that many users.
        """
        overrides = dict(self.overrides)
        num_users = overrides.pop("num_users", None)
        scenario = dataclasses.replace(base, **overrides) if overrides else base
        if self.layout == "paper":
            if num_users is not None and num_users != scenario.num_users:
                raise ValueError(
                    f"cell {self.key}: num_users = {num_users} needs a random layout; the "
                    f"paper's has {scenario.num_users} users"
                )
            return scenario
        match = re.fullmatch(r"random-(\d+)", self.layout)
        if match is None:
            raise ValueError(f"cell layout {self.layout!r}: allowed 'paper' or 'random-<seed>'")
        return with_random_users(scenario, int(match.group(1)), num_users)

    @classmethod
    def from_record(cls, record: dict) -> Cell:
        """The cell of a stored result (see `finished_cells`)."""
        fields = dict(record)
        fields["overrides"] = tuple(tuple(pair) for pair in fields.get("overrides", ()))
        return cls(**fields)

    def describe(self) -> dict:
        """The cell's identity as plain columns."""
        columns = {
            "method": self.method,
            "scheme": self.scheme,
            "layout": self.layout,
            "seed": self.seed,
        }
        columns.update(dict(self.overrides))
        return columns


@dataclass
class CellResult:
    """What a cell function returns: a table row and optional text files."""

    row: dict
    files: dict[str, str] = field(default_factory=dict)


CellFunction = Callable[[Cell, dict, str], CellResult]


def prepare_study_dir(study_dir, scenario: Scenario, config: dict) -> Path:
    """Create the study directory with its scenario and configuration, or check they match.

    Raises
    ------
    StudyConfigError
        If the directory already holds a study of another scenario or configuration: its cells
        would not be comparable, so it is not resumed.
    """
    study = Path(study_dir)
    (study / "cells").mkdir(parents=True, exist_ok=True)
    scenario_file = study / "scenario.toml"
    config_file = study / "config.json"
    config_text = json.dumps(config, indent=2, sort_keys=True) + "\n"
    if config_file.exists():
        stored = json.loads(config_file.read_text())
        if stored != json.loads(config_text):
            changed = sorted(k for k in set(stored) | set(config) if stored.get(k) != config.get(k))
            raise StudyConfigError(
                f"{study} holds a study with another configuration (differs in: "
                f"{', '.join(changed)}); choose another --out or delete {study}"
            )
        if scenario_file.exists() and load_scenario(scenario_file) != scenario:
            raise StudyConfigError(
                f"{study} holds a study of another scenario; choose another --out or delete {study}"
            )
    atomic_write_text(scenario_file, scenario_to_toml(scenario))
    atomic_write_text(config_file, config_text)
    return study


def _result_path(study: Path, cell: Cell) -> Path:
    return study / "cells" / f"{cell.key}.json"


def _store(study: Path, cell: Cell, result: CellResult) -> None:
    """Write a cell's files, then its row; the row's file is what marks the cell finished."""
    for name, text in result.files.items():
        atomic_write_text(study / "cells" / f"{cell.key}.{name}", text)
    record = {"cell": dataclasses.asdict(cell), "row": result.row, "files": sorted(result.files)}
    atomic_write_text(_result_path(study, cell), json.dumps(record, indent=2) + "\n")


def load_row(study_dir, cell: Cell) -> dict | None:
    """The stored row of a finished cell, or None."""
    path = _result_path(Path(study_dir), cell)
    if not path.exists():
        return None
    return json.loads(path.read_text())["row"]


def finished_cells(study_dir) -> list[Cell]:
    """Every cell of a study directory that has finished, in the order of their keys."""
    paths = sorted((Path(study_dir) / "cells").glob("*.json"))
    return [Cell.from_record(json.loads(path.read_text())["cell"]) for path in paths]


def cell_file(study_dir, cell: Cell, name: str) -> Path:
    """Where a cell's text file `name` (e.g. "plan.csv") is stored."""
    return Path(study_dir) / "cells" / f"{cell.key}.{name}"


def _one_thread_worker() -> None:
    os.environ.update(_ONE_THREAD)
    with contextlib.suppress(ImportError):
        import torch

        torch.set_num_threads(1)


@contextlib.contextmanager
def _one_thread_environment() -> Iterator[None]:
    """Environment variables every child process inherits, restored afterwards."""
    saved = {name: os.environ.get(name) for name in _ONE_THREAD}
    os.environ.update(_ONE_THREAD)
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def run_grid(
    cells: Iterable[Cell],
    cell_function: CellFunction,
    study_dir,
    config: dict,
    *,
    workers: int = 1,
    backend: str = "local",
    address: str | None = None,
    progress: bool = True,
    description: str = "cells",
) -> list[dict]:
    """Run every unfinished cell and return all rows, in the order of `cells`.

    Parameters
    ----------
    cells : iterable of Cell
    cell_function : callable
        ``cell_function(cell, config, scenario_toml) -> CellResult``; a module-level function so
        that worker processes and Ray can import it. It gets the study's scenario as TOML text.
    study_dir : path
        Made by `prepare_study_dir`; results go to its ``cells/`` folder.
    config : dict
        The study's configuration, passed to every cell.
    workers : int
        Worker processes (local backend) or concurrent tasks (Ray). 1 runs in this process.
    backend : {"local", "ray"}
    address : str, optional
        Address of a running Ray cluster; by default Ray starts a local one.
    progress : bool
        Show a progress bar over the cells.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend = {backend!r} is not allowed; allowed: {', '.join(BACKENDS)}")
    if workers < 1:
        raise ValueError(f"workers = {workers!r} is not allowed; allowed: an integer >= 1")
    study = Path(study_dir)
    cells = list(dict.fromkeys(cells))
    scenario_toml = (study / "scenario.toml").read_text()
    todo = [cell for cell in cells if not _result_path(study, cell).exists()]
    bar = tqdm(
        total=len(cells),
        initial=len(cells) - len(todo),
        desc=description,
        unit="cell",
        disable=not progress,
    )
    with bar:
        if todo and len(cells) > len(todo):
            bar.write(f"resuming: {len(cells) - len(todo)} of {len(cells)} cells already done")
        for cell, result in _execute(
            todo, cell_function, config, scenario_toml, workers, backend, address
        ):
            _store(study, cell, result)
            bar.update()
    return [load_row(study, cell) for cell in cells]


def run_study(
    out_dir,
    scenario: Scenario,
    config: dict,
    cells: Iterable[Cell],
    cell_function: CellFunction,
    **execution,
) -> tuple[Path, list[dict]]:
    """`prepare_study_dir`, then `run_grid` (``execution``: workers, backend, address, ...).

    Returns
    -------
    (Path, list of dict)
        The study directory and every cell's row.
    """
    study = prepare_study_dir(out_dir, scenario, config)
    return study, run_grid(cells, cell_function, study, config, **execution)


def _execute(todo, cell_function, config, scenario_toml, workers, backend, address):
    """Yield (cell, result) as results arrive."""
    if not todo:
        return
    if backend == "ray":
        yield from _execute_on_ray(todo, cell_function, config, scenario_toml, workers, address)
    elif workers == 1:
        for cell in todo:
            yield cell, cell_function(cell, config, scenario_toml)
    else:
        context = multiprocessing.get_context("spawn")
        with (
            _one_thread_environment(),
            concurrent.futures.ProcessPoolExecutor(
                max_workers=workers, mp_context=context, initializer=_one_thread_worker
            ) as pool,
        ):
            futures = {
                pool.submit(cell_function, cell, config, scenario_toml): cell for cell in todo
            }
            try:
                for future in concurrent.futures.as_completed(futures):
                    yield futures[future], future.result()
            except BaseException:
                for future in futures:
                    future.cancel()
                raise


def _execute_on_ray(todo, cell_function, config, scenario_toml, workers, address):
    try:
        import ray
    except ImportError as error:
        raise RuntimeError(
            "the Ray backend needs Ray: pip install 'uavmec[ray]' (or pip install ray)"
        ) from error
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(
            address=address,
            num_cpus=None if address else workers,
            include_dashboard=False,
            log_to_driver=False,
            runtime_env={"env_vars": dict(_ONE_THREAD)},
        )
    try:
        remote = ray.remote(num_cpus=1)(_ray_cell)
        pending = {remote.remote(cell_function, cell, config, scenario_toml): cell for cell in todo}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for reference in done:
                yield pending.pop(reference), ray.get(reference)
    finally:
        if started_here:
            ray.shutdown()


def _ray_cell(cell_function, cell, config, scenario_toml):
    _one_thread_worker()
    return cell_function(cell, config, scenario_toml)
