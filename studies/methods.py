"""Every method a study can run, behind one signature, and the cell function that runs them.

A method takes a scenario, a scheme, a seed and its settings and returns a `MethodRun`: the plan
it hands over and how long it took. `run_cell` judges that plan with `model.evaluate` like every
other method's, so the rows of a study differ only in the method.

`solve_time_s` is the time a method needs before its first decision (an optimiser's solve, an
agent's training); `decision_time_us` is the time per slot decision when the plan is executed
online (a policy's forward pass), and empty (NaN) for methods that hand over a precomputed plan.

A method that finds no plan at all (`NoFeasiblePlanError`, e.g. SCA/BCD without a feasible
start) is a result, not a crash of the study: its row has ``feasible = False``, empty metrics,
no plan file and the method's reason in ``no_plan``, which is empty for every other row.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import math
import statistics
import tempfile
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from model.evaluate import VIOLATION_KINDS, Evaluation, evaluate
from model.plan import Plan
from model.scenario import Scenario
from model.scenario_file import scenario_from_mapping
from solvers.baselines import NoFeasiblePlanError
from studies.grid import Cell, CellResult

# Where `ddpg-shipped` finds its policies: the repository's runs/ folder.
SHIPPED_RUNS = Path(__file__).resolve().parent.parent / "runs"

__all__ = [
    "METHODS",
    "MethodRun",
    "evaluation_row",
    "optional_methods_missing",
    "require_methods",
    "run_cell",
    "schemes_of",
]


@dataclass
class MethodRun:
    """What a method hands over."""

    plan: Plan
    solve_time_s: float
    decision_time_us: float = math.nan
    files: dict[str, str] = field(default_factory=dict)  # e.g. a training log as CSV text


# Methods whose plan sends nothing: one cell with scheme "none" instead of NOMA and TDMA.
SCHEMELESS = frozenset({"local"})


def schemes_of(method: str) -> tuple[str, ...]:
    """The schemes a study runs `method` in."""
    return ("none",) if method in SCHEMELESS else ("noma", "tdma")


MethodFunction = Callable[[Scenario, str, int, dict], MethodRun]


def _local(scenario: Scenario, scheme: str, seed: int, settings: dict) -> MethodRun:
    from solvers.baselines import local_plan

    start = time.perf_counter()
    plan = local_plan(scenario)
    return MethodRun(plan, time.perf_counter() - start)


def _heuristic(name: str) -> MethodFunction:
    """One of the feasible heuristics of `solvers.baselines` (`fly_and_serve_plan`, ...)."""

    def run(scenario: Scenario, scheme: str, seed: int, settings: dict) -> MethodRun:
        import solvers.baselines

        start = time.perf_counter()
        plan = getattr(solvers.baselines, name)(scenario, scheme)
        return MethodRun(plan, time.perf_counter() - start)

    return run


def _sca(scenario: Scenario, scheme: str, seed: int, settings: dict) -> MethodRun:
    """SCA/BCD from its heuristic start; the per-iteration history comes along as a file.

    `solve_time_s` is the whole call, including the one-off DPP compilation the first solve in a
    process pays (later cells of the same worker reuse the compiled problems).
    """
    from solvers.sca import SCASettings, optimize

    result = optimize(scenario, scheme, SCASettings(seed=seed, **settings))
    history = io.StringIO()
    result.history_frame().to_csv(history, index=False)
    return MethodRun(result.plan, result.timings.total_s, files={"history.csv": history.getvalue()})


@contextlib.contextmanager
def _one_torch_thread():
    """Learning methods compute on one thread wherever they run, so that a cell's numbers do
    not depend on whether it ran in this process or in a worker."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def _decision_time_us(act, observation, repeat: int = 200) -> float:
    """Median time of one greedy decision (a forward pass of the policy). [us]"""
    seconds = []
    for _ in range(repeat):
        tick = time.perf_counter()
        act(observation)
        seconds.append(time.perf_counter() - tick)
    return 1e6 * statistics.median(seconds)


