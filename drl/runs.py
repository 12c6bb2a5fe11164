"""Runs of the DDPG agent: the training loop, its run directory, and the trained agent.

`train` reads top to bottom: collect, store, update, log, checkpoint. `load_agent` brings back a
trained actor and `greedy_episode` / `greedy_plan` fly it without noise.

    from drl import DDPGConfig, train, load_agent, greedy_plan

    run = train(Scenario(), "noma", DDPGConfig(episodes=300, seed=1), "runs/noma-1")
    plan = greedy_plan(load_agent("runs/noma-1/policy.pt"))

A run directory holds ``scenario.toml`` and ``config.json`` (what it ran with), ``log.csv`` (one
row per training episode, rewritten atomically after each), ``checkpoint.pt`` (everything needed
to resume: networks, optimisers, replay buffer, random states, counters; replaced atomically
every ``checkpoint_every`` episodes and at the end), ``policy.pt`` (the actor and what it was
trained on, for rollouts) and ``greedy.csv`` (the greedy policy's episode at each checkpoint),
both written with each checkpoint.

One process at a time trains in a run directory: `train` holds ``train.lock`` there (an flock,
holding its pid) and refuses a directory another process holds, and a study directory. A resumed
run checks that ``config.json`` and ``scenario.toml`` still hold what the run started with (the
checkpoint records both): a changed or unreadable file is refused, naming it and the field. A
new run first checks that the directory's disk can hold a few checkpoints. Every file is written
through `model.atomic`, so a write that fails leaves the file as it was, and its error names it.

The policies shipped in the repository's ``runs/`` folder are listed with their sha256 in
``runs/SHA256SUMS`` (``sha256sum`` format, paths relative to ``runs/``); `load_agent` refuses a
shipped file whose content differs from the one listed (`check_shipped`).
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import errno
import hashlib
import json
import math
import os
import shutil
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from tqdm import tqdm

from drl.buffer import ReplayBuffer
from drl.ddpg import DDPGAgent, DDPGConfig, noise_scale
from drl.env import OBSERVATIONS, UavMecEnv, action_size, observation_size
from drl.networks import MLP, actor_action, make_actor
from drl.vector_env import UavMecVectorEnv
from model.atomic import atomic_path, atomic_write_text, json_text, remove_stale_temporaries
from model.evaluate import VIOLATION_KINDS, Evaluation
from model.plan import Plan
from model.processes import exclusive_lock
from model.scenario import Scenario, ScenarioError
from model.scenario_file import load_scenario, save_scenario
from model.units import watt_to_dbm

__all__ = [
    "BEST_POLICY_FILE",
    "CHECKPOINT_FILE",
    "GREEDY_LOG_COLUMNS",
    "GREEDY_LOG_FILE",
    "LOCK_FILE",
    "LOG_COLUMNS",
    "LOG_FILE",
    "POLICY_FILE",
    "RUN_FILES",
    "SHIPPED_MANIFEST",
    "GreedyEpisode",
    "RunDirectoryError",
    "RunInUseError",
    "TrainedAgent",
    "TrainingDivergedError",
    "TrainingRun",
    "best_greedy_cost",
    "check_policy_fits",
    "check_shipped",
    "existing_run_files",
    "file_sha256",
    "greedy_episode",
    "greedy_plan",
    "is_study_dir",
    "load_agent",
    "read_saved",
    "run_lock",
    "run_settings",
    "save_policy",
    "train",
]

CHECKPOINT_FILE = "checkpoint.pt"
POLICY_FILE = "policy.pt"
BEST_POLICY_FILE = "best_policy.pt"
LOG_FILE = "log.csv"
GREEDY_LOG_FILE = "greedy.csv"
CONFIG_FILE = "config.json"
SCENARIO_FILE = "scenario.toml"
LOCK_FILE = "train.lock"
# What a run directory holds (`train`'s and `drl.general.clone`'s): a directory with any of
# them holds a run.
RUN_FILES = (
    CONFIG_FILE, SCENARIO_FILE, LOG_FILE, GREEDY_LOG_FILE, CHECKPOINT_FILE, POLICY_FILE,
    BEST_POLICY_FILE,
)  # fmt: skip
CHECKPOINT_FORMAT = 1
# The repository's shipped runs (`ddpg-shipped` and `general` load them) and their manifest.
SHIPPED_RUNS_DIR = Path(__file__).resolve().parent.parent / "runs"
SHIPPED_MANIFEST = "SHA256SUMS"


# --- training ---------------------------------------------------------------------------------
class TrainingDivergedError(RuntimeError):
    """A loss or a return became NaN or infinite; the run stopped, its last checkpoint kept."""


# What the safety layer changed in an episode (0 without it), summed from the steps' info:
# users raised, users silenced, steps moved, and the slots of the local tail.
SHIELD_COUNTS = ("shield_raised", "shield_silenced", "shield_moved", "tail_slots")

# What `evaluate` reports about an episode, as both logs write it.
_FIGURE_COLUMNS = (
    "cost",
    "energy_j",
    "delay_s",
    "unfinished_bits",
    *(f"violations_{kind}" for kind in VIOLATION_KINDS),
    "steps",
    "end",
)
LOG_COLUMNS = (
    "episode",
    "return",
    *_FIGURE_COLUMNS,
    "clipped_altitude",
    "clipped_area",
    *SHIELD_COUNTS,
    "noise_scale",
    "critic_loss",
    "actor_loss",
    "wall_time_s",
)
GREEDY_LOG_COLUMNS = ("episode", *_FIGURE_COLUMNS)


class CsvLog:
    """A CSV log with one row per episode, rewritten atomically after every row.

    Rewriting the whole file keeps it a complete CSV whatever happens to the process; a
    thousand rows take about a millisecond.
    """

    def __init__(self, path, columns, key: str = "episode") -> None:
        self.path = Path(path)
        self.columns = tuple(columns)
        self.key = key  # the counter column a resumed run cuts the log back by
        self.rows: list[dict] = []

    def load(self, up_to_episode: int) -> None:
        """Read the log of a resumed run, keeping the rows of episodes <= `up_to_episode`;
        RunDirectoryError naming the file if it is not such a log."""
        if self.path.exists():
            try:
                with open(self.path, newline="", encoding="utf-8") as handle:
                    rows = list(csv.DictReader(handle))
                self.rows = [row for row in rows if int(row[self.key]) <= up_to_episode]
            except (UnicodeDecodeError, csv.Error, KeyError, TypeError, ValueError):
                raise RunDirectoryError(
                    f"{self.path} is not the run's log (a CSV whose column {self.key!r} counts "
                    "the rows); restore it, or start a new run"
                ) from None
        self._write()

    def append(self, row: dict) -> None:
        self.rows.append(row)
        self._write()

    def _write(self) -> None:
        try:
            with (
                atomic_path(self.path) as temporary,
                open(temporary, "w", newline="", encoding="utf-8") as handle,
            ):
                writer = csv.DictWriter(handle, fieldnames=self.columns)
                writer.writeheader()
                writer.writerows(self.rows)
        except OSError as error:  # a full disk's error names no file: name the log
            raise _named(error, self.path) from None


def _figures(evaluation: Evaluation, terminated: bool, steps: int) -> dict:
    """The `_FIGURE_COLUMNS` of an episode of `steps` environment steps; floats written so that
    they read back exactly. (The plan can be longer: a local tail is played in one step.)"""
    if evaluation.unfinished_bits == 0.0:
        end = "done"  # every task finished
    elif terminated:
        end = "energy"  # the UAV's energy budget is spent
    else:
        end = "time"  # truncated at max_slots
    as_json = evaluation.to_dict()  # the logs name figures as the model's JSON does (energy_j)
    names = ("cost", "energy_j", "delay_s", "unfinished_bits")
    figures = {name: repr(as_json[name]) for name in names}
    for kind, report in as_json["violations"].items():
        figures[f"violations_{kind}"] = report["slots"]
    figures.update(steps=steps, end=end)
    return figures


def _feasible_row(row: dict) -> bool:
    """A greedy log row whose plan finished every task and broke no constraint."""
    return float(row["unfinished_bits"]) == 0.0 and all(
        int(row[f"violations_{kind}"]) == 0 for kind in VIOLATION_KINDS
    )


def best_greedy_cost(rows) -> float:
    """The lowest cost of a feasible greedy plan among greedy log rows (inf if none)."""
    return min((float(row["cost"]) for row in rows if _feasible_row(row)), default=math.inf)


@dataclass(frozen=True)
class TrainingRun:
    """What `train` leaves: the run directory, its counters and the final actor."""

    out_dir: Path
    episodes: int  # episodes completed
    steps: int  # environment steps taken
    agent: TrainedAgent

    @property
    def log_path(self) -> Path:
        return self.out_dir / LOG_FILE

    @property
    def greedy_log_path(self) -> Path:
        return self.out_dir / GREEDY_LOG_FILE

    @property
    def checkpoint_path(self) -> Path:
        return self.out_dir / CHECKPOINT_FILE

    @property
    def policy_path(self) -> Path:
        return self.out_dir / POLICY_FILE

    @property
    def best_policy_path(self) -> Path:
        return self.out_dir / BEST_POLICY_FILE


def environment_of(config, scenario: Scenario, scheme: str, *, random_layout=False) -> UavMecEnv:
    """The environment a run with `config` rolls out in (`random_layout` False: its greedy
    rollouts fly the scenario's or a given layout) or trains in (True, or None: the run's
    own); its settings are `DDPGConfig.env_config`'s."""
    return UavMecEnv(scenario, scheme, config.env_config(random_layout))


