"""A study is a grid of independent cells; this module runs grids and keeps what they computed.

A `Cell` names one computation (method x scheme x layout x seed x scenario overrides). A cell
function turns a cell into a `CellResult`: a row of numbers for the study's tables and, if the
study wants them, text files (a plan, a training log). `run_grid` runs the cells that are not
finished yet, in this process, in worker processes or on a Ray cluster, and writes each result
atomically the moment it arrives, so a study that is stopped loses only the cells in flight and
a rerun picks up where it stopped. The numbers do not depend on the backend or the number of
workers: a cell is a pure function of the cell, the study's configuration and its scenario, and
every worker computes on one thread.

A cell file is checked whenever it is read (`load_row`, `finished_cells`, `run_grid`): it must
be complete JSON holding the cell it is named after, its row and the list of its files, and every
file it lists (the plan a method handed over) must be there. A file that is not (truncated,
empty, edited, its plan deleted) is named on stderr and does not count as finished: `run_grid`
computes that cell again. One process at a time runs a study in a directory: `run_grid` and
`run_study` hold `study_lock` (``study.lock``, holding the holder's pid) while they run, and a
second process refuses with a `StudyLockedError` naming that pid.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import csv
import dataclasses
import errno
import io
import json
import math
import multiprocessing
import os
import re
import sys
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from tqdm.auto import tqdm

from model.atomic import atomic_write_text
from model.processes import end_with_parent, exclusive_lock, lock_holder
from model.scenario import Scenario, with_random_users
from model.scenario_file import load_scenario, scenario_to_toml
from studies.files import json_text, json_value, named_write, write_json

__all__ = [
    "BACKENDS",
    "DEFAULT_EXECUTION",
    "Cell",
    "CellFileError",
    "CellResult",
    "Execution",
    "StudyConfigError",
    "StudyLockedError",
    "finished_cells",
    "is_study_dir",
    "is_training_run_dir",
    "load_row",
    "prepare_study_dir",
    "read_cells",
    "reading_study",
    "run_grid",
    "run_study",
    "study_lock",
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


# The pid of the study's process, for its worker processes (`_one_thread_environment`).
_PARENT_ENV = "UAVMEC_STUDY_PARENT_PID"


class StudyConfigError(ValueError):
    """A study directory holds results of another configuration or scenario."""


class CellFileError(ValueError):
    """A stored cell file is broken: not complete JSON, a field missing, or a file it lists gone."""


class StudyLockedError(RuntimeError):
    """Another process is running a study in the same directory."""


def _warn(message: str) -> None:
    """One line on stderr, above any progress bar."""
    tqdm.write(f"warning: {message}", file=sys.stderr)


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
        would not be comparable, so it is not resumed; or if it is a training run's
        (`is_training_run_dir`), whose config.json the study's would replace.
    """
    study = Path(study_dir)
    if is_training_run_dir(study):
        raise StudyConfigError(
            f"{study} is a training run's directory (it holds its checkpoint and config.json); "
            "choose another directory for the study"
        )
    (study / "cells").mkdir(parents=True, exist_ok=True)
    scenario_file = study / "scenario.toml"
    config_file = study / "config.json"
    config_text = json_text(config, indent=2, sort_keys=True)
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
    with named_write(scenario_file):
        atomic_write_text(scenario_file, scenario_to_toml(scenario))
    with named_write(config_file):
        atomic_write_text(config_file, config_text)
    return study


def _result_path(study: Path, cell: Cell) -> Path:
    return study / "cells" / f"{cell.key}.json"


def _store(study: Path, cell: Cell, result: CellResult) -> None:
    """Write a cell's files, then its row; the row's file is what marks the cell finished."""
    for name, text in result.files.items():
        path = study / "cells" / f"{cell.key}.{name}"
        with named_write(path):
            atomic_write_text(path, text)
    record = {"cell": dataclasses.asdict(cell), "row": result.row, "files": sorted(result.files)}
    # Strict JSON: a missing figure (NaN, e.g. the decision time of a precomputed plan) is null.
    write_json(_result_path(study, cell), record)


# Every field `_store` writes, and the type a reader needs it to have.
_RECORD_FIELDS = {"cell": dict, "row": dict, "files": list}


