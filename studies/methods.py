"""Every method a study can run: one `MethodSpec` each, in one registry, and the cell function.

A method takes a scenario, a scheme, a seed and its settings and returns a `MethodRun`: the plan
it hands over and how long it took. `run_cell` judges that plan with `model.evaluate` like every
other method's, so the rows of a study differ only in the method.

Everything a study, a preset or the CLI knows about a method is its `MethodSpec` (how it runs,
its schemes, whether its plan depends on the seed, the layouts it can run on, its optional
dependency, its settings per preset); the compare's grid, `studies.presets.method_settings`,
`require_methods` and the CLI's ``--methods`` are built from `METHODS`, the registry. A researcher
adds a method from their own code with `register_method` (see docs/studies.md, "Adding a method").

`solve_time_s` is the time a method needs for a plan on the cell's layout (an optimiser's solve,
an agent's training on that layout, the general policy's decisions over the whole mission);
`training_time_s` is one-off training that serves every layout (the general policy's), paid
before any cell and not again, and empty (NaN) for every other method; `decision_time_us` is the
time per slot decision when the plan is executed online (a policy's forward pass), and empty
(NaN) for methods that hand over a precomputed plan.

A method that finds no plan at all (`NoFeasiblePlanError`, e.g. SCA/BCD without a feasible
start) is a result, not a crash of the study: its row has ``feasible = False``, empty metrics,
no plan file and the method's reason in ``no_plan``, which is empty for every other row.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import json
import math
import re
import statistics
import tempfile
import time
import tomllib
import types
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from model.evaluate import TABLE_COLUMNS, evaluate
from model.plan import Plan
from model.scenario import Scenario
from model.scenario_file import scenario_from_mapping
from model.transition import SCHEMES
from solvers.baselines import NoFeasiblePlanError
from studies.grid import Cell, CellResult

# Where `ddpg-shipped` finds its policies: the repository's runs/ folder.
SHIPPED_RUNS = Path(__file__).resolve().parent.parent / "runs"

# The sizes of a study: a smoke run, what fits a 2-core machine, the paper's budgets.
PRESET_NAMES = ("quick", "default", "paper")

# The scheme of a method whose plan sends nothing: one cell instead of one per scheme.
NO_SCHEME = "none"

__all__ = [
    "METHODS",
    "NO_SCHEME",
    "PRESET_NAMES",
    "MethodRun",
    "MethodSpec",
    "method_names",
    "method_spec",
    "optional_methods_missing",
    "register_method",
    "require_methods",
    "run_cell",
    "schemes_of",
    "unregister_method",
]


@dataclass
class MethodRun:
    """What a method hands over."""

    plan: Plan
    solve_time_s: float
    decision_time_us: float = math.nan
    files: dict[str, str] = field(default_factory=dict)  # e.g. a training log as CSV text
    training_time_s: float = math.nan  # one-off training behind a policy for any layout


MethodFunction = Callable[[Scenario, str, int, dict], MethodRun]

_NAME = re.compile(r"[a-z0-9][a-z0-9.+-]*")


@dataclass(frozen=True, kw_only=True)
class MethodSpec:
    """Everything the studies and the CLI know about one method."""

    name: str
    """Its name in `--methods`, the tables and the cells' keys: lower-case letters, digits,
    ``-``, ``.`` and ``+``."""
    run: MethodFunction
    """``run(scenario, scheme, seed, settings) -> MethodRun``. Worker processes find it by its
    module and name, so it is a module-level function (or one a module-level call built)."""
    settings: Mapping[str, Mapping] = field(
        default_factory=lambda: {preset: {} for preset in PRESET_NAMES}
    )
    """Its settings at each preset (a mapping per name of `PRESET_NAMES`, JSON values), passed to
    `run` and written to the study's config.json; what a preset leaves out is the method's own
    default. By default, none at any preset."""
    schemes: tuple[str, ...] = SCHEMES
    """The schemes a study runs it in; ``(NO_SCHEME,)`` for a plan that sends nothing (one cell,
    judged in any scheme)."""
    seeded: bool = True
    """Whether its plan depends on the seed; a seedless method runs with the study's first seed
    only."""
    fixed_seeds: tuple[int, ...] | None = None
    """Seeds it always runs with, whatever the study's (a shipped policy per training seed)."""
    paper_layout_only: bool = False
    """It runs on the scenario's own layout only, not on the compare's random layouts."""
    dependency: str | None = None
    """An optional module it imports; without it a study skips or refuses the method."""
    extra: str | None = None
    """The package extra that installs `dependency` (``pip install 'uavmec[<extra>]'``)."""
    in_compare: bool = True
    """Part of `uavmec study compare`'s default methods (of its group)."""
    trains_in_cell: bool = False
    """It learns from scratch inside each cell, at the preset's budget (DDPG, the peers): the
    compare's ``from-scratch`` group, apart from the main table's methods, which plan a new
    layout without training on it (`studies.compare.COMPARE_GROUPS`)."""

    def __post_init__(self) -> None:
        where = f"MethodSpec {self.name!r}"
        if not isinstance(self.name, str) or _NAME.fullmatch(self.name) is None:
            raise ValueError(
                f"{where}: name must be lower-case letters, digits, '-', '.' or '+', starting "
                "with a letter or digit"
            )
        if not callable(self.run):
            raise TypeError(f"{where}: run = {self.run!r} is not callable")
        if not isinstance(self.settings, Mapping) or set(self.settings) != set(PRESET_NAMES):
            given = sorted(self.settings) if isinstance(self.settings, Mapping) else self.settings
            raise ValueError(
                f"{where}: settings must map each preset {', '.join(PRESET_NAMES)} to the "
                f"method's settings; given: {given!r}"
            )
        settings = {}
        for preset in PRESET_NAMES:
            values = self.settings[preset]
            if not isinstance(values, Mapping) or not all(isinstance(k, str) for k in values):
                raise ValueError(f"{where}: settings[{preset!r}] must be a mapping of names")
            try:
                settings[preset] = json.loads(json.dumps(dict(values)))  # a plain, private copy
            except (TypeError, ValueError) as error:
                raise ValueError(
                    f"{where}: settings[{preset!r}] must be JSON values: {error}"
                ) from None
        object.__setattr__(self, "settings", types.MappingProxyType(settings))
        schemes = tuple(self.schemes)
        if schemes != (NO_SCHEME,) and (
            not schemes or len(set(schemes)) < len(schemes) or not set(schemes) <= set(SCHEMES)
        ):
            raise ValueError(
                f"{where}: schemes = {self.schemes!r}; allowed: distinct schemes of "
                f"{', '.join(SCHEMES)}, or ({NO_SCHEME!r},) for a plan that sends nothing"
            )
        object.__setattr__(self, "schemes", schemes)
        if self.fixed_seeds is not None:
            seeds = tuple(self.fixed_seeds)
            if not seeds or not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
                raise ValueError(f"{where}: fixed_seeds must be None or a non-empty tuple of ints")
            object.__setattr__(self, "fixed_seeds", seeds)
        for flag in ("seeded", "paper_layout_only", "in_compare", "trains_in_cell"):
            if not isinstance(getattr(self, flag), bool):
                raise TypeError(f"{where}: {flag} = {getattr(self, flag)!r} must be a bool")
        if self.dependency is not None and not isinstance(self.dependency, str):
            raise TypeError(f"{where}: dependency must be a module name or None")
        if self.extra is not None and self.dependency is None:
            raise ValueError(f"{where}: extra = {self.extra!r} names no dependency to install")

    @property
    def schemeless(self) -> bool:
        """Its plan sends nothing: it runs once, not per scheme."""
        return self.schemes == (NO_SCHEME,)

    def missing_dependency(self) -> str | None:
        """Why it cannot run here (its dependency is not installed), or None."""
        if self.dependency is None or importlib.util.find_spec(self.dependency) is not None:
            return None
        install = f" (pip install 'uavmec[{self.extra}]')" if self.extra else ""
        return f"{self.dependency} is not installed{install}"