def run_settings(out_dir) -> tuple[Scenario, str, DDPGConfig]:
    """The scenario, scheme and configuration of the run in `out_dir` (from its checkpoint)."""
    path = Path(out_dir) / CHECKPOINT_FILE
    if not path.exists():
        raise FileNotFoundError(_nothing_to_resume(Path(out_dir)))
    saved = read_saved(path, "cpu", entries=_CHECKPOINT_ENTRIES)
    return _saved_scenario(saved, path), saved["scheme"], _saved_config(saved, path)


def _nothing_to_resume(out: Path) -> str:
    """What to say when `out` holds no checkpoint to resume from, and what to do instead."""
    message = f"{out}: no {CHECKPOINT_FILE} to resume from"
    if (out / LOG_FILE).exists():
        message += (
            f"; the run stopped before its first checkpoint ({LOG_FILE} holds its first "
            "episodes only), so there is nothing to resume: train again into the same "
            "directory without --resume and with --force (Python: resume=False), which starts "
            "the run over from episode 0"
        )
    return message


# --- the run directory: one writer, its files checked ----------------------------------------
class RunInUseError(RuntimeError):
    """Another process trains in the run directory (it holds ``train.lock``)."""


class RunDirectoryError(ValueError):
    """A directory `train` must not write a run into, or whose files no longer hold the run's
    start (the CLI names its ``--out``)."""


def is_study_dir(path) -> bool:
    """Whether `path` is a study directory (``uavmec study ...``'s ``--out``): training there
    would replace its config.json and scenario.toml (`studies.grid.is_study_dir`)."""
    from studies.grid import is_study_dir as study_dir_test  # studies import drl, not the reverse

    return study_dir_test(path)


def existing_run_files(out_dir) -> list[str]:
    """The names of `RUN_FILES` that `out_dir` holds (none for a missing directory)."""
    out = Path(out_dir)
    return [name for name in RUN_FILES if os.path.lexists(out / name)]


@contextlib.contextmanager
def run_lock(out_dir):
    """Hold the run directory's lock (``train.lock``, holding this process's pid) while training.

    As `studies.grid.study_lock` (both are `model.processes.exclusive_lock`): an ``flock`` on
    the file, which the system drops when its holder ends however it ends, so a file left by a
    killed holder is taken over (with a line on stderr). The file is removed on release, and so
    is the directory if this call created it and nothing was written into it (a refused run
    leaves nothing behind).

    Raises
    ------
    RunDirectoryError
        If `out_dir` is a study directory or not a directory.
    RunInUseError
        If another process holds the lock; the message names the directory and its pid.
    """
    out = Path(out_dir)
    if os.path.exists(out) and not out.is_dir():
        raise RunDirectoryError(f"{out} is not a directory")
    if is_study_dir(out):
        raise RunDirectoryError(
            f"{out} is a study directory (it holds a study's cells/ or study.lock); training "
            "would replace its config.json and scenario.toml: choose another --out (out_dir) "
            "for the run"
        )
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    path = out / LOCK_FILE

    def busy(who: str) -> RunInUseError:
        return RunInUseError(
            f"{out} is in use: another training runs there ({who}, lock {path}); wait for it "
            "to finish, stop it, or choose another --out"
        )

    try:
        with exclusive_lock(path, busy):
            yield path
    finally:
        if created:
            with contextlib.suppress(OSError):
                out.rmdir()  # only if empty: nothing of a run is ever removed here


def _named(error: OSError, path: Path) -> OSError:
    """`error` naming `path` (a full disk's ENOSPC from a write names no file)."""
    if error.filename is not None or error.strerror is None:
        return error
    return type(error)(error.errno, error.strerror, str(path))


@contextlib.contextmanager
def _naming(path):
    """An OSError while writing `path` names it (see `_named`)."""
    try:
        yield
    except OSError as error:
        raise _named(error, Path(path)) from None


def _free_bytes(path: Path) -> int:
    """The bytes free on the disk of `path` (or of its nearest existing folder)."""
    while not path.exists() and path != path.parent:
        path = path.parent
    return shutil.disk_usage(path).free


def _torch_save(saved: dict, path: Path) -> None:
    """`torch.save` to `path` atomically; a failed write (torch says a full disk in a
    RuntimeError of its own words) is an OSError naming `path`, the file left as it was."""
    try:
        with atomic_path(path) as temporary:
            torch.save(saved, temporary)
    except OSError as error:
        raise _named(error, path) from None
    except RuntimeError as error:
        free = _free_bytes(path.parent)
        reason = str(error).strip().splitlines()[-1] if str(error).strip() else "write failed"
        raise OSError(
            errno.ENOSPC if free < 1 << 20 else errno.EIO,
            f"cannot be written ({reason}; {free} bytes free on its disk)",
            str(path),
        ) from None


def _checkpoint_sizes(agent, buffer) -> tuple[int, int]:
    """Estimated bytes of a checkpoint.pt with a full replay buffer, and of a policy.pt."""

    def size(state) -> int:
        return sum(t.numel() * t.element_size() for t in state.values() if torch.is_tensor(t))

    networks = sum(size(net.state_dict()) for net in agent.networks().values())
    actor = size(agent.actor.state_dict())
    memory = ("observations", "actions", "rewards", "next_observations", "terminated")
    replay = sum(getattr(buffer, name).numel() * 4 for name in memory)
    # Adam keeps two moments per parameter; a few kB of pickled structure and random states.
    return replay + 3 * networks + (1 << 16), actor + (1 << 14)


