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
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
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
from model.atomic import atomic_path, atomic_write_text
from model.evaluate import VIOLATION_KINDS, Evaluation
from model.plan import Plan
from model.scenario import Scenario
from model.scenario_file import save_scenario

__all__ = [
    "BEST_POLICY_FILE",
    "CHECKPOINT_FILE",
    "GREEDY_LOG_COLUMNS",
    "GREEDY_LOG_FILE",
    "LOG_COLUMNS",
    "LOG_FILE",
    "POLICY_FILE",
    "GreedyEpisode",
    "TrainedAgent",
    "TrainingDivergedError",
    "TrainingRun",
    "best_greedy_cost",
    "check_policy_fits",
    "greedy_episode",
    "greedy_plan",
    "load_agent",
    "read_saved",
    "run_settings",
    "save_policy",
    "train",
]

CHECKPOINT_FILE = "checkpoint.pt"
POLICY_FILE = "policy.pt"
BEST_POLICY_FILE = "best_policy.pt"
LOG_FILE = "log.csv"
GREEDY_LOG_FILE = "greedy.csv"
CHECKPOINT_FORMAT = 1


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
        """Read the log of a resumed run, keeping the rows of episodes <= `up_to_episode`."""
        if self.path.exists():
            with open(self.path, newline="", encoding="utf-8") as handle:
                rows = list(csv.DictReader(handle))
            self.rows = [row for row in rows if int(row[self.key]) <= up_to_episode]
        self._write()

    def append(self, row: dict) -> None:
        self.rows.append(row)
        self._write()

    def _write(self) -> None:
        with (
            atomic_path(self.path) as temporary,
            open(temporary, "w", newline="", encoding="utf-8") as handle,
        ):
            writer = csv.DictWriter(handle, fieldnames=self.columns)
            writer.writeheader()
            writer.writerows(self.rows)


def _figures(evaluation: Evaluation, terminated: bool, steps: int) -> dict:
    """The `_FIGURE_COLUMNS` of an episode of `steps` environment steps; floats written so that
    they read back exactly. (The plan can be longer: a local tail is played in one step.)"""
    if evaluation.unfinished_bits == 0.0:
        end = "done"  # every task finished
    elif terminated:
        end = "energy"  # the UAV's energy budget is spent
    else:
        end = "time"  # truncated at max_slots
    figures = {
        "cost": repr(evaluation.cost),
        "energy_j": repr(evaluation.energy_j),
        "delay_s": repr(evaluation.delay_s),
        "unfinished_bits": repr(evaluation.unfinished_bits),
    }
    for kind, report in evaluation.violations.items():
        figures[f"violations_{kind}"] = report.slots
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
    """The environment a run with `config` trains and rolls out in (its time limit, silence
    threshold and safety layer); greedy rollouts fly the scenario's or a given layout. A
    general policy's random layouts are drawn from `drl.general.FINE_TUNING_LAYOUT_SEEDS`."""
    return UavMecEnv(
        scenario, scheme, shield=config.shield, **_environment_options(config, random_layout)
    )


def _environment_options(config, random_layout: bool) -> dict:
    """The keywords `UavMecEnv` and `UavMecVectorEnv` share, from a run's config."""
    from drl.general import FINE_TUNING_LAYOUT_SEEDS

    general = random_layout and config.observation == "general"
    return {
        "random_layout": random_layout,
        "layout_seeds": FINE_TUNING_LAYOUT_SEEDS if general else None,
        "max_slots": config.max_slots,
        "silence_threshold": config.silence_threshold,
        "power_action": config.power_action,
        "intervention_penalty": config.intervention_penalty,
        "shaping_discount": config.gamma if config.reward_shaping else None,
        "observation": config.observation,
    }