# --- the registry -----------------------------------------------------------------------------
_REGISTRY: dict[str, MethodSpec] = {}

METHODS: Mapping[str, MethodSpec] = types.MappingProxyType(_REGISTRY)
"""Every method a study can run, by name, in the order registered: a read-only live view."""


def register_method(spec: MethodSpec) -> MethodSpec:
    """Add a method to the studies, the presets and the CLI's ``--methods``; returns `spec`.

    A method registered at run time is known in this process: a study with ``workers=1`` runs
    it here; worker processes (``workers > 1``) and Ray know it only if their import of your
    module registers it too (register at the top level of an importable module, not under
    ``if __name__ == "__main__"``).

    Raises
    ------
    TypeError
        If `spec` is not a `MethodSpec`.
    ValueError
        If a method of that name is registered already.
    """
    if not isinstance(spec, MethodSpec):
        raise TypeError(f"register_method takes a MethodSpec, not {type(spec).__name__}")
    if spec.name in _REGISTRY:
        raise ValueError(
            f"method {spec.name!r} is registered already; choose another name or call "
            f"unregister_method({spec.name!r}) first"
        )
    _REGISTRY[spec.name] = spec
    return spec


def unregister_method(name: str) -> MethodSpec:
    """Remove a method from the registry and return its spec (ValueError if it is not known)."""
    spec = method_spec(name)
    del _REGISTRY[name]
    return spec