def _read_cell_file(path: Path, cell: Cell | None = None) -> tuple[dict | None, str | None]:
    """A stored record and None, or None and what is wrong with the file.

    The record must be complete JSON with every field `_store` writes, hold the cell the file is
    named after (`cell` when given), and every file it lists must be there; a row whose
    ``no_plan`` is empty says its method handed over a plan, so ``plan.csv`` must be among them.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        return None, f"cannot be read ({error})"
    if not text.strip():
        return None, "is empty"
    try:
        record = json.loads(text)
    except json.JSONDecodeError as error:
        return None, (
            f"is not complete JSON ({error.msg}, line {error.lineno} column {error.colno}; "
            "truncated?)"
        )
    if not isinstance(record, dict):
        return None, f"holds a JSON {type(record).__name__}, not a cell record"
    missing = [name for name in _RECORD_FIELDS if name not in record]
    if missing:
        return None, f"lacks {', '.join(missing)}"
    for name, kind in _RECORD_FIELDS.items():
        if not isinstance(record[name], kind):
            return (
                None,
                f"its {name} is a JSON {type(record[name]).__name__}, not a {kind.__name__}",
            )
    try:
        stored = Cell.from_record(record["cell"])
        key = stored.key
    except (TypeError, ValueError) as error:
        return None, f"its cell is not a cell ({error})"
    expected = cell.key if cell is not None else path.name.removesuffix(".json")
    if key != expected or (cell is not None and stored != cell):
        return None, f"holds another cell ({key})"
    files = record["files"]
    if not all(isinstance(name, str) for name in files):
        return None, "its files are not all names"
    if record["row"].get("no_plan") == "" and "plan.csv" not in files:
        return None, "its row says the method handed over a plan, but it lists no plan.csv"
    for name in files:
        if not (path.parent / f"{key}.{name}").is_file():
            return None, f"its {name} is missing ({path.parent / f'{key}.{name}'})"
    if "plan.csv" in files:
        plan_path = path.parent / f"{key}.plan.csv"
        problem = _plan_file_problem(plan_path, record["row"].get("num_slots"))
        if problem is not None:
            return None, f"its plan.csv {problem} ({plan_path})"
    # Strict JSON has no NaN: `_store` writes a missing figure as null, which is NaN again here.
    record["row"] = {name: json_value(value) for name, value in record["row"].items()}
    return record, None


def _plan_file_problem(path: Path, num_slots=None) -> str | None:
    """What is wrong with a stored plan file, or None: it must be UTF-8 CSV ending in a whole
    line, a header and at least one row, every row as many fields as the header, every field
    empty or a number, and (where the cell's row says ``num_slots``) a row per slot and one for
    the final position. `Plan.from_csv` checks the plan itself when a study reads it; this is
    what a file cut short or emptied by a crash or a full disk breaks."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        return f"cannot be read ({error})"
    if not text.strip():
        return "is empty"
    if not text.endswith("\n"):
        return "ends inside a line (truncated?)"
    try:
        rows = [row for row in csv.reader(io.StringIO(text, newline="")) if row]
    except csv.Error as error:
        return f"is not CSV ({error})"
    header, body = rows[0], rows[1:]
    if not body:
        return "has a header but no rows"
    for number, row in enumerate(body, start=2):
        if len(row) != len(header):
            return f"has {len(row)} fields on line {number}; the header has {len(header)}"
        for name, value in zip(header, row, strict=True):
            if value.strip():
                try:
                    float(value)
                except ValueError:
                    return f"has {value!r} on line {number}, column {name}: not a number"
    counted = isinstance(num_slots, int | float) and math.isfinite(num_slots)
    if counted and len(body) != int(num_slots) + 1:
        return (
            f"has {len(body)} rows; its cell has {int(num_slots)} slots, so "
            f"{int(num_slots) + 1} (truncated?)"
        )
    return None


def load_row(study_dir, cell: Cell) -> dict | None:
    """The stored row of a finished cell, or None if the cell has not run.

    Raises
    ------
    CellFileError
        If the cell's file is broken (it names the file and what is wrong); running the study
        again computes the cell again.
    """
    path = _result_path(Path(study_dir), cell)
    if not path.exists():
        return None
    record, problem = _read_cell_file(path, cell)
    if problem is not None:
        raise CellFileError(f"{path}: {problem}; run the study again to recompute the cell")
    return record["row"]


def read_cells(study_dir) -> tuple[list[tuple[Cell, dict]], list[tuple[Path, str]]]:
    """Every cell file of a study directory, checked, in the order of their names.

    Returns
    -------
    (list of (Cell, dict), list of (Path, str))
        The finished cells with their records (``cell``, ``row``, ``files``), and the broken
        files with what is wrong with each.
    """
    finished, broken = [], []
    for path in sorted((Path(study_dir) / "cells").glob("*.json")):
        record, problem = _read_cell_file(path)
        if problem is None:
            finished.append((Cell.from_record(record["cell"]), record))
        else:
            broken.append((path, problem))
    return finished, broken


def finished_cells(study_dir) -> list[Cell]:
    """Every cell of a study directory that has finished, in the order of their keys.

    A broken cell file is not finished: it is named on stderr and left out.
    """
    finished, broken = read_cells(study_dir)
    for path, problem in broken:
        _warn(f"{path}: {problem}; not counted as finished")
    return [cell for cell, _ in finished]


def cell_file(study_dir, cell: Cell, name: str) -> Path:
    """Where a cell's text file `name` (e.g. "plan.csv") is stored."""
    return Path(study_dir) / "cells" / f"{cell.key}.{name}"


# --- one process per study directory -----------------------------------------------------------
LOCK_NAME = "study.lock"
_held: dict[Path, int] = {}  # lock files this process holds, with how often it entered each


@contextlib.contextmanager
def study_lock(study_dir) -> Iterator[Path]:
    """Hold the study directory's lock (``study.lock``, holding this process's pid).

    The lock is an ``flock`` on that file, which the system drops when its holder ends, however
    it ends; a file left by a holder that was killed is taken over, with a line on stderr. The
    file is removed on release, also on an exception. The same process may enter it again
    (`run_study` holds it around `run_grid`, which takes it too).

    Raises
    ------
    StudyLockedError
        If another process holds it; the message names its pid.
    """
    study = Path(study_dir)
    study.mkdir(parents=True, exist_ok=True)
    path = (study / LOCK_NAME).resolve()
    if path in _held:
        _held[path] += 1
        try:
            yield path
        finally:
            _held[path] -= 1
        return

    def busy(who: str) -> StudyLockedError:
        return StudyLockedError(
            f"{study} is in use: another study is running there ({who}, lock {path}); wait "
            "for it to finish, stop it, or choose another --out"
        )

    with exclusive_lock(path, busy, _warn):
        _held[path] = 1
        try:
            yield path
        finally:
            del _held[path]


@contextlib.contextmanager
def reading_study(study_dir) -> Iterator[None]:
    """Hold `study_dir`'s `study_lock` while a command reads a study's results (``study
    tables``, ``profile``, ``security``): a study still running there is refused
    (`StudyLockedError`) instead of read half-way, and none starts meanwhile. A directory that
    does not exist is left alone (the command says what it lacks); in one this process may not
    write (shipped results), the lock cannot be taken, so it is only checked that no process
    holds it.
    """
    study = Path(study_dir)
    if not study.is_dir():
        yield
        return
    with contextlib.ExitStack() as stack:
        try:
            stack.enter_context(study_lock(study))
        except OSError as error:
            if not isinstance(error, PermissionError) and error.errno != errno.EROFS:
                raise
            _check_unlocked(study)
        yield


def _check_unlocked(study: Path) -> None:
    """Refuse (`StudyLockedError`) if a process holds `study`'s lock, without taking it."""
    who = lock_holder(study / LOCK_NAME)
    if who is not None:
        raise StudyLockedError(
            f"{study} is in use: a study is running there ({who}); wait for it to finish "
            "or stop it, then run this again"
        )


def is_study_dir(path) -> bool:
    """Whether `path` is a study's directory: it holds the study's lock file, or the layout
    `prepare_study_dir` makes (``config.json`` and ``scenario.toml`` beside a ``cells/``
    folder). A command that writes elsewhere (``train --out``) refuses such a directory."""
    folder = Path(path)
    if not folder.is_dir():
        return False
    if (folder / LOCK_NAME).exists():
        return True
    return (folder / "cells").is_dir() and (
        (folder / "config.json").is_file() or (folder / "scenario.toml").is_file()
    )


def is_training_run_dir(path) -> bool:
    """Whether `path` is a training run's directory (``train``, ``general train``): a
    ``checkpoint.pt`` or ``policy.pt`` beside a ``config.json``, and no ``cells/`` folder. A
    study refuses to write there."""
    folder = Path(path)
    if not folder.is_dir() or (folder / "cells").exists():
        return False
    weights = (folder / "checkpoint.pt").is_file() or (folder / "policy.pt").is_file()
    return weights and (folder / "config.json").is_file()


def _one_thread_worker() -> None:
    parent = os.environ.pop(_PARENT_ENV, None)
    if parent is not None and parent.isdigit():  # a worker of `_execute`'s pool
        end_with_parent(int(parent))
    os.environ.update(_ONE_THREAD)
    with contextlib.suppress(ImportError):
        import torch

        torch.set_num_threads(1)


@contextlib.contextmanager
def _one_thread_environment() -> Iterator[None]:
    """Environment variables every child process inherits, restored afterwards: one thread,
    and this process's pid, so that a worker ends with it (`end_with_parent`; a spawned worker
    inherits the environment, so the pool's initializer needs no argument)."""
    saved = {name: os.environ.get(name) for name in (*_ONE_THREAD, _PARENT_ENV)}
    os.environ.update(_ONE_THREAD)
    os.environ[_PARENT_ENV] = str(os.getpid())
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


@dataclass(frozen=True)
class Execution:
    """How a study runs its cells: the settings every study entry point takes (the CLI builds
    one from ``--workers``, ``--backend`` and ``--address``), passed on as it is to `run_grid`.

    Attributes
    ----------
    workers : int
        Worker processes (local backend) or concurrent tasks (Ray): an integer >= 1. 1 runs in
        this process.
    backend : {"local", "ray"}
        One of `BACKENDS`.
    address : str, optional
        Address of a running Ray cluster; by default Ray starts a local one.
    progress : bool
        Show a progress bar over the cells.

    Raises
    ------
    ValueError
        When made with a backend not in `BACKENDS` or a worker count that is not an integer >= 1,
        naming the field, its value and what is allowed.
    """

    workers: int = 1
    backend: str = "local"
    address: str | None = None
    progress: bool = True

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ValueError(
                f"Execution.backend = {self.backend!r} is not allowed; "
                f"allowed: {', '.join(BACKENDS)}"
            )
        workers = self.workers
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ValueError(
                f"Execution.workers = {workers!r} is not allowed; allowed: an integer >= 1"
            )


# One worker, here, with a progress bar: what a study runs with unless told otherwise.
DEFAULT_EXECUTION = Execution()


def run_grid(
    cells: Iterable[Cell],
    cell_function: CellFunction,
    study_dir,
    config: dict,
    execution: Execution = DEFAULT_EXECUTION,
    *,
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
    execution : Execution, optional
        Workers, backend, Ray address and progress bar (checked when the record is made);
        by default `DEFAULT_EXECUTION`: one worker, here, with a progress bar.
    description : str, optional
        The progress bar's label.

    Raises
    ------
    TypeError
        When `execution` is not an `Execution` (a worker count or a dict in its place, say).
    """
    if not isinstance(execution, Execution):
        raise TypeError(
            f"run_grid's execution = {execution!r} is not allowed; allowed: a "
            "studies.grid.Execution, e.g. Execution(workers=2, progress=False)"
        )
    study = Path(study_dir)
    cells = list(dict.fromkeys(cells))
    with study_lock(study):
        return _run_grid(cells, cell_function, study, config, execution, description)


def _run_grid(cells, cell_function, study, config, execution, description):
    scenario_toml = (study / "scenario.toml").read_text()
    todo = []
    for cell in cells:
        path = _result_path(study, cell)
        if not path.exists():
            todo.append(cell)
            continue
        _, problem = _read_cell_file(path, cell)
        if problem is not None:
            _warn(f"{path}: {problem}; recomputing the cell")
            todo.append(cell)
    bar = tqdm(
        total=len(cells),
        initial=len(cells) - len(todo),
        desc=description,
        unit="cell",
        disable=not execution.progress,
    )
    with bar:
        if todo and len(cells) > len(todo):
            bar.write(f"resuming: {len(cells) - len(todo)} of {len(cells)} cells already done")
        for cell, result in _execute(todo, cell_function, config, scenario_toml, execution):
            _store(study, cell, result)
            bar.update()
    return [load_row(study, cell) for cell in cells]


def run_study(
    out_dir,
    scenario: Scenario,
    config: dict,
    cells: Iterable[Cell],
    cell_function: CellFunction,
    execution: Execution = DEFAULT_EXECUTION,
    description: str = "cells",
) -> tuple[Path, list[dict]]:
    """`prepare_study_dir`, then `run_grid` with `execution` as it is, both under the
    directory's `study_lock`.

    Returns
    -------
    (Path, list of dict)
        The study directory and every cell's row.
    """
    with study_lock(out_dir):
        study = prepare_study_dir(out_dir, scenario, config)
        return study, run_grid(
            cells, cell_function, study, config, execution, description=description
        )


def _execute(todo, cell_function, config, scenario_toml, execution):
    """Yield (cell, result) as results arrive."""
    if not todo:
        return
    if execution.backend == "ray":
        yield from _execute_on_ray(todo, cell_function, config, scenario_toml, execution)
    elif execution.workers == 1:
        for cell in todo:
            yield cell, cell_function(cell, config, scenario_toml)
    else:
        context = multiprocessing.get_context("spawn")
        with (
            _one_thread_environment(),
            concurrent.futures.ProcessPoolExecutor(
                max_workers=execution.workers, mp_context=context, initializer=_one_thread_worker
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


def _execute_on_ray(todo, cell_function, config, scenario_toml, execution):
    try:
        import ray
    except ImportError as error:
        raise RuntimeError(
            "the Ray backend needs Ray: pip install 'uavmec[ray]' (or pip install ray)"
        ) from error
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(
            address=execution.address,
            num_cpus=None if execution.address else execution.workers,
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