def _check_disk_space(out: Path, agent, buffer) -> None:
    """Refuse a run whose disk cannot hold a few checkpoints (each is written beside the last
    before it replaces it), before any episode: a full disk found at the first checkpoint
    costs the episodes before it."""
    checkpoint, policy = _checkpoint_sizes(agent, buffer)
    needed = 3 * (checkpoint + 2 * policy)  # checkpoint.pt, policy.pt, best_policy.pt, logs
    free = _free_bytes(out)
    if free < needed:
        raise OSError(
            errno.ENOSPC,
            f"{free} bytes free on its disk, but a run needs about {needed} (a checkpoint is "
            f"about {checkpoint} bytes and is written beside the last one); free some space or "
            "choose another --out",
            str(out),
        )


def _differences(found, started, prefix: str = "", bare=()) -> list[str]:
    """What differs between a settings file's mapping and what the run started with, one
    phrase per field (the keys of sections in `bare` named without their section's)."""
    if not isinstance(found, dict) or not isinstance(started, dict):
        if found == started:
            return []
        name = prefix.rstrip(".") or "the file"
        return [f"{name} is {found!r} but the run started with {started!r}"]
    phrases = []
    for key in started:
        name = f"{prefix}{key}"
        if key not in found:
            phrases.append(f"{name} is missing (the run started with {started[key]!r})")
        elif isinstance(started[key], dict):
            inner = "" if key in bare else f"{name}."
            phrases += _differences(found[key], started[key], inner, bare)
        elif found[key] != started[key]:
            phrases.append(f"{name} is {found[key]!r} but the run started with {started[key]!r}")
    phrases += [
        f"{prefix}{key} = {found[key]!r} is not a setting the run started with"
        for key in found
        if key not in started
    ]
    return phrases


def check_settings_file(path: Path, started: dict, bare=("config",)) -> None:
    """Refuse a run's config.json that no longer holds what the run `started` with: a changed
    field, or a file that is not JSON; a missing file is written again."""
    if not os.path.lexists(path):
        with _naming(path):
            atomic_write_text(path, json_text(started, indent=2))
        return
    try:
        found = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        where = (
            f" at line {error.lineno} column {error.colno}"
            if isinstance(error, json.JSONDecodeError)
            else ""
        )
        raise RunDirectoryError(
            f"{path}: not JSON{where} ({getattr(error, 'msg', error)}); it records what the "
            "run started with and must not be edited: restore it, or start a new run"
        ) from None
    except OSError as error:
        raise RunDirectoryError(f"{path}: cannot be read ({error.strerror})") from None
    differences = _differences(found, json.loads(json_text(started)), bare=bare)
    if differences:
        raise RunDirectoryError(
            f"{path}: " + "; ".join(differences) + ". The file records the run's start and is "
            "not read back: restore it (a resumed run takes another episode count from "
            "--episodes), or start a new run"
        )


def _scenario_file_value(field: dataclasses.Field, value):
    """A scenario field's value as its file writes it (noise powers in dBm)."""
    if field.metadata.get("file_unit") == "dBm":
        return float(watt_to_dbm(value))
    return value


def check_scenario_file(path: Path, started: Scenario) -> None:
    """Refuse a run's scenario.toml that no longer holds the scenario the run `started` with
    (naming the keys that differ), or one that cannot be read; a missing one is written again."""
    if not os.path.lexists(path):
        with _naming(path):
            save_scenario(started, path, overwrite=True)
        return
    try:
        found = load_scenario(path)
    except ScenarioError as error:
        raise RunDirectoryError(
            f"{error}; {path} records the scenario the run started with and must not be "
            "edited: restore it, or start a new run"
        ) from None
    if found == started:
        return
    differences = []
    for field in dataclasses.fields(Scenario):
        now, then = getattr(found, field.name), getattr(started, field.name)
        if now != then:
            key = field.name
            if field.metadata.get("file_unit") == "dBm":
                key = key.removesuffix("_w") + "_dbm"
            differences.append(
                f"{key} is {_scenario_file_value(field, now)!r} but the run started with "
                f"{_scenario_file_value(field, then)!r}"
            )
    raise RunDirectoryError(
        f"{path}: " + "; ".join(differences) + ". The file records the run's scenario: restore "
        "it, or train a new run on the new scenario"
    )


def _remove_stale_temporaries(out: Path) -> None:
    """Remove what a killed training left of its atomic writes in `out` (`model.atomic`)."""
    for name in RUN_FILES:
        remove_stale_temporaries(out, name)