def method_names() -> tuple[str, ...]:
    """Every registered method, in the order registered."""
    return tuple(_REGISTRY)


def method_spec(name: str) -> MethodSpec:
    """The spec of a registered method, or a ValueError naming those allowed."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f"method {name!r} is not known; allowed: {', '.join(_REGISTRY)}") from None


def schemes_of(method: str) -> tuple[str, ...]:
    """The schemes a study runs `method` in."""
    return method_spec(method).schemes


def require_methods(methods) -> None:
    """ValueError naming every method asked for whose optional dependency is missing."""
    missing = optional_methods_missing(methods)
    if missing:
        raise ValueError("; ".join(f"method {m} cannot run: {why}" for m, why in missing.items()))


def optional_methods_missing(methods) -> dict[str, str]:
    """The methods among `methods` that cannot run here, with the reason (unknown names are
    left to `studies.presets.method_settings` to refuse)."""
    missing = {}
    for method in methods:
        spec = _REGISTRY.get(method)
        reason = None if spec is None else spec.missing_dependency()
        if reason is not None:
            missing[method] = reason
    return missing


def _per_preset(quick: dict, default: dict, paper: dict) -> dict[str, dict]:
    return {"quick": quick, "default": default, "paper": paper}


# --- the methods ------------------------------------------------------------------------------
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
        try:
            plan = getattr(solvers.baselines, name)(scenario, scheme)
        except solvers.baselines.InfeasiblePlanError as error:
            # The plan it built, infeasible: the row reports how far the heuristic got (its
            # violations and data left, feasible = False), as for any method's infeasible plan;
            # a heuristic that built none raises NoFeasiblePlanError, a no-plan row.
            plan = error.plan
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


def _trained_ddpg(scenario: Scenario, scheme: str, config):
    """Train DDPG in a temporary run directory: its greedy episode, the training seconds, the
    decision time and the training log.

    Under the safety layer the episode is that of the best policy (`drl.load_agent(best=True)`:
    the cheapest greedy plan among the run's checkpoints), as SCA/BCD keeps its best iterate and
    the stable-baselines3 peers their cheapest evaluated plan (`_CheapestPlan`); the paper's
    unshielded agent keeps its last policy, as the paper has it.
    """
    from drl import greedy_episode, load_agent, train

    with _one_torch_thread(), tempfile.TemporaryDirectory(prefix="uavmec-ddpg-") as run_dir:
        start = time.perf_counter()
        run = train(scenario, scheme, config, run_dir, progress=False)
        training_s = time.perf_counter() - start
        agent = run.agent
        if config.shield == "safe" and run.best_policy_path.exists():
            agent = load_agent(run.best_policy_path)
        episode = greedy_episode(agent, scenario, scheme)
        first = np.zeros(agent.actor.input_size, dtype=np.float32)
        decision_us = _decision_time_us(agent.greedy_action, first)
        log = run.log_path.read_text()
    return episode, training_s, decision_us, log


def _ddpg(shield: str) -> MethodFunction:
    """The DDPG-based TDRA agent trained in the cell, with the safety layer ("safe") or as the
    paper has it ("none"); its training log comes along."""

    def run(scenario: Scenario, scheme: str, seed: int, settings: dict) -> MethodRun:
        from drl import DDPGConfig

        config = DDPGConfig(seed=seed, shield=shield, **settings)
        episode, training_s, decision_us, log = _trained_ddpg(scenario, scheme, config)
        return MethodRun(episode.plan, training_s, decision_us, files={"train_log.csv": log})

    return run


# The settings of `ddpg+sca` that go to SCA/BCD; the others go to DDPG.
_POLISH_SETTINGS = frozenset({"max_iter"})


def _split_polish(settings: dict) -> tuple[dict, dict]:
    """A polished method's settings as (the learner's, SCA/BCD's: `_POLISH_SETTINGS`)."""
    learner = {k: v for k, v in settings.items() if k not in _POLISH_SETTINGS}
    polish = {k: v for k, v in settings.items() if k in _POLISH_SETTINGS}
    return learner, polish


def _polish(scenario: Scenario, scheme: str, seed: int, plan, polish: dict):
    """SCA/BCD from a learner's (feasible) plan: its result and its history as CSV text."""
    from solvers.sca import SCASettings, optimize

    result = optimize(scenario, scheme, SCASettings(seed=seed, **polish), start=plan)
    history = io.StringIO()
    result.history_frame().to_csv(history, index=False)
    return result, history.getvalue()


def _ddpg_then_sca(scenario: Scenario, scheme: str, seed: int, settings: dict) -> MethodRun:
    """Shielded DDPG trained in the cell, its greedy plan (feasible by the safety layer)
    polished by SCA/BCD (`optimize(start=...)`). Its solve time is training plus polish."""
    from drl import DDPGConfig

    learner, polish = _split_polish(settings)
    config = DDPGConfig(seed=seed, **learner)
    episode, training_s, decision_us, log = _trained_ddpg(scenario, scheme, config)
    result, history = _polish(scenario, scheme, seed, episode.plan, polish)
    return MethodRun(
        result.plan,
        training_s + result.timings.total_s,
        decision_us,
        files={"train_log.csv": log, "history.csv": history},
    )


def _ddpg_shipped(runs_subdir: str) -> MethodFunction:
    """A DDPG policy shipped in the repository under ``runs/<runs_subdir>``, trained with the
    paper's budget on the paper's scenario by ``runs/train_paper_budget.sh``; its training time
    is the one its log recorded. It runs only on the scenario it was trained on, in the
    environment it was trained in (the policy's config says whether shielded)."""

    def run(scenario: Scenario, scheme: str, seed: int, settings: dict) -> MethodRun:
        from drl import BEST_POLICY_FILE, greedy_episode, load_agent

        root = Path(settings.get("runs_dir", SHIPPED_RUNS)) / runs_subdir
        run_dir = root / f"ddpg-{scheme}-seed{seed}"
        retrain = f"runs/train_paper_budget.sh {scheme}" + (
            " none" if runs_subdir == "paper-agent" else ""
        )
        if not (run_dir / "policy.pt").exists():
            raise NoPlanError(f"{run_dir} holds no trained policy; {retrain} trains it")
        with _one_torch_thread():
            agent = load_agent(run_dir)
            if agent.episodes < agent.config.episodes:
                raise NoPlanError(
                    f"{run_dir} is trained for {agent.episodes} of its {agent.config.episodes} "
                    f"episodes; {retrain} resumes it"
                )
            if agent.scenario != scenario:
                raise ValueError(
                    f"{run_dir} was trained on another scenario than this cell's; shipped "
                    "policies run only on the paper's layout of the default scenario (use ddpg "
                    "to train)"
                )
            if agent.config.shield == "safe" and (run_dir / BEST_POLICY_FILE).exists():
                agent = load_agent(run_dir, best=True)  # as `ddpg` picks its policy
            episode = greedy_episode(agent, scenario, scheme)
            first = np.zeros(agent.actor.input_size, dtype=np.float32)
            decision_us = _decision_time_us(agent.greedy_action, first)
        log = (run_dir / "log.csv").read_text()
        training_s = float(pd.read_csv(io.StringIO(log))["wall_time_s"].iloc[-1])
        return MethodRun(episode.plan, training_s, decision_us, files={"train_log.csv": log})

    return run


def _general_policy(scheme: str, settings: dict):
    """The shipped general policy of `scheme` (``runs/general/<scheme>``: its best policy) and
    the one-off training time its log recorded."""
    from drl import BEST_POLICY_FILE, POLICY_FILE, load_agent

    run_dir = Path(settings.get("runs_dir", SHIPPED_RUNS / "general")) / scheme
    path = run_dir / BEST_POLICY_FILE
    if not path.exists():
        path = run_dir / POLICY_FILE
    if not path.exists():
        raise NoPlanError(
            f"{run_dir} holds no general policy; runs/general/train.sh {scheme} trains it"
        )
    agent = load_agent(path)
    if agent.config.observation != "general":
        raise ValueError(
            f"{path} is not a general policy (it observes {agent.config.observation!r})"
        )
    training_s = math.nan
    log = run_dir / "log.csv"
    if log.exists():
        training_s = float(pd.read_csv(log)["wall_time_s"].iloc[-1])
    return agent, training_s


def _general_plan(scenario: Scenario, scheme: str, settings: dict):
    """The general policy's greedy plan on the cell's layout: (plan, seconds, decision us,
    training s). No training in the cell: its time to a plan is its decisions."""
    from drl import greedy_episode
    from drl.runs import check_policy_fits

    with _one_torch_thread():
        agent, training_s = _general_policy(scheme, settings)
        try:
            check_policy_fits(agent, scenario)
        except ValueError as error:
            raise NoPlanError(str(error)) from None
        start = time.perf_counter()
        episode = greedy_episode(agent, scenario, scheme)
        plan_s = time.perf_counter() - start
        first = np.zeros(agent.actor.input_size, dtype=np.float32)
        decision_us = _decision_time_us(agent.greedy_action, first)
    return episode.plan, plan_s, decision_us, training_s


def _general(scenario: Scenario, scheme: str, seed: int, settings: dict) -> MethodRun:
    """The shipped general policy, zero-shot on the cell's layout."""
    plan, plan_s, decision_us, training_s = _general_plan(scenario, scheme, settings)
    return MethodRun(plan, plan_s, decision_us, training_time_s=training_s)


def _general_then_sca(scenario: Scenario, scheme: str, seed: int, settings: dict) -> MethodRun:
    """The general policy's plan (feasible by the safety layer) polished by SCA/BCD with a
    budget of `max_iter` rounds; its time to a plan is both."""
    learner, polish = _split_polish(settings)
    plan, plan_s, decision_us, training_s = _general_plan(scenario, scheme, learner)
    result, history = _polish(scenario, scheme, seed, plan, polish)
    return MethodRun(
        result.plan,
        plan_s + result.timings.total_s,
        decision_us,
        files={"history.csv": history},
        training_time_s=training_s,
    )


# --- stable-baselines3 peers ------------------------------------------------------------------
# Shared with the DDPG agent so that only the algorithm differs: the environment, the networks
# (DDPGConfig.hidden_sizes, Section IV-A), the discount and the number of environment steps; the
# off-policy peers also share its replay buffer, batch and warm-up. The rest of each algorithm's
# settings are stable-baselines3's defaults. Every name these return may be set per preset.


def _off_policy_arguments(ddpg) -> dict:
    """TD3, SAC: DDPG's replay buffer, mini-batch, discount, warm-up and networks."""
    return {
        "buffer_size": ddpg.buffer_size,
        "batch_size": ddpg.batch_size,
        "gamma": ddpg.gamma,
        "learning_starts": ddpg.learning_starts,
        "policy_kwargs": {"net_arch": list(ddpg.hidden_sizes)},
    }


def _on_policy_arguments(ddpg) -> dict:
    """PPO: DDPG's discount and networks (ReLU, for the policy and the value function), and a
    rollout of 1000 steps (about five early episodes) cut into 10 mini-batches of 100, so that
    the default preset's 6000 steps make 6 updates and the paper's 200 000 make 200."""
    import torch

    hidden = list(ddpg.hidden_sizes)
    return {
        "n_steps": 1000,
        "batch_size": 100,
        "gamma": ddpg.gamma,
        "policy_kwargs": {"net_arch": {"pi": hidden, "vf": hidden}, "activation_fn": torch.nn.ReLU},
    }


def _deterministic_episode(agent, env, seed: int):
    """The policy's deterministic episode in `env`: its exported plan and its evaluation."""
    observation, _ = env.reset(seed=seed)
    finished = False
    while not finished:
        action, _ = agent.predict(observation, deterministic=True)
        observation, _, terminated, truncated, _ = env.step(action)
        finished = terminated or truncated
    return env.export_plan(), env.episode_evaluation(), observation


def _cheapest_plan_callback(env, seed: int, every_episodes: int):
    """A stable-baselines3 callback that, every `every_episodes` training episodes, plays the
    policy's deterministic episode in `env` (not the training environment) and keeps the
    cheapest feasible plan: the model selection DDPG's checkpoints make (`best_policy.pt`)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class CheapestPlan(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.episodes = 0
            self.best = None  # (cost, plan)

        def consider(self) -> None:
            plan, evaluation, _ = _deterministic_episode(self.model, env, seed)
            if evaluation.feasible and (self.best is None or evaluation.cost < self.best[0]):
                self.best = (evaluation.cost, plan)

        def _on_step(self) -> bool:
            for done in self.locals["dones"]:
                self.episodes += int(done)
                if done and self.episodes % every_episodes == 0:
                    self.consider()
            return True

    return CheapestPlan()


def _stable_baselines_peer(algorithm: str, arguments: Callable[[object], dict]) -> MethodFunction:
    """A stable-baselines3 algorithm trained on uavmec's environment for ``timesteps`` steps.

    `arguments` gives the algorithm's keyword arguments from DDPG's configuration; the settings
    are ``timesteps``, optionally ``max_slots`` (the environment's time limit),
    ``tensorboard_log`` (a directory for stable-baselines3's own TensorBoard curves, one
    ``ALGORITHM_N`` folder per run; needs the ``tensorboard`` extra) and any name of
    `arguments`. The plan is the cheapest feasible one among the policy's deterministic episodes
    every `DDPGConfig.checkpoint_every` training episodes and at the end (DDPG's rule).
    """

    def run(scenario: Scenario, scheme: str, seed: int, settings: dict) -> MethodRun:
        import stable_baselines3

        from drl import DDPGConfig
        from drl.runs import environment_of

        settings = dict(settings)
        timesteps = settings.pop("timesteps", None)
        if timesteps is None:
            raise ValueError(f"{algorithm}: the settings need timesteps (environment steps)")
        limit = {"max_slots": settings.pop("max_slots")} if "max_slots" in settings else {}
        tensorboard_log = settings.pop("tensorboard_log", None)
        chosen = arguments(DDPGConfig())
        unknown = sorted(set(settings) - set(chosen))
        if unknown:
            allowed = ", ".join(["timesteps", "max_slots", "tensorboard_log", *chosen])
            raise ValueError(
                f"{algorithm}: unknown setting(s) {', '.join(unknown)}; allowed: {allowed}"
            )
        chosen.update(settings)
        rollout = chosen.get("n_steps")
        if rollout is not None and timesteps % rollout:
            raise ValueError(
                f"{algorithm}: timesteps = {timesteps} is not a multiple of n_steps = {rollout}; "
                "the last rollout would run past the step budget"
            )
        # DDPG's environment (the layer and its reward shaping), with the peer's time limit.
        ddpg = DDPGConfig(**limit)
        env = environment_of(ddpg, scenario, scheme)
        judge = environment_of(ddpg, scenario, scheme)
        cheapest = _cheapest_plan_callback(judge, seed, DDPGConfig().checkpoint_every)
        with _one_torch_thread():
            agent = getattr(stable_baselines3, algorithm)(
                "MlpPolicy",
                env,
                **chosen,
                seed=seed,
                device="cpu",
                verbose=0,
                tensorboard_log=None if tensorboard_log is None else str(tensorboard_log),
            )
            start = time.perf_counter()
            agent.learn(total_timesteps=timesteps, callback=cheapest)
            cheapest.consider()  # the final policy, as DDPG's last checkpoint
            training_s = time.perf_counter() - start
            plan, _, observation = _deterministic_episode(agent, judge, seed)
            if cheapest.best is not None:
                plan = cheapest.best[1]
            decision_us = _decision_time_us(
                lambda o: agent.predict(o, deterministic=True), observation
            )
        return MethodRun(plan, training_s, decision_us)

    return run


# --- the built-in methods, in the order the tables list them ----------------------------------
# The learners get the same number of environment steps: an episode lasts about 200 slots before
# the agent learns to finish early, so DDPG's episodes and the peers' timesteps are set at 200
# steps an episode. DDPG's other settings are DDPGConfig's; the presets set budgets only.
_PEER_STEPS = _per_preset(
    {"timesteps": 200, "max_slots": 40}, {"timesteps": 6_000}, {"timesteps": 200_000}
)

register_method(MethodSpec(name="local", run=_local, schemes=(NO_SCHEME,), seeded=False))
register_method(
    MethodSpec(name="fly-and-serve", run=_heuristic("fly_and_serve_plan"), seeded=False)
)
register_method(MethodSpec(name="shared-hover", run=_heuristic("shared_hover_plan"), seeded=False))
register_method(
    MethodSpec(
        name="sca",
        run=_sca,
        settings=_per_preset({"max_iter": 1}, {"max_iter": 8}, {"max_iter": 20}),
        seeded=False,  # its seed only shifts its window grid
    )
)
register_method(
    MethodSpec(
        name="sca-starts",  # SCA/BCD from the heuristics' start and two serial plans, cheapest kept
        run=_sca,
        settings=_per_preset(
            {"max_iter": 1, "starts": 3},
            {"max_iter": 8, "starts": 3},
            {"max_iter": 20, "starts": 3},
        ),
        seeded=False,
    )
)
_DDPG_EPISODES = _per_preset(
    {"episodes": 2, "max_slots": 40},
    {"episodes": 30},
    {"episodes": 1000},  # Table IV's M_ep
)
register_method(
    MethodSpec(name="ddpg", run=_ddpg("safe"), settings=_DDPG_EPISODES, trains_in_cell=True)
)
register_method(
    MethodSpec(
        name="ddpg-paper",
        run=_ddpg("none"),  # the paper's agent, unshielded: kept so that its result reproduces
        settings=_DDPG_EPISODES,
        in_compare=False,  # ddpg-paper-shipped shows it at the paper's budget
        trains_in_cell=True,
    )
)
register_method(
    MethodSpec(
        name="ddpg+sca",
        run=_ddpg_then_sca,
        settings=_per_preset(
            {**_DDPG_EPISODES["quick"], "max_iter": 1},
            {**_DDPG_EPISODES["default"], "max_iter": 8},
            {**_DDPG_EPISODES["paper"], "max_iter": 20},
        ),
        trains_in_cell=True,
    )
)
register_method(
    MethodSpec(
        name="ddpg-shipped",
        run=_ddpg_shipped("."),
        fixed_seeds=(0, 1, 2),  # three policies per scheme in runs/, one per training seed
        paper_layout_only=True,  # they were trained on it
    )
)
register_method(
    MethodSpec(
        name="ddpg-paper-shipped",
        run=_ddpg_shipped("paper-agent"),  # the unshielded runs, as the paper trains
        fixed_seeds=(0, 1, 2),
        paper_layout_only=True,
    )
)
register_method(MethodSpec(name="general", run=_general, seeded=False))
register_method(
    MethodSpec(
        name="general+sca",
        run=_general_then_sca,
        settings=_per_preset({"max_iter": 1}, {"max_iter": 4}, {"max_iter": 8}),
        seeded=False,
    )
)
register_method(
    MethodSpec(
        name="td3",
        run=_stable_baselines_peer("TD3", _off_policy_arguments),
        settings=_PEER_STEPS,
        dependency="stable_baselines3",
        extra="peers",
        trains_in_cell=True,
    )
)
register_method(
    MethodSpec(
        name="sac",
        run=_stable_baselines_peer("SAC", _off_policy_arguments),
        settings=_PEER_STEPS,
        dependency="stable_baselines3",
        extra="peers",
        trains_in_cell=True,
    )
)
register_method(
    MethodSpec(
        name="ppo",
        run=_stable_baselines_peer("PPO", _on_policy_arguments),
        # quick: two rollouts of 100 steps in its 200
        settings={
            **_PEER_STEPS,
            "quick": {**_PEER_STEPS["quick"], "n_steps": 100, "batch_size": 50},
        },
        dependency="stable_baselines3",
        extra="peers",
        trains_in_cell=True,
    )
)


class NoPlanError(RuntimeError):
    """A method has no plan to hand over (a shipped policy not trained yet); the message says
    why and what makes one. The study records it as a `no_plan` row, as a solver's
    `NoFeasiblePlanError`."""


def _no_plan_row(reason: str, solve_time_s: float) -> dict:
    """The columns of `Evaluation.table_row` for a method that handed over no plan."""
    row = {name: math.nan for name in TABLE_COLUMNS}
    row["feasible"] = False
    row.update(solve_time_s=solve_time_s, decision_time_us=math.nan, training_time_s=math.nan,
               no_plan=reason)  # fmt: skip
    return row


def run_cell(cell: Cell, config: dict, scenario_toml: str) -> CellResult:
    """Run one cell: build its scenario, run its method, judge the plan with `evaluate`."""
    base = scenario_from_mapping(tomllib.loads(scenario_toml), "study scenario")
    scenario = cell.scenario(base)
    spec = _REGISTRY.get(cell.method)
    if spec is None:
        raise ValueError(
            f"method {cell.method!r} is not known in this process; allowed: "
            f"{', '.join(_REGISTRY)}. A method registered at run time is known to worker "
            "processes only if importing its module registers it; or run with workers=1"
        )
    settings = config.get("methods", {}).get(cell.method, {})
    row = cell.describe()
    start = time.perf_counter()
    try:
        run = spec.run(scenario, cell.scheme, cell.seed, settings)
    except (NoFeasiblePlanError, NoPlanError) as error:
        row.update(_no_plan_row(str(error), time.perf_counter() - start))
        return CellResult(row=row, files={})
    evaluation = evaluate(scenario, run.plan, cell.judged_scheme)
    row.update(evaluation.table_row())
    row["solve_time_s"] = run.solve_time_s
    row["decision_time_us"] = run.decision_time_us
    row["training_time_s"] = run.training_time_s
    row["no_plan"] = ""
    buffer = io.StringIO()
    run.plan.to_frame().to_csv(buffer, index=False)
    return CellResult(row=row, files={"plan.csv": buffer.getvalue(), **run.files})