def _ddpg(scenario: Scenario, scheme: str, seed: int, settings: dict) -> MethodRun:
    """The paper's DDPG-based TDRA agent, trained in the cell; its training log comes along."""
    from drl.ddpg import DDPGConfig, greedy_episode, train

    config = DDPGConfig(seed=seed, **settings)
    with _one_torch_thread(), tempfile.TemporaryDirectory(prefix="uavmec-ddpg-") as run_dir:
        start = time.perf_counter()
        run = train(scenario, scheme, config, run_dir, progress=False)
        training_s = time.perf_counter() - start
        episode = greedy_episode(run.agent, scenario, scheme)
        first = np.zeros(run.agent.actor.input_size, dtype=np.float32)
        decision_us = _decision_time_us(run.agent.greedy_action, first)
        log = run.log_path.read_text()
    return MethodRun(episode.plan, training_s, decision_us, files={"train_log.csv": log})


def _ddpg_shipped(scenario: Scenario, scheme: str, seed: int, settings: dict) -> MethodRun:
    """A DDPG policy shipped in the repository, trained with the paper's budget by
    ``runs/train_paper_budget.sh`` on the paper's scenario; its training time is the one its
    log recorded. It runs only on the scenario it was trained on."""
    from drl.ddpg import greedy_episode, load_agent

    run_dir = Path(settings.get("runs_dir", SHIPPED_RUNS)) / f"ddpg-{scheme}-seed{seed}"
    with _one_torch_thread():
        agent = load_agent(run_dir)
        if agent.scenario != scenario:
            raise ValueError(
                f"{run_dir} was trained on another scenario than this cell's; ddpg-shipped runs "
                "only on the paper's layout of the default scenario (use ddpg to train)"
            )
        episode = greedy_episode(agent, scenario, scheme)
        first = np.zeros(agent.actor.input_size, dtype=np.float32)
        decision_us = _decision_time_us(agent.greedy_action, first)
    log = (run_dir / "log.csv").read_text()
    training_s = float(pd.read_csv(io.StringIO(log))["wall_time_s"].iloc[-1])
    return MethodRun(episode.plan, training_s, decision_us, files={"train_log.csv": log})


# The paper's networks (Section IV-A) for the peers, so that only the algorithm differs.
PAPER_HIDDEN_LAYERS = [64, 128, 256, 256, 128, 64]


def _stable_baselines_peer(algorithm: str) -> MethodFunction:
    """A stable-baselines3 peer (TD3 or SAC) trained on uavmec's environment.

    Shared with the DDPG agent: the environment, the networks, the replay buffer size, the batch,
    the discount and the number of environment steps; the algorithm's own settings (learning
    rate, target smoothing, policy delay, entropy tuning) are stable-baselines3's defaults. The
    plan is the trained policy's deterministic episode.
    """

    def run(scenario: Scenario, scheme: str, seed: int, settings: dict) -> MethodRun:
        import stable_baselines3

        from drl.env import UavMecEnv

        env = UavMecEnv(scenario, scheme, max_slots=settings.get("max_slots", 400))
        with _one_torch_thread():
            agent = getattr(stable_baselines3, algorithm)(
                "MlpPolicy",
                env,
                buffer_size=10_000,
                batch_size=128,
                gamma=0.99,
                learning_starts=settings.get("learning_starts", 128),
                policy_kwargs={"net_arch": PAPER_HIDDEN_LAYERS},
                seed=seed,
                device="cpu",
                verbose=0,
            )
            start = time.perf_counter()
            agent.learn(total_timesteps=settings["timesteps"])
            training_s = time.perf_counter() - start
            observation, _ = env.reset(seed=seed)
            finished = False
            while not finished:
                action, _ = agent.predict(observation, deterministic=True)
                observation, _, terminated, truncated, _ = env.step(action)
                finished = terminated or truncated
            plan = env.export_plan()
            decision_us = _decision_time_us(
                lambda o: agent.predict(o, deterministic=True), observation
            )
        return MethodRun(plan, training_s, decision_us)

    return run