# --- the shipped runs -------------------------------------------------------------------------
def file_sha256(path) -> str:
    """The sha256 of the file at `path`, in hex."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _read_manifest(manifest: Path) -> dict[str, str]:
    """``sha256sum`` lines (hash, two spaces or space-star, path) as {path: hash}."""
    listed = {}
    for line in manifest.read_text(encoding="utf-8").splitlines():
        if line.strip() and not line.startswith("#"):
            digest, _, name = line.partition(" ")
            listed[name.lstrip(" *")] = digest.lower()
    return listed


def check_shipped(path, root=None) -> None:
    """Refuse a shipped run's file that is not the one shipped.

    A file under `root` (the repository's ``runs/`` by default) is checked against the manifest
    ``SHA256SUMS`` there: a listed file must have the sha256 listed, and a file beside listed
    ones (in a shipped run's directory) must be listed itself. Files elsewhere, and under a
    `root` without a manifest, are not checked.

    Raises
    ------
    ValueError
        Naming the file, the manifest and the expected sha256.
    """
    root = Path(SHIPPED_RUNS_DIR if root is None else root).resolve()
    manifest = root / SHIPPED_MANIFEST
    target = Path(path).resolve()
    try:
        relative = target.relative_to(root).as_posix()
    except ValueError:
        return
    if not manifest.is_file():
        return
    listed = _read_manifest(manifest)
    expected = listed.get(relative)
    if expected is None:
        folder = relative.rpartition("/")[0]
        if any(name.rpartition("/")[0] == folder for name in listed):
            raise ValueError(
                f"{path} is not a shipped file: {manifest} lists the files of {root / folder} "
                f"and not {relative}; it was written there later (remove it, or train with "
                "another --out)"
            )
        return
    actual = file_sha256(target)
    if actual != expected:
        raise ValueError(
            f"{path} is not the shipped file: its sha256 is {actual}, but {manifest} records "
            f"{expected} for {relative}; it was overwritten (by a training run, say). Restore "
            f"it (git checkout -- runs/{relative}), or if it was retrained on purpose, record "
            f"it: cd {root} && sha256sum {relative}, into {SHIPPED_MANIFEST}"
        )


def train(
    scenario: Scenario | None,
    scheme: str,
    config: DDPGConfig,
    out_dir,
    *,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    callback: Callable[[dict], bool | None] | None = None,
    tensorboard=None,
) -> TrainingRun:
    """Train the DDPG-based TDRA agent (Algorithm 1) and keep the run in `out_dir`.

    The same seed, configuration, torch thread count and device give the same logs row for row
    (but for `wall_time_s`), and a resumed run continues exactly as the uninterrupted run would.

    Parameters
    ----------
    scenario : Scenario or None
        The system; the paper's if None.
    scheme : {"noma", "tdma"}
        NOMA at the UAV, or the TDMA benchmark.
    config : DDPGConfig
        Table IV and the choices the paper leaves open.
    out_dir : str or Path
        The run directory (created), held under `run_lock` while training: another process
        training there, or a study directory, is refused. A new run refuses a directory that
        holds a run with a checkpoint (unless `overwrite`); a run stopped before its first
        checkpoint (logs, no checkpoint) has nothing to resume, and a new run in its directory
        starts it over, replacing its logs. A new run also refuses a disk that could not hold
        a few checkpoints.
    resume : bool
        Continue the run in `out_dir` from its checkpoint: the episode counter, the logs (cut
        back to the checkpoint's episode), networks, optimisers, replay buffer and every random
        state. Its scenario, scheme and configuration must be the run's, except `episodes`
        (to extend or shorten the run), `device` and `backward`; its config.json and
        scenario.toml must still hold what the run started with (they record the start: a
        resumed run with another `episodes` leaves them as they are).
    overwrite : bool
        For a new run: replace the run `out_dir` holds, its checkpoint and policies removed
        first (``uavmec train --force``).
    progress : bool
        Show a progress bar with the running return and cost (means of the last 10 episodes).
    callback : callable, optional
        Called with each episode's log row (a dict) after it is logged and any checkpoint is
        written. Returning False stops the run after that episode, with a checkpoint. An
        exception from it propagates as an interruption would: the run resumes from its last
        checkpoint.
    tensorboard : str or Path, optional
        Also write the logs' curves as TensorBoard scalars into this directory (see
        `drl.tensorboard_log`; the run is the same without). Needs the ``tensorboard`` extra.

    Returns
    -------
    TrainingRun

    Raises
    ------
    TrainingDivergedError
        If a loss or an episode's return is NaN or infinite.
    RunInUseError, RunDirectoryError
        See `out_dir` and `resume`.
    OSError
        A file that cannot be written, naming it (a full disk: see `out_dir`).
    ImportError
        With `tensorboard` but no ``tensorboard`` package, before anything is written.
    """
    if resume and overwrite:
        raise ValueError("resume and overwrite exclude each other (--resume, --force)")
    if tensorboard is not None:
        from drl.tensorboard_log import summary_writer_class

        summary_writer_class()  # refuse a missing package before any training
    with run_lock(out_dir):
        _remove_stale_temporaries(Path(out_dir))
        return _train(scenario, scheme, config, Path(out_dir), resume=resume,
                      overwrite=overwrite, progress=progress, callback=callback,
                      tensorboard=tensorboard)  # fmt: skip


def _train(scenario, scheme, config, out: Path, *, resume, overwrite, progress, callback,
           tensorboard=None) -> TrainingRun:  # fmt: skip
    """`train` in its locked directory: set up, resume or start, collect, and hand over."""
    run = _set_up(Scenario() if scenario is None else scenario, scheme, config, out, resume)
    if resume:
        _resume(run)
    else:
        _start(run, overwrite)
    run.logs.open(f"DDPG {scheme}", config.episodes, run.episodes_done, progress, tensorboard)
    run.started = time.perf_counter() - run.wall_time_s
    try:
        if run.vector_loop is None:
            _train_one_env(run, callback)
        else:
            _train_vectorised(run, callback)
        run.logs.close_bar()
    finally:
        run.logs.close_tensorboard()
    agent = load_agent(out / POLICY_FILE, config.device, check_manifest=False)  # just written
    return TrainingRun(out, run.episodes_done, run.steps, agent)


class _Logs:
    """A run's logs: log.csv and greedy.csv, the progress bar with the running return and cost
    (means of the last 10 episodes) and, where asked, TensorBoard's scalars."""

    def __init__(self, out: Path) -> None:
        self.log = CsvLog(out / LOG_FILE, LOG_COLUMNS)
        self.greedy = CsvLog(out / GREEDY_LOG_FILE, GREEDY_LOG_COLUMNS)
        self.recent_returns: deque[float] = deque(maxlen=10)
        self.recent_costs: deque[float] = deque(maxlen=10)
        self.bar = None
        self.tensorboard = None

    def open(self, desc: str, total: int, initial: int, progress: bool, tensorboard) -> None:
        """Show the progress bar and, with a `tensorboard` directory, open its event file."""
        self.bar = tqdm(total=total, initial=initial, desc=desc, unit="episode",
                        disable=not progress)  # fmt: skip
        if tensorboard is not None:
            from drl.tensorboard_log import TensorBoardLog

            self.tensorboard = TensorBoardLog(tensorboard)

    def episode(self, row: dict, episode_return: float, cost: float) -> None:
        """Log a training episode's row."""
        self.log.append(row)
        if self.tensorboard is not None:
            self.tensorboard.episode(row)
        self.recent_returns.append(episode_return)
        self.recent_costs.append(cost)
        self.bar.update()

    def show_means(self) -> None:
        self.bar.set_postfix({"return": f"{np.mean(self.recent_returns):.4g}",
                              "cost": f"{np.mean(self.recent_costs):.4g}"})  # fmt: skip

    def greedy_episode(self, row: dict) -> bool:
        """Log a checkpoint's greedy row; whether its plan is the cheapest feasible one yet."""
        best_before = best_greedy_cost(self.greedy.rows)
        self.greedy.append(row)
        if self.tensorboard is not None:
            self.tensorboard.greedy(row)
        return best_greedy_cost([row]) < best_before

    def close_bar(self) -> None:
        self.bar.close()

    def close_tensorboard(self) -> None:
        if self.tensorboard is not None:
            self.tensorboard.close()


@dataclass(eq=False)
class _Run:
    """A run in training: what it trains, its random streams, its counters and its logs."""

    out: Path
    scenario: Scenario
    scheme: str
    config: DDPGConfig
    agent: DDPGAgent
    buffer: ReplayBuffer
    noise_rng: np.random.Generator
    env: UavMecEnv | None  # the paper's loop, one environment
    vector_loop: _VectorLoop | None  # the vectorised loop (`num_envs` > 1)
    logs: _Logs
    started_with: dict  # what config.json records
    episodes_done: int = 0
    steps: int = 0
    wall_time_s: float = 0.0
    started: float = 0.0  # `time.perf_counter()` at the run's start, as if never interrupted

    @property
    def checkpoint_path(self) -> Path:
        return self.out / CHECKPOINT_FILE

    @property
    def replay_executed(self) -> bool:
        """Whether transitions store the action the safety layer played."""
        return self.config.shield == "safe" and self.config.replay_action == "executed"


def _set_up(scenario, scheme, config, out: Path, resume: bool) -> _Run:
    """A new run's environment(s), agent and replay buffer, every random stream from the seed:
    torch's for the networks' initialisation, and one numpy generator each for the noise, the
    replay sampling and the environment. A disk without room for its checkpoints is refused."""
    k = scenario.num_users
    vectorised = config.num_envs > 1
    env = None if vectorised else environment_of(config, scenario, scheme, random_layout=None)
    torch.manual_seed(config.seed)
    noise_seed, replay_seed, env_seed = np.random.SeedSequence(config.seed).spawn(3)
    noise_rng = np.random.default_rng(noise_seed)
    vector_loop = None
    if vectorised:
        envs = vector_environment_of(config, scenario, scheme)
        vector_loop = _VectorLoop(envs, env_seed, torch.device(config.device))
    else:
        env.np_random = np.random.default_rng(env_seed)
    inputs = observation_size(k, config.observation)
    agent = DDPGAgent(inputs, action_size(k), config)
    if config.initial_policy is not None:
        _start_from_policy(agent, Path(config.initial_policy), scenario, config, resume=resume)
    buffer = ReplayBuffer(config.buffer_size, inputs, action_size(k),
                          np.random.default_rng(replay_seed), config.device)  # fmt: skip
    _check_disk_space(out, agent, buffer)
    started_with = {"scheme": scheme, "config": config.to_dict()}  # config.json of a new run
    return _Run(out, scenario, scheme, config, agent, buffer, noise_rng, env, vector_loop,
                _Logs(out), started_with)  # fmt: skip


def _resume(run: _Run) -> None:
    """Continue `run` from its checkpoint: its files checked, then the agent, the replay
    buffer, every random state, the counters and the logs (cut back to the checkpoint)."""
    if not run.checkpoint_path.exists():
        raise FileNotFoundError(_nothing_to_resume(run.out))
    saved = read_saved(run.checkpoint_path, run.config.device, entries=_CHECKPOINT_ENTRIES)
    run.started_with = _check_run_files(run.out, saved)
    _check_same_run(saved, run.scenario, run.scheme, run.config)
    run.agent.load_state_dict(saved["agent"])
    run.buffer.load_state_dict(saved["replay_buffer"])
    run.noise_rng.bit_generator.state = saved["rng"]["noise"]
    run.buffer.rng.bit_generator.state = saved["rng"]["replay"]
    if run.vector_loop is not None:
        run.vector_loop.load_state_dict(saved["vector_loop"])
    else:
        run.env.np_random.bit_generator.state = saved["rng"]["env"]
    torch.set_rng_state(saved["rng"]["torch"])
    run.episodes_done, run.steps = int(saved["episodes"]), int(saved["steps"])
    run.wall_time_s = float(saved["wall_time_s"])
    run.logs.log.load(up_to_episode=run.episodes_done)
    run.logs.greedy.load(up_to_episode=run.episodes_done)
    _mend_best_policy(run.out, run.logs.greedy.rows, run.episodes_done)


def _start(run: _Run, overwrite: bool) -> None:
    """Start a new run in its directory: refuse a run there (unless `overwrite`, which removes
    its checkpoint and policies), and write what the run starts with."""
    out, log, greedy_log = run.out, run.logs.log, run.logs.greedy
    if run.checkpoint_path.exists() and not overwrite:
        raise FileExistsError(
            f"{out} holds a run; resume it (--resume, resume=True), start it over (--force, "
            "overwrite=True) or choose another directory"
        )
    if overwrite:
        # The checkpoint first: stopped here, the directory is a run without one, which a new
        # run starts over.
        for name in (CHECKPOINT_FILE, POLICY_FILE, BEST_POLICY_FILE):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(out / name)
    if log.path.exists() or greedy_log.path.exists():
        # Stopped before its first checkpoint: nothing to resume, so start over cleanly.
        log._write()
        greedy_log._write()
    with _naming(out / SCENARIO_FILE):
        save_scenario(run.scenario, out / SCENARIO_FILE, overwrite=True)
    with _naming(out / CONFIG_FILE):
        atomic_write_text(out / CONFIG_FILE, json_text(run.started_with, indent=2))


def _checkpoint(run: _Run) -> None:
    """Save checkpoint.pt and policy.pt, and log the greedy policy's episode (on its own
    environment and the scenario's layout, or the validation layouts: no random stream is
    touched), keeping its policy as best_policy.pt if its plan is the cheapest feasible yet."""
    vectorised = run.vector_loop is not None
    _save(
        run.out,
        agent=run.agent,
        buffer=run.buffer,
        rng={
            "noise": run.noise_rng.bit_generator.state,
            "replay": run.buffer.rng.bit_generator.state,
            "env": None if vectorised else run.env.np_random.bit_generator.state,
            "torch": torch.get_rng_state(),
        },
        counters={
            "episodes": run.episodes_done,
            "steps": run.steps,
            "wall_time_s": run.wall_time_s,
        },
        scenario=run.scenario,
        scheme=run.scheme,
        config=run.config,
        extra={
            "started_with": run.started_with,
            **({"vector_loop": run.vector_loop.state_dict()} if vectorised else {}),
        },
    )
    figures = _greedy_figures(run.agent, run.scenario, run.scheme, run.config)
    if run.logs.greedy_episode({"episode": run.episodes_done, **figures}):
        _keep_best_policy(run.out)


def _log_episode(run: _Run, episode_return: float, evaluation: Evaluation, terminated: bool,
                 episode_steps: int, counts: dict, noise_std: float,
                 loss_means) -> dict:  # fmt: skip
    """Count the episode just ended and log it as `evaluate` judges its plan (`loss_means`:
    the mean critic and actor losses, None before the first update); its log row."""
    run.episodes_done += 1
    run.steps += episode_steps
    run.wall_time_s = time.perf_counter() - run.started
    row = {
        "episode": run.episodes_done,
        "return": repr(episode_return),
        **_figures(evaluation, terminated, episode_steps),
        **counts,
        "noise_scale": repr(noise_std),
        "critic_loss": "" if loss_means is None else repr(loss_means[0]),
        "actor_loss": "" if loss_means is None else repr(loss_means[1]),
        "wall_time_s": f"{run.wall_time_s:.3f}",
    }
    run.logs.episode(row, episode_return, evaluation.cost)
    return row


class _Episode(NamedTuple):
    """What an episode of the paper's loop leaves for its log row."""

    episode_return: float
    steps: int
    counts: dict  # `_VECTOR_COUNTS`, summed from the steps' info
    loss_means: tuple[float, float] | None  # None without updates
    terminated: bool
    diverged: bool  # the actor's action was not finite: the episode stopped there


def _play_episode(run: _Run, episode: int, noise_std: float) -> _Episode:
    """One episode in one environment, each slot as Algorithm 1 has it: collect, store, and
    update the critic, the actor and the targets."""
    config, agent, env, buffer = run.config, run.agent, run.env, run.buffer
    observation, _ = env.reset()
    episode_return, episode_steps, terminated, diverged = 0.0, 0, False, False
    counts = dict.fromkeys(_VECTOR_COUNTS, 0)
    zero = torch.zeros((), device=agent.device)
    critic_loss_sum, actor_loss_sum, updates = zero.clone(), zero.clone(), 0
    while True:
        # Collect: a(n) = mu(s(n)) + N_n, clipped to [0, 1], played for one slot.
        action = agent.explore(observation, noise_std, run.noise_rng)
        if not np.isfinite(action).all():
            diverged = True  # the networks hold NaN: stop the episode, report it
            break
        next_observation, reward, terminated, truncated, info = env.step(action)
        # Store (s(n), a(n), r(n), s(n+1)); a time limit is not a terminal state. Under the
        # safety layer a(n) is the proposed action or the one the layer played.
        stored = info["executed_action"] if run.replay_executed else action
        buffer.add(observation, stored, reward, next_observation, terminated)
        # Update the critic, the actor and the targets on a random mini-batch.
        if len(buffer) >= config.learning_starts:
            critic_loss, actor_loss = agent.update(
                buffer.sample(config.batch_size),
                update_actor=episode >= config.critic_warmup_episodes,
            )
            critic_loss_sum += critic_loss
            actor_loss_sum += actor_loss
            updates += 1
        episode_return += reward
        episode_steps += 1
        counts["clipped_altitude"] += info["clipped_altitude"]
        counts["clipped_area"] += info["clipped_area"]
        for key in SHIELD_COUNTS:
            counts[key] += info.get(key, 0)
        observation = next_observation
        if terminated or truncated:
            break
    # The losses cross to the host once per episode, not once per step.
    loss_means = tuple((torch.stack([critic_loss_sum, actor_loss_sum]) / max(updates, 1)).tolist())
    return _Episode(episode_return, episode_steps, counts, loss_means if updates else None,
                    terminated, diverged)  # fmt: skip


def _train_one_env(run: _Run, callback) -> None:
    """The paper's loop, one environment: play an episode, check it, log it, and checkpoint
    every `checkpoint_every` episodes, at the end and where `callback` stops the run."""
    config = run.config
    for episode in range(run.episodes_done, config.episodes):
        noise_std = noise_scale(config, episode)
        played = _play_episode(run, episode, noise_std)
        critic_loss_mean, actor_loss_mean = played.loss_means or (0.0, 0.0)
        if played.diverged or not all(
            map(math.isfinite, (critic_loss_mean, actor_loss_mean, played.episode_return))
        ):
            raise TrainingDivergedError(
                f"training diverged in episode {episode + 1}: critic loss {critic_loss_mean}, "
                f"actor loss {actor_loss_mean}, return {played.episode_return}; the run stopped "
                f"and {_kept(run.checkpoint_path, run.episodes_done)}. Lower the learning rates "
                "or check the rewards."
            )
        row = _log_episode(run, played.episode_return, run.env.episode_evaluation(),
                           played.terminated, played.steps, played.counts, noise_std,
                           played.loss_means)  # fmt: skip
        run.logs.show_means()
        due = run.episodes_done % config.checkpoint_every == 0
        due = due or run.episodes_done == config.episodes
        if due:
            _checkpoint(run)
        if callback is not None and callback(row) is False:
            if not due:
                _checkpoint(run)
            break


def _vector_step(run: _Run, noise_std: float):
    """One step of every environment: collect, store the N transitions, make one update and
    tally; the environments' `terminated` and `ended` flags and the step's info."""
    config, agent, loop = run.config, run.agent, run.vector_loop
    observation = loop.observation
    action = agent.explore_batch(observation, noise_std, run.noise_rng)
    if not np.isfinite(action).all():
        raise TrainingDivergedError(
            f"training diverged after episode {run.episodes_done}: the actor's actions are not "
            f"finite; the run stopped and {_kept(run.checkpoint_path, run.episodes_done)}. "
            "Lower the learning rates or check the rewards."
        )
    next_observation, reward, terminated, truncated, info = loop.envs.step(action)
    ended = terminated | truncated
    final = stored_next_observation(ended, next_observation, info)
    stored = info["executed_action"] if run.replay_executed else action
    run.buffer.add_batch(observation, stored, reward, final, terminated)
    losses = None
    if len(run.buffer) >= config.learning_starts:
        losses = torch.stack(
            agent.update(
                run.buffer.sample(config.batch_size),
                update_actor=run.episodes_done >= config.critic_warmup_episodes,
            )
        )
    loop.tally(next_observation, reward, info, losses)
    return terminated, ended, info


def _train_vectorised(run: _Run, callback) -> None:
    """The vectorised loop: each step plays a slot in every environment, stores the N
    transitions and makes one update; an episode is logged when it ends, in any environment,
    and a checkpoint follows the step where one is due, the run ends or `callback` stops it."""
    config = run.config
    stopped = False
    while not stopped and run.episodes_done < config.episodes:
        noise_std = noise_scale(config, run.episodes_done)
        terminated, ended, info = _vector_step(run, noise_std)
        due = False
        for i in np.flatnonzero(ended):
            episode_return, episode_steps, counts, loss_means = run.vector_loop.finish(i)
            if run.episodes_done == config.episodes or stopped:
                continue  # ended beside the run's last episode: not part of the run
            if not all(map(math.isfinite, (*(loss_means or ()), episode_return))):
                raise TrainingDivergedError(
                    f"training diverged in episode {run.episodes_done + 1}: losses (critic, "
                    f"actor) {loss_means}, return {episode_return}; the run stopped and "
                    f"{_kept(run.checkpoint_path, run.episodes_done)}. Lower the learning rates "
                    "or check the rewards."
                )
            row = _log_episode(run, episode_return, info["final_evaluation"][i],
                               bool(terminated[i]), episode_steps, counts, noise_std,
                               loss_means)  # fmt: skip
            due |= run.episodes_done % config.checkpoint_every == 0
            if callback is not None and callback(row) is False:
                stopped = True
        if ended.any():
            run.logs.show_means()
        if due or stopped or run.episodes_done == config.episodes:
            _checkpoint(run)


def _kept(checkpoint_path: Path, episodes_done: int) -> str:
    """What a diverged run keeps, for its message."""
    if checkpoint_path.exists():
        return f"{checkpoint_path} keeps episode {episodes_done}"
    return "no checkpoint was written yet (a new run in the directory starts over)"


def vector_environment_of(config, scenario: Scenario, scheme: str) -> UavMecVectorEnv:
    """The `config.num_envs` environments a vectorised run trains in: `environment_of`'s, with
    random layouts where the run draws them, stepped as one batch."""
    return UavMecVectorEnv(
        config.num_envs,
        scenario,
        scheme,
        config.env_config(),
        executed_action=config.replay_action == "executed",
    )


def stored_next_observation(ended, next_observation, info):
    """The next observations a vector step's transitions are stored with: where an episode
    ended, its last observation (`info["final_obs"]`, SAME_STEP autoreset), not the next
    episode's first, so the critic bootstraps from the state the action led to."""
    if not ended.any():
        return next_observation
    return np.where(ended[:, None], info["final_obs"], next_observation)


class _VectorLoop:
    """What the vectorised training loop carries between steps: the environments' current
    observations and each environment's running episode figures, all of it in checkpoints."""

    def __init__(self, envs: UavMecVectorEnv, env_seed: np.random.SeedSequence, device) -> None:
        self.envs = envs
        n = envs.num_envs
        seeds = [int(seed) for seed in env_seed.generate_state(n)]
        self.observation, _ = envs.reset(seed=seeds)
        self.returns = np.zeros(n)
        self.steps = np.zeros(n, dtype=np.int64)
        self.counts = {key: np.zeros(n, dtype=np.int64) for key in _VECTOR_COUNTS}
        # On the networks' device, summed without a host sync (as the paper's loop sums them).
        self.loss_sums = torch.zeros((n, 2), device=device)
        self.updates = np.zeros(n, dtype=np.int64)

    def tally(self, next_observation, reward, info, losses) -> None:
        """Add a step's rewards, counts and losses (a (2,) tensor, or None before updates)."""
        self.observation = next_observation
        self.returns += reward
        self.steps += 1
        for key in _VECTOR_COUNTS:
            self.counts[key] += info[key]
        if losses is not None:
            self.loss_sums += losses
            self.updates += 1

    def finish(self, i: int):
        """Environment i's ended episode: its return, steps, counts and mean losses (None
        without updates), its tallies then cleared for the next."""
        figures = (
            float(self.returns[i]),
            int(self.steps[i]),
            {key: int(value[i]) for key, value in self.counts.items()},
            None if not self.updates[i] else tuple((self.loss_sums[i] / self.updates[i]).tolist()),
        )  # fmt: skip
        self.returns[i] = 0.0
        self.steps[i] = self.updates[i] = 0
        self.loss_sums[i] = 0.0
        for value in self.counts.values():
            value[i] = 0
        return figures

    def state_dict(self) -> dict:
        return {
            "envs": self.envs.state_dict(),
            "observation": torch.from_numpy(self.observation.copy()),
            "returns": torch.from_numpy(self.returns.copy()),
            "steps": torch.from_numpy(self.steps.copy()),
            "counts": {key: torch.from_numpy(value.copy()) for key, value in self.counts.items()},
            "loss_sums": self.loss_sums.cpu(),
            "updates": torch.from_numpy(self.updates.copy()),
        }

    def load_state_dict(self, state: dict) -> None:
        self.envs.load_state_dict(state["envs"])
        self.observation = state["observation"].numpy().copy()
        self.returns = state["returns"].numpy().copy()
        self.steps = state["steps"].numpy().copy()
        self.counts = {key: value.numpy().copy() for key, value in state["counts"].items()}
        self.loss_sums = state["loss_sums"].to(self.loss_sums.device)
        self.updates = state["updates"].numpy().copy()


_VECTOR_COUNTS = ("clipped_altitude", "clipped_area", *SHIELD_COUNTS)


def _start_from_policy(agent, path: Path, scenario: Scenario, config: DDPGConfig, *,
                       resume: bool) -> None:  # fmt: skip
    """Copy the actor of the policy file `path` into the agent's actor and target actor (a new
    run; a resumed one has its own) and, with `DDPGConfig.clone_alpha`, keep it as the actor the
    loss stays near; ValueError naming both where the policy is not one this run's actor can
    be."""
    initial = load_agent(path, config.device)
    check_policy_fits(initial, scenario)
    mine = (config.observation, config.actor, config.hidden_sizes)
    theirs = (initial.config.observation, initial.config.actor, initial.config.hidden_sizes)
    if mine != theirs:
        raise ValueError(
            f"initial_policy {path} observes {theirs[0]!r} with a {theirs[1]!r} actor of hidden "
            f"sizes {theirs[2]}; this run's are {mine[0]!r}, {mine[1]!r} and {mine[2]}"
        )
    if config.clone_alpha is not None:
        agent.reference_actor = initial.actor  # frozen by load_agent
    if resume:
        return
    state = initial.actor.state_dict()
    agent.actor.load_state_dict(state)
    agent.actor_target.load_state_dict(state)


def _greedy_figures(agent, scenario: Scenario, scheme: str, config: DDPGConfig) -> dict:
    """The greedy log's figures of a checkpoint: its episode on the scenario's layout, or with
    `DDPGConfig.validation_layouts` the validation layouts' mean cost, energy and delay, their
    summed unfinished bits, violations and steps, and ``end`` "done" only if all finished."""
    if not config.validation_layouts:
        greedy = greedy_episode(agent, scenario, scheme)
        return _figures(greedy.evaluation, greedy.terminated, greedy.steps)
    from drl.general import VALIDATION_LAYOUT_SEEDS
    from model.scenario import with_random_users

    rows = []
    for seed in VALIDATION_LAYOUT_SEEDS[: config.validation_layouts]:
        greedy = greedy_episode(agent, with_random_users(scenario, seed), scheme)
        rows.append(_figures(greedy.evaluation, greedy.terminated, greedy.steps))
    figures = {
        name: repr(float(np.mean([float(row[name]) for row in rows])))
        for name in ("cost", "energy_j", "delay_s")
    }
    figures["unfinished_bits"] = repr(float(sum(float(row["unfinished_bits"]) for row in rows)))
    for kind in VIOLATION_KINDS:
        figures[f"violations_{kind}"] = sum(int(row[f"violations_{kind}"]) for row in rows)
    figures["steps"] = sum(int(row["steps"]) for row in rows)
    ends = {row["end"] for row in rows}
    figures["end"] = "done" if ends == {"done"} else "/".join(sorted(ends))
    return figures


def _save(out: Path, *, agent, buffer, rng, counters, scenario, scheme, config,
          extra=None) -> None:  # fmt: skip
    """Write checkpoint.pt (to resume) and policy.pt (to roll out), each atomically."""
    common = {
        "format": CHECKPOINT_FORMAT,
        "scenario": scenario.to_dict(),
        "scheme": scheme,
        "config": config.to_dict(),
        **counters,
    }
    checkpoint = {
        **common,
        "agent": agent.state_dict(),
        "replay_buffer": buffer.state_dict(),
        "rng": rng,
        **(extra or {}),
    }
    policy = {**common, "actor": agent.actor.state_dict()}
    try:
        _torch_save(checkpoint, out / CHECKPOINT_FILE)
    except OSError as error:
        # The actor alone is far smaller than the checkpoint (no replay buffer): keep it if it
        # fits, so that the episodes trained since the last checkpoint are not all lost.
        kept = f"{POLICY_FILE} could not be written either"
        with contextlib.suppress(OSError):
            _torch_save(policy, out / POLICY_FILE)
            kept = f"{POLICY_FILE} holds the actor of episode {counters['episodes']}"
        raise OSError(
            error.errno,
            f"{error.strerror}; {CHECKPOINT_FILE} keeps the last checkpoint written, if any, "
            f"and {kept}",
            error.filename,
        ) from None
    _torch_save(policy, out / POLICY_FILE)


def save_policy(path: Path, actor: MLP, scenario: Scenario, scheme: str, config: DDPGConfig,
                episodes: int) -> None:  # fmt: skip
    """Write a ``policy.pt`` that `load_agent` reads (the actor and what it acts with),
    atomically; a cloned actor is saved with ``episodes = 0`` (no RL episode behind it)."""
    saved = {
        "format": CHECKPOINT_FORMAT,
        "scenario": scenario.to_dict(),
        "scheme": scheme,
        "config": config.to_dict(),
        "episodes": episodes,
        "steps": 0,
        "wall_time_s": 0.0,
        "actor": actor.state_dict(),
    }
    _torch_save(saved, Path(path))


def _keep_best_policy(out: Path) -> None:
    """The policy just saved is the best so far: copy it to best_policy.pt, atomically."""
    try:
        with atomic_path(out / BEST_POLICY_FILE) as temporary:
            shutil.copyfile(out / POLICY_FILE, temporary)
    except OSError as error:
        raise _named(error, out / BEST_POLICY_FILE) from None


def _mend_best_policy(out: Path, greedy_rows: list[dict], episodes_done: int) -> None:
    """On resume: a run stopped between logging a new best greedy plan at its last checkpoint
    and copying the policy has that policy in policy.pt still; copy it as the run would have."""
    feasible = [row for row in greedy_rows if _feasible_row(row)]
    if not feasible:
        return
    best = min(feasible, key=lambda row: float(row["cost"]))
    path = out / BEST_POLICY_FILE
    kept = int(read_saved(path, "cpu")["episodes"]) if path.exists() else None
    if int(best["episode"]) == episodes_done and kept != episodes_done:
        _keep_best_policy(out)


def _check_same_run(saved: dict, scenario: Scenario, scheme: str, config: DDPGConfig) -> None:
    """A resumed run must be the run it continues (its total episodes, its device and who forms
    its gradients may change)."""
    differences = []
    if saved["scheme"] != scheme:
        differences.append(f"scheme {saved['scheme']!r}, not {scheme!r}")
    if _saved_scenario(saved, "the checkpoint") != scenario:
        differences.append("another scenario")
    free = ("episodes", "device", "backward")
    # Through DDPGConfig, so that a field the saved run predates reads as its default.
    saved_config = _saved_config(saved, "the checkpoint").to_dict()
    settled = {key: v for key, v in saved_config.items() if key not in free}
    wanted = {key: v for key, v in config.to_dict().items() if key not in free}
    differences += [
        f"{key} = {settled[key]!r}, not {wanted[key]!r}"
        for key in settled
        if settled[key] != wanted[key]
    ]
    if differences:
        raise ValueError("cannot resume: the run was trained with " + "; ".join(differences))


# --- the trained agent ------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class TrainedAgent:
    """A trained actor with what it was trained on: enough to act and to roll out a plan."""

    actor: MLP
    config: DDPGConfig
    scenario: Scenario
    scheme: str
    episodes: int  # training episodes behind this actor

    def greedy_action(self, observation: np.ndarray) -> np.ndarray:
        """mu(s): the actor's action for one observation, float32 in [0, 1]."""
        return actor_action(self.actor, observation, self.config.device)


# What every file `read_saved` reads holds, and what a checkpoint adds.
_SAVED_ENTRIES = ("scenario", "scheme", "config", "episodes")
_CHECKPOINT_ENTRIES = (
    *_SAVED_ENTRIES, "steps", "wall_time_s", "agent", "replay_buffer", "rng",
)  # fmt: skip


def _saved_scenario(saved: dict, path) -> Scenario:
    """The scenario a saved run holds; ValueError naming the file if it is not one."""
    try:
        return Scenario(**saved["scenario"])
    except (TypeError, ValueError) as error:
        raise ValueError(f"{path}: its scenario entry is not a scenario ({error})") from None


def _saved_config(saved: dict, path) -> DDPGConfig:
    """The DDPGConfig a saved run holds; ValueError naming the file if it is not one."""
    try:
        return DDPGConfig.from_dict(saved["config"])
    except (TypeError, ValueError, AttributeError) as error:
        raise ValueError(f"{path}: its config entry is not a DDPGConfig ({error})") from None


def _check_run_files(out: Path, saved: dict) -> dict:
    """On resume: the run's config.json and scenario.toml must hold what it started with (the
    checkpoint records both); returns the config.json record, for the next checkpoints."""
    started = saved.get("started_with")
    if started is None:
        # A checkpoint older than the record: what it holds, but for what a resume may change.
        started = {"scheme": saved["scheme"], "config": dict(saved["config"])}
        found = None
        with contextlib.suppress(OSError, ValueError):
            found = json.loads((out / CONFIG_FILE).read_text(encoding="utf-8"))
        if isinstance(found, dict) and isinstance(found.get("config"), dict):
            for key in ("episodes", "device", "backward"):
                if key in found["config"]:
                    started["config"][key] = found["config"][key]
    check_settings_file(out / CONFIG_FILE, started)
    check_scenario_file(out / SCENARIO_FILE, _saved_scenario(saved, out / CHECKPOINT_FILE))
    return started


def read_saved(path: Path, device: str, *, entries=_SAVED_ENTRIES) -> dict:
    """A ``policy.pt`` or ``checkpoint.pt`` written by `train`; ValueError naming the file if it
    is anything else (another file, a truncated one, another format, an entry of `entries`
    missing)."""
    path = Path(path)
    try:
        saved = torch.load(path, map_location=device, weights_only=True)
    except FileNotFoundError:
        raise
    except Exception:  # torch raises many kinds, in its own words, for a file not its own
        size = path.stat().st_size if path.is_file() else 0
        raise ValueError(
            f"{path} is not a uavmec DDPG checkpoint: it cannot be read as one ({size} bytes; "
            "truncated, corrupt or another program's file). Use the policy.pt or "
            "checkpoint.pt that `uavmec train` wrote, or train again"
        ) from None
    if not isinstance(saved, dict) or saved.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not a uavmec DDPG checkpoint (format {CHECKPOINT_FORMAT})")
    missing = [name for name in entries if name not in saved]
    if missing:
        raise ValueError(
            f"{path} is not a complete uavmec DDPG checkpoint: it has no {', '.join(missing)} "
            f"entr{'y' if len(missing) == 1 else 'ies'}. Use the policy.pt or checkpoint.pt "
            "that `uavmec train` wrote, or train again"
        )
    return saved


def load_agent(path, device: str = "cpu", *, best: bool = False,
               check_manifest: bool = True) -> TrainedAgent:  # fmt: skip
    """The actor of a run: a ``policy.pt``, ``best_policy.pt`` or ``checkpoint.pt`` file, or a
    run directory.

    Parameters
    ----------
    path : str or Path
        A ``*.pt`` file written by `train`, or the run directory (its ``policy.pt``, the last
        actor; with `best`, its ``best_policy.pt``).
    device : str
        Where to put the actor.
    best : bool
        For a run directory: the actor whose greedy plan was the cheapest feasible one among
        the run's checkpoints (``best_policy.pt``), not the last one.
    check_manifest : bool
        Refuse a shipped file (under the repository's ``runs/``) that is not the one its
        manifest lists (`check_shipped`).
    """
    path = Path(path)
    if path.is_dir():
        path = path / (BEST_POLICY_FILE if best else POLICY_FILE)
        if best and not path.exists():
            raise FileNotFoundError(
                f"{path.parent}: no {BEST_POLICY_FILE} (no checkpoint's greedy plan was feasible, "
                "or the run predates it)"
            )
    if check_manifest:
        check_shipped(path)
    saved = read_saved(path, device)
    config = dataclasses.replace(_saved_config(saved, path), device=device)
    scenario = _saved_scenario(saved, path)
    k = scenario.num_users
    inputs = observation_size(k, config.observation)
    actor = make_actor(inputs, action_size(k), config.hidden_sizes, architecture=config.actor).to(
        device
    )
    # policy.pt holds the actor alone; checkpoint.pt holds it among the agent's networks.
    try:
        actor.load_state_dict(saved["actor"] if "actor" in saved else saved["agent"]["actor"])
    except (KeyError, TypeError, RuntimeError) as error:
        raise ValueError(
            f"{path}: its actor is not the one its config describes, or missing ({error})"
        ) from None
    actor.requires_grad_(False)
    return TrainedAgent(actor, config, scenario, saved["scheme"], int(saved["episodes"]))


class GreedyEpisode(NamedTuple):
    """The greedy policy's episode: its plan, the episode's figures and the scenario it ran on."""

    plan: Plan
    evaluation: Evaluation  # equal to `evaluate(scenario, plan, scheme)`
    scenario: Scenario
    terminated: bool  # False where the episode was truncated at max_slots
    steps: int  # environment steps played


def greedy_episode(
    agent, scenario: Scenario | None = None, scheme: str | None = None, *, users_xy_m=None
) -> GreedyEpisode:
    """Run one episode with the actor's own actions, no noise, and hand it over as a plan.

    Parameters
    ----------
    agent : TrainedAgent, DDPGAgent, str or Path
        A trained agent, an agent in training, or a file or run directory for `load_agent`.
    scenario : Scenario, optional
        The system to fly in; the one the agent was trained on by default (needed for a
        `DDPGAgent`). Its K must be the agent's.
    scheme : {"noma", "tdma"}, optional
        The agent's training scheme by default (needed for a `DDPGAgent`).
    users_xy_m : array_like, optional
        (K, 2) user positions of this episode [m]; the scenario's layout by default.
    """
    if isinstance(agent, (str, Path)):
        agent = load_agent(agent)
    if isinstance(agent, TrainedAgent):
        scenario = agent.scenario if scenario is None else scenario
        scheme = agent.scheme if scheme is None else scheme
    elif scenario is None or scheme is None:
        raise ValueError("greedy_episode of an agent in training needs its scenario and scheme")
    check_policy_fits(agent, scenario)
    env = environment_of(agent.config, scenario, scheme)
    options = None if users_xy_m is None else {"users_xy_m": users_xy_m}
    observation, _ = env.reset(options=options)
    steps = 0
    while True:
        observation, _, terminated, truncated, _ = env.step(agent.greedy_action(observation))
        steps += 1
        if terminated or truncated:
            break
    return GreedyEpisode(
        env.export_plan(), env.episode_evaluation(), env.episode_scenario, terminated, steps
    )


def check_policy_fits(agent, scenario: Scenario) -> None:
    """ValueError naming both where `agent` cannot act in `scenario`: another number of users
    than it was trained for, or an actor whose input is not its observation's."""
    observation = agent.config.observation
    slices_kind = OBSERVATIONS[observation]
    inputs = agent.actor.input_size
    try:
        trained_k = slices_kind.num_users(inputs)
    except ValueError:
        raise ValueError(
            f"the actor takes {inputs} inputs, which no number of users gives for the "
            f"{observation!r} observation it was configured with"
        ) from None
    if trained_k != scenario.num_users:
        raise ValueError(
            f"the agent was trained for K = {trained_k} users with the {observation!r} "
            f"observation ({inputs} inputs); the scenario has K = {scenario.num_users}, whose "
            f"{observation!r} observation has {observation_size(scenario.num_users, observation)}"
            " entries"
        )


def greedy_plan(
    agent, scenario: Scenario | None = None, scheme: str | None = None, *, users_xy_m=None
) -> Plan:
    """The greedy policy's episode as a plan (see `greedy_episode`); judge it with `evaluate`."""
    return greedy_episode(agent, scenario, scheme, users_xy_m=users_xy_m).plan