def run_settings(out_dir) -> tuple[Scenario, str, DDPGConfig]:
    """The scenario, scheme and configuration of the run in `out_dir` (from its checkpoint)."""
    path = Path(out_dir) / CHECKPOINT_FILE
    if not path.exists():
        raise FileNotFoundError(_nothing_to_resume(Path(out_dir)))
    saved = read_saved(path, "cpu")
    return Scenario(**saved["scenario"]), saved["scheme"], DDPGConfig.from_dict(saved["config"])


def _nothing_to_resume(out: Path) -> str:
    """What to say when `out` holds no checkpoint to resume from, and what to do instead."""
    message = f"{out}: no {CHECKPOINT_FILE} to resume from"
    if (out / LOG_FILE).exists():
        message += (
            f"; the run stopped before its first checkpoint ({LOG_FILE} holds its first "
            "episodes only), so there is nothing to resume: train again into the same "
            "directory without --resume (resume=False), which starts the run over from "
            "episode 0"
        )
    return message


def train(
    scenario: Scenario | None,
    scheme: str,
    config: DDPGConfig,
    out_dir,
    *,
    resume: bool = False,
    progress: bool = True,
    callback: Callable[[dict], bool | None] | None = None,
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
        The run directory (created). A new run refuses a directory that holds a run with a
        checkpoint; a run stopped before its first checkpoint (logs, no checkpoint) has nothing
        to resume, and a new run in its directory starts it over, replacing its logs.
    resume : bool
        Continue the run in `out_dir` from its checkpoint: the episode counter, the logs (cut
        back to the checkpoint's episode), networks, optimisers, replay buffer and every random
        state. Its scenario, scheme and configuration must be the run's, except `episodes`
        (to extend or shorten the run), `device` and `backward`.
    progress : bool
        Show a progress bar with the running return and cost (means of the last 10 episodes).
    callback : callable, optional
        Called with each episode's log row (a dict) after it is logged and any checkpoint is
        written. Returning False stops the run after that episode, with a checkpoint. An
        exception from it propagates as an interruption would: the run resumes from its last
        checkpoint.

    Returns
    -------
    TrainingRun

    Raises
    ------
    TrainingDivergedError
        If a loss or an episode's return is NaN or infinite.
    """
    scenario = Scenario() if scenario is None else scenario
    out = Path(out_dir)
    checkpoint_path = out / CHECKPOINT_FILE
    log = CsvLog(out / LOG_FILE, LOG_COLUMNS)
    greedy_log = CsvLog(out / GREEDY_LOG_FILE, GREEDY_LOG_COLUMNS)
    k = scenario.num_users
    vectorised = config.num_envs > 1
    env = None if vectorised else environment_of(config, scenario, scheme,
                                                  random_layout=config.random_layout)  # fmt: skip
    # Every random stream comes from the seed: torch's for the networks' initialisation, and
    # one numpy generator each for the noise, the replay sampling and the environment.
    torch.manual_seed(config.seed)
    noise_seed, replay_seed, env_seed = np.random.SeedSequence(config.seed).spawn(3)
    noise_rng = np.random.default_rng(noise_seed)
    if vectorised:
        envs = vector_environment_of(config, scenario, scheme)
        vector_loop = _VectorLoop(envs, env_seed, torch.device(config.device))
    else:
        env.np_random = np.random.default_rng(env_seed)
    inputs = observation_size(k, config.observation)
    agent = DDPGAgent(inputs, action_size(k), config)
    if config.initial_policy is not None:
        _start_from_policy(agent, Path(config.initial_policy), scenario, config, resume=resume)
    buffer = ReplayBuffer(
        config.buffer_size,
        inputs,
        action_size(k),
        np.random.default_rng(replay_seed),
        config.device,
    )
    episodes_done, steps, wall_time_s = 0, 0, 0.0
    if resume:
        if not checkpoint_path.exists():
            raise FileNotFoundError(_nothing_to_resume(out))
        saved = read_saved(checkpoint_path, config.device)
        _check_same_run(saved, scenario, scheme, config)
        agent.load_state_dict(saved["agent"])
        buffer.load_state_dict(saved["replay_buffer"])
        noise_rng.bit_generator.state = saved["rng"]["noise"]
        buffer.rng.bit_generator.state = saved["rng"]["replay"]
        if vectorised:
            vector_loop.load_state_dict(saved["vector_loop"])
        else:
            env.np_random.bit_generator.state = saved["rng"]["env"]
        torch.set_rng_state(saved["rng"]["torch"])
        episodes_done, steps = int(saved["episodes"]), int(saved["steps"])
        wall_time_s = float(saved["wall_time_s"])
        log.load(up_to_episode=episodes_done)
        greedy_log.load(up_to_episode=episodes_done)
        _mend_best_policy(out, greedy_log.rows, episodes_done)
    else:
        if checkpoint_path.exists():
            raise FileExistsError(
                f"{out} holds a run; resume it (--resume) or choose another directory"
            )
        out.mkdir(parents=True, exist_ok=True)
        if log.path.exists() or greedy_log.path.exists():
            # Stopped before its first checkpoint: nothing to resume, so start over cleanly.
            log._write()
            greedy_log._write()
        save_scenario(scenario, out / "scenario.toml", overwrite=True)
        settings = {"scheme": scheme, "config": config.to_dict()}
        atomic_write_text(out / "config.json", json.dumps(settings, indent=2) + "\n")

    def checkpoint() -> None:
        """Save checkpoint.pt and policy.pt, and log the greedy policy's episode."""
        _save(
            out,
            agent=agent,
            buffer=buffer,
            rng={
                "noise": noise_rng.bit_generator.state,
                "replay": buffer.rng.bit_generator.state,
                "env": None if vectorised else env.np_random.bit_generator.state,
                "torch": torch.get_rng_state(),
            },
            counters={"episodes": episodes_done, "steps": steps, "wall_time_s": wall_time_s},
            scenario=scenario,
            scheme=scheme,
            config=config,
            extra={"vector_loop": vector_loop.state_dict()} if vectorised else {},
        )
        # On its own environment and the scenario's layout (or the validation layouts): no
        # random stream is touched.
        row = {"episode": episodes_done, **_greedy_figures(agent, scenario, scheme, config)}
        best_before = best_greedy_cost(greedy_log.rows)
        greedy_log.append(row)
        if best_greedy_cost([row]) < best_before:
            _keep_best_policy(out)

    bar = tqdm(
        total=config.episodes,
        initial=episodes_done,
        desc=f"DDPG {scheme}",
        unit="episode",
        disable=not progress,
    )
    recent_returns: deque[float] = deque(maxlen=10)
    recent_costs: deque[float] = deque(maxlen=10)
    started = time.perf_counter() - wall_time_s
    zero = torch.zeros((), device=agent.device)
    replay_executed = config.shield == "safe" and config.replay_action == "executed"
    # The paper's loop, one environment; with `num_envs` > 1 the vectorised loop further down.
    for episode in range(episodes_done, config.episodes if not vectorised else 0):
        noise_std = noise_scale(config, episode)
        observation, _ = env.reset()
        episode_return = 0.0
        clipped_altitude = clipped_area = 0
        shield_counts = dict.fromkeys(SHIELD_COUNTS, 0)
        episode_steps = 0
        diverged = False
        critic_loss_sum, actor_loss_sum, updates = zero.clone(), zero.clone(), 0
        while True:
            # Collect: a(n) = mu(s(n)) + N_n, clipped to [0, 1], played for one slot.
            action = agent.explore(observation, noise_std, noise_rng)
            if not np.isfinite(action).all():
                diverged = True  # the networks hold NaN: stop the episode, report below
                break
            next_observation, reward, terminated, truncated, info = env.step(action)
            # Store (s(n), a(n), r(n), s(n+1)); a time limit is not a terminal state. Under the
            # safety layer a(n) is the proposed action or the one the layer played.
            stored = info["executed_action"] if replay_executed else action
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
            clipped_altitude += info["clipped_altitude"]
            clipped_area += info["clipped_area"]
            for key in SHIELD_COUNTS:
                shield_counts[key] += info.get(key, 0)
            observation = next_observation
            if terminated or truncated:
                break

        # Check: the losses cross to the host once per episode, not once per step.
        critic_loss_mean, actor_loss_mean = (
            torch.stack([critic_loss_sum, actor_loss_sum]) / max(updates, 1)
        ).tolist()
        finite = (critic_loss_mean, actor_loss_mean, episode_return)
        if diverged or not all(map(math.isfinite, finite)):
            kept = _kept(checkpoint_path, episodes_done)
            raise TrainingDivergedError(
                f"training diverged in episode {episode + 1}: critic loss {critic_loss_mean}, "
                f"actor loss {actor_loss_mean}, return {episode_return}; the run stopped and "
                f"{kept}. Lower the learning rates or check the rewards."
            )

        # Log the episode as `evaluate` judges its plan.
        evaluation = env.episode_evaluation()
        episodes_done = episode + 1
        steps += episode_steps
        wall_time_s = time.perf_counter() - started
        row = {
            "episode": episodes_done,
            "return": repr(episode_return),
            **_figures(evaluation, terminated, episode_steps),
            "clipped_altitude": clipped_altitude,
            "clipped_area": clipped_area,
            **shield_counts,
            "noise_scale": repr(noise_std),
            "critic_loss": repr(critic_loss_mean) if updates else "",
            "actor_loss": repr(actor_loss_mean) if updates else "",
            "wall_time_s": f"{wall_time_s:.3f}",
        }
        log.append(row)
        recent_returns.append(episode_return)
        recent_costs.append(evaluation.cost)
        bar.update()
        bar.set_postfix(
            {"return": f"{np.mean(recent_returns):.4g}", "cost": f"{np.mean(recent_costs):.4g}"}
        )

        # Checkpoint every `checkpoint_every` episodes and at the end.
        due = episodes_done % config.checkpoint_every == 0 or episodes_done == config.episodes
        if due:
            checkpoint()
        if callback is not None and callback(row) is False:
            if not due:
                checkpoint()
            break

    # The vectorised loop: each step plays a slot in every environment, stores the N
    # transitions and makes one update; an episode is logged when it ends, in any environment.
    stopped = not vectorised
    while not stopped and episodes_done < config.episodes:
        noise_std = noise_scale(config, episodes_done)
        observation = vector_loop.observation
        action = agent.explore_batch(observation, noise_std, noise_rng)
        if not np.isfinite(action).all():
            raise TrainingDivergedError(
                f"training diverged after episode {episodes_done}: the actor's actions are not "
                f"finite; the run stopped and {_kept(checkpoint_path, episodes_done)}. Lower "
                "the learning rates or check the rewards."
            )
        next_observation, reward, terminated, truncated, info = envs.step(action)
        ended = terminated | truncated
        final = stored_next_observation(ended, next_observation, info)
        stored = info["executed_action"] if replay_executed else action
        buffer.add_batch(observation, stored, reward, final, terminated)
        losses = None
        if len(buffer) >= config.learning_starts:
            losses = torch.stack(
                agent.update(
                    buffer.sample(config.batch_size),
                    update_actor=episodes_done >= config.critic_warmup_episodes,
                )
            )
        vector_loop.tally(next_observation, reward, info, losses)
        due = False
        for i in np.flatnonzero(ended):
            episode_return, episode_steps, counts, loss_means = vector_loop.finish(i)
            if episodes_done == config.episodes or stopped:
                continue  # ended beside the run's last episode: not part of the run
            if not all(map(math.isfinite, (*(loss_means or ()), episode_return))):
                raise TrainingDivergedError(
                    f"training diverged in episode {episodes_done + 1}: losses (critic, actor) "
                    f"{loss_means}, return {episode_return}; the run stopped and "
                    f"{_kept(checkpoint_path, episodes_done)}. Lower the learning rates or "
                    "check the rewards."
                )
            evaluation = info["final_evaluation"][i]
            episodes_done += 1
            steps += episode_steps
            wall_time_s = time.perf_counter() - started
            row = {
                "episode": episodes_done,
                "return": repr(episode_return),
                **_figures(evaluation, bool(terminated[i]), episode_steps),
                **counts,
                "noise_scale": repr(noise_std),
                "critic_loss": "" if loss_means is None else repr(loss_means[0]),
                "actor_loss": "" if loss_means is None else repr(loss_means[1]),
                "wall_time_s": f"{wall_time_s:.3f}",
            }
            log.append(row)
            recent_returns.append(episode_return)
            recent_costs.append(evaluation.cost)
            bar.update()
            due |= episodes_done % config.checkpoint_every == 0
            if callback is not None and callback(row) is False:
                stopped = True
        if ended.any():
            bar.set_postfix(
                {"return": f"{np.mean(recent_returns):.4g}", "cost": f"{np.mean(recent_costs):.4g}"}
            )
        if due or stopped or episodes_done == config.episodes:
            checkpoint()
    bar.close()
    return TrainingRun(out, episodes_done, steps, load_agent(out / POLICY_FILE, config.device))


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
        executed_action=config.replay_action == "executed",
        **_environment_options(config, config.random_layout),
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
    with atomic_path(out / CHECKPOINT_FILE) as temporary:
        torch.save(checkpoint, temporary)
    with atomic_path(out / POLICY_FILE) as temporary:
        torch.save({**common, "actor": agent.actor.state_dict()}, temporary)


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
    with atomic_path(path) as temporary:
        torch.save(saved, temporary)


def _keep_best_policy(out: Path) -> None:
    """The policy just saved is the best so far: copy it to best_policy.pt, atomically."""
    with atomic_path(out / BEST_POLICY_FILE) as temporary:
        shutil.copyfile(out / POLICY_FILE, temporary)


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
    if Scenario(**saved["scenario"]) != scenario:
        differences.append("another scenario")
    free = ("episodes", "device", "backward")
    # Through DDPGConfig, so that a field the saved run predates reads as its default.
    saved_config = DDPGConfig.from_dict(saved["config"]).to_dict()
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


def read_saved(path: Path, device: str) -> dict:
    """A ``policy.pt`` or ``checkpoint.pt`` written by `train`; ValueError naming the file if it
    is anything else (another file, a truncated one, another format)."""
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
    return saved


def load_agent(path, device: str = "cpu", *, best: bool = False) -> TrainedAgent:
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
    """
    path = Path(path)
    if path.is_dir():
        path = path / (BEST_POLICY_FILE if best else POLICY_FILE)
        if best and not path.exists():
            raise FileNotFoundError(
                f"{path.parent}: no {BEST_POLICY_FILE} (no checkpoint's greedy plan was feasible, "
                "or the run predates it)"
            )
    saved = read_saved(path, device)
    config = dataclasses.replace(DDPGConfig.from_dict(saved["config"]), device=device)
    scenario = Scenario(**saved["scenario"])
    k = scenario.num_users
    inputs = observation_size(k, config.observation)
    actor = make_actor(inputs, action_size(k), config.hidden_sizes, architecture=config.actor).to(
        device
    )
    # policy.pt holds the actor alone; checkpoint.pt holds it among the agent's networks.
    actor.load_state_dict(saved["actor"] if "actor" in saved else saved["agent"]["actor"])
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
    layout_kind = OBSERVATIONS[observation]
    inputs = agent.actor.input_size
    try:
        trained_k = layout_kind.num_users(inputs)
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