METHODS: dict[str, MethodFunction] = {
    "local": _local,
    "fly-and-serve": _heuristic("fly_and_serve_plan"),
    "shared-hover": _heuristic("shared_hover_plan"),
    "sca": _sca,
    "ddpg": _ddpg,
    "ddpg-shipped": _ddpg_shipped,
    "td3": _stable_baselines_peer("TD3"),
    "sac": _stable_baselines_peer("SAC"),
}


# Peers that need an optional extra; a study skips them, with a line saying so, when it is absent.
OPTIONAL_DEPENDENCIES = {"td3": "stable_baselines3", "sac": "stable_baselines3"}


def require_methods(methods) -> None:
    """ValueError naming every method asked for whose optional dependency is missing."""
    missing = optional_methods_missing(methods)
    if missing:
        raise ValueError("; ".join(f"method {m} cannot run: {why}" for m, why in missing.items()))


def optional_methods_missing(methods) -> dict[str, str]:
    """The methods among `methods` that cannot run here, with the reason."""
    missing = {}
    for method in methods:
        module = OPTIONAL_DEPENDENCIES.get(method)
        if module is not None and importlib.util.find_spec(module) is None:
            missing[method] = f"{module} is not installed (pip install 'uavmec[peers]')"
    return missing


def evaluation_row(evaluation: Evaluation) -> dict:
    """The columns every study reports for an evaluated plan."""
    row = {
        "cost": evaluation.cost,
        "energy_J": evaluation.energy_j,
        "delay_s": evaluation.delay_s,
        "unfinished_bits": evaluation.unfinished_bits,
        "uav_energy_J": evaluation.uav_energy_j,
    }
    for kind in VIOLATION_KINDS:
        row[f"violations_{kind}"] = evaluation.violations[kind].slots
    row["feasible"] = evaluation.feasible
    row["num_slots"] = evaluation.num_slots
    return row


def _no_plan_row(reason: str, solve_time_s: float) -> dict:
    """The columns of `evaluation_row` for a method that handed over no plan."""
    row = {name: math.nan for name in ("cost", "energy_J", "delay_s", "unfinished_bits")}
    row["uav_energy_J"] = math.nan
    for kind in VIOLATION_KINDS:
        row[f"violations_{kind}"] = math.nan
    row.update(feasible=False, num_slots=math.nan)
    row.update(solve_time_s=solve_time_s, decision_time_us=math.nan, no_plan=reason)
    return row


def run_cell(cell: Cell, config: dict, scenario_toml: str) -> CellResult:
    """Run one cell: build its scenario, run its method, judge the plan with `evaluate`."""
    base = scenario_from_mapping(tomllib.loads(scenario_toml), "study scenario")
    scenario = cell.scenario(base)
    try:
        method = METHODS[cell.method]
    except KeyError:
        raise ValueError(
            f"method {cell.method!r} is not known; allowed: {', '.join(METHODS)}"
        ) from None
    settings = config.get("methods", {}).get(cell.method, {})
    row = cell.describe()
    start = time.perf_counter()
    try:
        run = method(scenario, cell.scheme, cell.seed, settings)
    except NoFeasiblePlanError as error:
        row.update(_no_plan_row(str(error), time.perf_counter() - start))
        return CellResult(row=row, files={})
    evaluation = evaluate(scenario, run.plan, cell.judged_scheme)
    row.update(evaluation_row(evaluation))
    row["solve_time_s"] = run.solve_time_s
    row["decision_time_us"] = run.decision_time_us
    row["no_plan"] = ""
    buffer = io.StringIO()
    run.plan.to_frame().to_csv(buffer, index=False)
    return CellResult(row=row, files={"plan.csv": buffer.getvalue(), **run.files})
