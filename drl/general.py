"""The general policy: one actor that plans any layout of K users, learnt from SCA/BCD's plans.

The paper's agent observes no user positions, so it knows the one layout it was trained on.
The general policy observes the layout ("general" in `drl.env.OBSERVATIONS`: the users, the
eavesdropper's disk and the jammer relative to the UAV) and is trained on many seeded random
layouts: first by behaviour cloning of SCA/BCD's plans replayed through the environment
(`demonstration`), then, optionally, by DDPG under the safety layer on fresh random layouts.

The layout seeds are split here, once: the training data and the fine-tuning draw from
`TRAINING_LAYOUT_SEEDS`; every study (the compare's ``random-<i>`` layouts, the generalisation
study) draws from `HELD_OUT_LAYOUT_SEEDS`, so no layout a study reports was ever trained on.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from drl.env import EnvConfig, UavMecEnv
from model.atomic import json_text
from model.evaluate import Evaluation
from model.plan import Plan
from model.scenario import Scenario

__all__ = [
    "FINE_TUNING_LAYOUT_SEEDS",
    "GENERAL_POWER_ACTION",
    "HELD_OUT_LAYOUT_SEEDS",
    "TRAINING_LAYOUT_SEEDS",
    "VALIDATION_LAYOUT_SEEDS",
    "Demonstration",
    "check_training_seed",
    "demonstration",
    "fine_tuning_config",
    "general_environment",
]

# Layout seeds (`model.scenario.with_random_users`) of the studies and of training: disjoint.
# The compare draws random-0, random-1, ... and the generalisation study random-0 .. random-19,
# all held out; training layouts start at one million.
HELD_OUT_LAYOUT_SEEDS = range(0, 1_000_000)
TRAINING_LAYOUT_SEEDS = range(1_000_000, 2**31)
# Within the training seeds: the datasets take 1_000_000, 1_000_001, ... in order; the fine-tuning
# draws its layouts from FINE_TUNING_LAYOUT_SEEDS and judges its checkpoints on the first
# `DDPGConfig.validation_layouts` of VALIDATION_LAYOUT_SEEDS, which it never trains on.
VALIDATION_LAYOUT_SEEDS = range(2**31 - 1000, 2**31)
FINE_TUNING_LAYOUT_SEEDS = range(TRAINING_LAYOUT_SEEDS.start, VALIDATION_LAYOUT_SEEDS.start)

# SCA/BCD sends with powers far below the paper's dead zone (10 mW = 0.1 P_max): in its NOMA
# plans about a third of the transmissions are weaker, some below 1 mW, and replayed with the
# paper's power scaling a plan costs up to a third more. The general policy's environment keeps
# the paper's dead zone for silence but scales the rest of the range onto (0, P_max]
# (``power_action="shifted"``), so that every expert power has an action.
GENERAL_POWER_ACTION = "shifted"


def check_training_seed(seed: int) -> int:
    """`seed` if it is a training layout seed; ValueError naming the range otherwise."""
    if seed not in TRAINING_LAYOUT_SEEDS:
        raise ValueError(
            f"layout seed {seed} is not a training seed; allowed: [{TRAINING_LAYOUT_SEEDS.start}, "
            f"{TRAINING_LAYOUT_SEEDS.stop - 1}] (seeds below {TRAINING_LAYOUT_SEEDS.start} are "
            "held out for the studies)"
        )
    return seed


def general_environment(scenario: Scenario, scheme: str, **settings) -> UavMecEnv:
    """The general policy's environment: the safety layer, the general observation and its
    power scaling (`settings` may change any field of `drl.env.EnvConfig`)."""
    config = EnvConfig(shield="safe", observation="general", power_action=GENERAL_POWER_ACTION)
    return UavMecEnv(scenario, scheme, config, **settings)


@dataclass(frozen=True, eq=False)
class Demonstration:
    """An expert plan replayed through the environment: what the policy should learn."""

    observations: np.ndarray
    """(M, observation size) float32: the observation before each replayed slot."""
    actions: np.ndarray
    """(M, action size) float32: the action that plays the expert's slot (`action_of`)."""
    evaluation: Evaluation
    """The replayed episode's figures (`UavMecEnv.episode_evaluation`)."""
    plan: Plan
    """The replayed episode as a plan (the expert's, up to the replay's deviations)."""


def demonstration(env: UavMecEnv, plan: Plan, *, seed: int = 0) -> Demonstration:
    """Replay an expert `plan` through `env` (its scenario's layout): observations and actions.

    Each of the plan's serving slots becomes the action that plays it (`UavMecEnv.action_of`);
    the slots after the UAV's mission (``uav_serving`` False: the users finish locally) are
    played as hovering slots with the plan's CPU frequencies and no transmission, which costs
    the users the same and the UAV only energy it does not need. The replay stops when the
    episode ends; where the plan ends first (the replay left data, which only the deviations
    below can cause), the remaining slots compute at the users' full CPU frequency.

    The replay reproduces the plan up to float32's rounding of the actions (a step within about
    1e-5 m, a power rounded up) and what the safety layer changes where that rounding makes a
    transmission insecure; its cost is in `evaluation`.
    """
    observation, _ = env.reset(seed=seed)
    scenario = env.episode_scenario
    serving = np.ones(plan.num_slots, dtype=bool) if plan.uav_serving is None else plan.uav_serving
    observations, actions = [], []
    slot = 0
    finished = False
    while not finished:
        position = env.uav_position_m
        if slot < plan.num_slots and serving[slot]:
            target = plan.positions_m[slot + 1]
            power = plan.tx_power_w[slot]
            cpu = plan.cpu_hz[slot]
        elif slot < plan.num_slots:
            target, power, cpu = position, np.zeros(scenario.num_users), plan.cpu_hz[slot]
        else:
            target = position
            power = np.zeros(scenario.num_users)
            cpu = np.full(scenario.num_users, scenario.max_user_cpu_hz)
        action = env.action_of(target, power, cpu)
        observations.append(observation)
        actions.append(action)
        observation, _, terminated, truncated, _ = env.step(action)
        finished = terminated or truncated
        slot += 1
    return Demonstration(
        observations=np.array(observations, dtype=np.float32),
        actions=np.array(actions, dtype=np.float32),
        evaluation=env.episode_evaluation(),
        plan=env.export_plan(),
    )


# --- behaviour cloning ------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class CloneConfig:
    """Behaviour cloning of SCA/BCD's actions (all chosen: the paper has no cloning)."""

    epochs: int = 100
    """Passes over the training layouts' slots (measured: on 121 NOMA layouts the validation
    loss is lowest after 20-60 epochs, and the best checkpoint is kept)."""
    batch_size: int = 256
    """Slots per gradient step."""
    lr: float = 3e-4
    """Adam's peak learning rate (measured: at 1e-3 the TDMA clone's output sigmoids saturate
    within 30 steps, its gradient falls to 1e-9 and it never learns; at 3e-4 both schemes
    learn)."""
    lr_end: float = 1e-5
    """The learning rate after the last epoch (cosine decay from `lr`)."""
    weight_decay: float = 0.0
    """Adam's L2 penalty."""
    actor: str = "user-set"
    """The actor's architecture (`drl.networks.ACTORS`): "user-set", equivariant in the users,
    or "mlp", the paper agent's."""
    hidden_sizes: tuple[int, ...] = (128,)
    """The actor's hidden layers ("mlp"; DDPG's are (64, 128, 256, 256, 128, 64)) or its width
    ("user-set": the first entry)."""
    step_horizon: int = 8
    """Slots over which the expert's steps are averaged into the motion's target
    (`smoothed_steps`; 1: the expert's own step)."""
    permute_users: bool = False
    """Show each slot with its users in a random order (the model does not depend on the users'
    numbering, so a permuted demonstration is a demonstration of the permuted layout): for the
    "mlp" actor (measured: mean cost over SCA/BCD's 1.24 with it, 4.0 without); the "user-set"
    actor is equivariant, so a permutation changes nothing it learns."""
    validation_layouts: int = 20
    """The dataset's last layouts, kept out of the fit and flown greedily at each checkpoint."""
    checkpoint_every: int = 10
    """Epochs between checkpoints (and validation flights)."""
    seed: int = 0
    """Seeds the initialisation, the batches and the permutations."""

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size", "checkpoint_every", "step_horizon"):
            if getattr(self, name) < 1:
                raise ValueError(f"CloneConfig.{name} = {getattr(self, name)!r}; allowed: >= 1")
        if self.validation_layouts < 0:
            raise ValueError(
                f"CloneConfig.validation_layouts = {self.validation_layouts!r}; allowed: >= 0"
            )
        if not (self.lr > 0.0 and 0.0 <= self.lr_end <= self.lr):
            raise ValueError(f"CloneConfig: lr = {self.lr!r} > 0 and 0 <= lr_end <= lr needed")
        object.__setattr__(self, "hidden_sizes", tuple(int(n) for n in self.hidden_sizes))

    def to_dict(self) -> dict:
        values = dataclasses.asdict(self)
        values["hidden_sizes"] = list(self.hidden_sizes)
        return values


def policy_config(**changes):
    """The `DDPGConfig` a general policy acts (and is fine-tuned) with: the general
    observation, the shifted power scaling, the layer, random layouts."""
    from drl.ddpg import DDPGConfig

    return DDPGConfig(
        observation="general",
        power_action=GENERAL_POWER_ACTION,
        shield="safe",
        random_layout=True,
        **changes,
    )


# Fine-tuning under the layer (chosen, see docs/general.md): TD3's twin
# critics, smaller steps and noise than the paper's from-scratch run, and a critic that learns
# the clone's values before the actor moves. Measured (mean cost on 10 validation layouts): from
# a clone of 52 NOMA layouts (23.33), one critic, actor_lr 1e-5 and 20 warm-up episodes took it
# to 74.7 at the first checkpoint after the warm-up; these settings reached 21.88 after 70
# episodes, then 41-73. From the shipped clones (184 NOMA layouts, 19.92; 130 TDMA, 37.06) they
# gave 25.4-103 (NOMA) and 110-154 (TDMA) at every checkpoint after the warm-up: no gain, so the
# shipped policies are the clones.
FINE_TUNING = {
    "episodes": 100,
    "actor_lr": 3e-6,
    "critic_lr": 3e-4,
    "twin_critic": True,
    "noise_start": 0.05,
    "noise_decay": 0.99,
    "noise_end": 0.02,
    "learning_starts": 1_000,
    "buffer_size": 100_000,
    "critic_warmup_episodes": 40,
    "validation_layouts": 10,
    "checkpoint_every": 10,
}


def fine_tuning_config(policy=None, **changes):
    """The `DDPGConfig` that fine-tunes a general policy by DDPG on fresh random layouts
    (`FINE_TUNING_LAYOUT_SEEDS`), judged on validation layouts: `FINE_TUNING` over
    `policy_config`. With `policy` (a policy file) the run starts from its actor and takes its
    architecture; without, DDPG learns the general observation from scratch."""
    if policy is None:
        # From scratch: the paper's learning settings, the clone's network, the same judging.
        scratch = {"actor": "user-set", "hidden_sizes": CloneConfig.hidden_sizes}
        judging = {k: FINE_TUNING[k] for k in ("validation_layouts", "checkpoint_every")}
        return policy_config(**{**scratch, **judging, "buffer_size": 100_000, **changes})
    from drl.runs import load_agent

    initial = load_agent(policy).config
    architecture = {"actor": initial.actor, "hidden_sizes": initial.hidden_sizes}
    return policy_config(
        **{**FINE_TUNING, **architecture, "initial_policy": str(policy), **changes}
    )


def user_permutation_indices(num_users: int, permutations: np.ndarray):
    """Index arrays that reorder the users of general observations and of actions.

    `permutations` is (B, K): row b lists the old user at each new position. Returns the
    (B, observation size) and (B, action size) gathers: ``obs[b, obs_index[b]]`` is sample b's
    observation with its users in that order, and the same for the actions.
    """
    from drl.env import ActionSlices, GeneralObservationSlices

    o = GeneralObservationSlices.of(num_users)
    a = ActionSlices.of(num_users)
    batch = len(permutations)
    obs_index = np.tile(np.arange(o.size), (batch, 1))
    act_index = np.tile(np.arange(a.size), (batch, 1))
    for axis in (0, 1):
        obs_index[:, o.users.start + axis : o.users.stop : 2] = (
            o.users.start + 2 * permutations + axis
        )
    for block in (o.secrecy, o.remaining):
        obs_index[:, block] = block.start + permutations
    for block in (a.power, a.cpu):
        act_index[:, block] = block.start + permutations
    return obs_index, act_index


def step_of_actions(actions):
    """The UAV's step of motion actions (..., 3) as a vector in units of V_max delta_t: the
    action scaling's (v, theta, phi) in Cartesian form, where nearby actions mean nearby steps
    (the azimuth wraps around, and a hover has no angles).

    eq. (27) (x0)-(z0) of `model.geometry.spherical_step_m`, written again in torch because the
    cloning loss needs its gradient; `tests/test_general.py` holds the two equal."""
    import torch

    speed, polar, azimuth = (
        actions[..., 0],
        math.pi * actions[..., 1],
        2 * math.pi * actions[..., 2],
    )
    horizontal = speed * torch.sin(polar)
    return torch.stack(
        [
            horizontal * torch.cos(azimuth),
            horizontal * torch.sin(azimuth),
            speed * torch.cos(polar),
        ],
        dim=-1,
    )


def smoothed_steps(actions: np.ndarray, layout_index: np.ndarray, horizon: int) -> np.ndarray:
    """The cloning target of the UAV's motion: the mean of the expert's steps over the next
    `horizon` slots of the same layout (fewer at its end), in units of V_max delta_t.

    SCA/BCD optimises the trajectory window by window, and its plans wobble from slot to slot
    (the altitude up and down by metres where the cost hardly depends on it); the mean step,
    (q(n + H) - q(n)) / H, keeps where the UAV goes and drops the wobble no observation
    explains. `horizon` 1 is the expert's own step.
    """
    import torch

    steps = step_of_actions(torch.as_tensor(actions[:, :3], dtype=torch.float64)).numpy()
    target = np.empty_like(steps)
    for layout in np.unique(layout_index):
        rows = np.flatnonzero(layout_index == layout)
        total = np.vstack([np.zeros(3), np.cumsum(steps[rows], axis=0)])
        start = np.arange(len(rows))
        stop = np.minimum(start + horizon, len(rows))
        target[rows] = (total[stop] - total[start]) / (stop - start)[:, None]
    return target.astype(np.float32)


def cloning_loss(predicted, expert, target_step, observations, num_users: int):
    """The cloning loss: squared error of the UAV's step (`step_of_actions`) against
    `target_step`, plus those of the powers and CPU frequencies of the users with data left
    (a user who is done has no decision that matters), each a mean over its entries."""
    from drl.env import ActionSlices, GeneralObservationSlices

    a = ActionSlices.of(num_users)
    active = (observations[:, GeneralObservationSlices.of(num_users).remaining] > 0).float()
    count = active.sum().clamp(min=1.0)
    step = ((step_of_actions(predicted[:, a.motion]) - target_step) ** 2).sum(dim=1).mean()
    power = (((predicted[:, a.power] - expert[:, a.power]) ** 2) * active).sum() / count
    cpu = (((predicted[:, a.cpu] - expert[:, a.cpu]) ** 2) * active).sum() / count
    return step + power + cpu


CLONE_LOG_COLUMNS = (
    "epoch",
    "loss",
    "validation_loss",
    "validation_cost_ratio",
    "validation_worst_ratio",
    "validation_feasible",
    "wall_time_s",
)


def _validation_flights(agent, data, layouts) -> tuple[float, float, int]:
    """Greedy plans on the validation layouts: mean and worst cost / SCA/BCD's, feasible count."""
    from drl.runs import greedy_episode
    from model.scenario import with_random_users

    ratios, feasible = [], 0
    for i in layouts:
        scenario = with_random_users(data.scenario, data.layout_seeds[i])
        episode = greedy_episode(agent, scenario, data.scheme)
        ratios.append(episode.evaluation.cost / data.expert_costs[i])
        feasible += bool(episode.evaluation.feasible)
    return float(np.mean(ratios)), float(np.max(ratios)), feasible


def clone(data, config: CloneConfig, out_dir, *, resume: bool = False, overwrite: bool = False,
          progress: bool = True, callback=None):  # fmt: skip
    """Behaviour cloning of a dataset's expert actions (`studies.dataset.load_dataset`).

    The run directory is a DDPG run's: ``policy.pt`` (loadable by `drl.load_agent`, flown by
    `drl.greedy_episode` on any layout of K users), ``best_policy.pt`` (the checkpoint whose
    greedy plans on the validation layouts cost least, on average, relative to SCA/BCD's),
    ``checkpoint.pt`` (to resume: the actor, Adam's state, the random states, the epoch),
    ``log.csv`` (one row per checkpoint) and ``config.json`` (both configurations and the
    dataset's checksum). The same seed, data and thread count give the same log (but for the
    times), and a resumed run continues as the uninterrupted run would. `callback` is called
    with each log row after its checkpoint; returning False stops the run there. A new run
    refuses a directory holding a checkpoint unless `overwrite` (``--force``: its checkpoint
    and policies are removed first); a resumed one (`resume`) checks that its config.json and
    scenario.toml still hold what it started with.

    Returns
    -------
    TrainedAgent
        The last actor.

    Raises
    ------
    drl.runs.RunInUseError, drl.runs.RunDirectoryError
        Another process trains in `out_dir` (it is held under `drl.runs.run_lock`), it is a
        study directory, or on resume its config.json or scenario.toml no longer holds what
        the run started with.
    """
    from pathlib import Path

    from drl.runs import _remove_stale_temporaries, run_lock

    with run_lock(out_dir):
        _remove_stale_temporaries(Path(out_dir))
        return _clone(data, config, Path(out_dir), resume=resume, overwrite=overwrite,
                      progress=progress, callback=callback)  # fmt: skip


def _clone(data, config: CloneConfig, out, *, resume: bool, overwrite: bool, progress: bool,
           callback):  # fmt: skip
    """`clone` in its locked directory."""
    import json
    import time

    import torch

    from drl.env import action_size, observation_size
    from drl.networks import make_actor
    from drl.runs import (
        BEST_POLICY_FILE,
        CHECKPOINT_FILE,
        POLICY_FILE,
        CsvLog,
        _naming,
        _torch_save,
        check_scenario_file,
        check_settings_file,
        load_agent,
        read_saved,
        save_policy,
    )
    from model.atomic import atomic_write_text
    from model.scenario_file import save_scenario

    scenario, scheme = data.scenario, data.scheme
    k = scenario.num_users
    acting = policy_config(hidden_sizes=config.hidden_sizes, seed=config.seed, actor=config.actor)
    settings = {
        "kind": "general-clone",
        "scheme": scheme,
        "clone": config.to_dict(),
        "policy": acting.to_dict(),
        "dataset_sha256": data.sha256,
        "dataset_layouts": data.layouts,
    }
    validation = list(range(max(0, data.layouts - config.validation_layouts), data.layouts))
    if len(validation) >= data.layouts:
        raise ValueError(
            f"validation_layouts = {config.validation_layouts} leaves none of the dataset's "
            f"{data.layouts} layouts to fit"
        )
    fit = np.isin(data.layout_index, validation, invert=True)
    held = ~fit
    observations = torch.as_tensor(data.observations)
    actions = torch.as_tensor(data.actions)
    steps = torch.as_tensor(smoothed_steps(data.actions, data.layout_index, config.step_horizon))
    fit_rows = np.flatnonzero(fit)

    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    actor = make_actor(
        observation_size(k, "general"), action_size(k), config.hidden_sizes,
        architecture=config.actor,
    )  # fmt: skip
    optimizer = torch.optim.Adam(actor.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    steps_per_epoch = math.ceil(len(fit_rows) / config.batch_size)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(
        optimizer, T_max=config.epochs * steps_per_epoch, eta_min=config.lr_end
    )
    log = CsvLog(out / "log.csv", CLONE_LOG_COLUMNS, key="epoch")
    epoch, wall_s, best = 0, 0.0, math.inf
    if resume:
        saved = _read_clone_checkpoint(out / CHECKPOINT_FILE)
        check_settings_file(out / "config.json", saved["settings"], bare=())
        if saved["settings"] != json.loads(json_text(settings)):
            raise ValueError(f"cannot resume {out}: it was cloned with other settings or data")
        check_scenario_file(out / "scenario.toml", scenario)  # the dataset's, as at the start
        actor.load_state_dict(saved["actor"])
        optimizer.load_state_dict(saved["optimizer"])
        schedule.load_state_dict(saved["schedule"])
        rng.bit_generator.state = saved["rng"]
        torch.set_rng_state(saved["torch_rng"])
        epoch, wall_s, best = saved["epoch"], saved["wall_time_s"], saved["best"]
        log.load(up_to_episode=epoch)
    else:
        if overwrite:  # the checkpoint first: stopped here, the directory holds no run to resume
            for name in (CHECKPOINT_FILE, POLICY_FILE, BEST_POLICY_FILE):
                (out / name).unlink(missing_ok=True)
        if (out / CHECKPOINT_FILE).exists():
            raise FileExistsError(
                f"{out} holds a run; resume it (--resume, resume=True) or choose another directory"
            )
        out.mkdir(parents=True, exist_ok=True)
        log._write()
        with _naming(out / "scenario.toml"):
            save_scenario(scenario, out / "scenario.toml", overwrite=True)
        with _naming(out / "config.json"):
            atomic_write_text(out / "config.json", json_text(settings, indent=2))

    def held_out_loss() -> float:
        if not held.any():
            return math.nan
        with torch.no_grad():
            rows = torch.as_tensor(np.flatnonzero(held))
            return float(
                cloning_loss(actor(observations[rows]), actions[rows], steps[rows],
                             observations[rows], k)
            )  # fmt: skip

    started = time.perf_counter() - wall_s
    for epoch_index in range(epoch, config.epochs):
        order = rng.permutation(fit_rows)
        total, batches = 0.0, 0
        for start in range(0, len(order), config.batch_size):
            rows = order[start : start + config.batch_size]
            obs, act, step = observations[rows], actions[rows], steps[rows]
            if config.permute_users:
                permutations = rng.permuted(np.tile(np.arange(k), (len(rows), 1)), axis=1)
                obs_index, act_index = user_permutation_indices(k, permutations)
                obs = obs.gather(1, torch.as_tensor(obs_index))
                act = act.gather(1, torch.as_tensor(act_index))
            loss = cloning_loss(actor(obs), act, step, obs, k)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            schedule.step()
            total += loss.item()
            batches += 1
        done = epoch_index + 1
        if done % config.checkpoint_every and done != config.epochs:
            continue
        save_policy(out / POLICY_FILE, actor, scenario, scheme, acting, episodes=0)
        agent = load_agent(out / POLICY_FILE, check_manifest=False)  # just written
        ratio, worst, feasible = _validation_flights(agent, data, validation)
        wall_s = time.perf_counter() - started
        log.append({
            "epoch": done, "loss": repr(total / batches), "validation_loss": repr(held_out_loss()),
            "validation_cost_ratio": repr(ratio), "validation_worst_ratio": repr(worst),
            "validation_feasible": f"{feasible}/{len(validation)}", "wall_time_s": f"{wall_s:.3f}",
        })  # fmt: skip
        if validation and ratio < best:
            best = ratio
            _torch_save(read_saved(out / POLICY_FILE, "cpu"), out / BEST_POLICY_FILE)
        checkpoint = {
            "settings": settings, "actor": actor.state_dict(), "optimizer": optimizer.state_dict(),
            "schedule": schedule.state_dict(), "rng": rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(), "epoch": done, "wall_time_s": wall_s, "best": best,
        }  # fmt: skip
        _torch_save(checkpoint, out / CHECKPOINT_FILE)
        if progress:
            print(
                f"epoch {done}: loss {total / batches:.4g}, validation cost / SCA/BCD "
                f"{ratio:.4f} (worst {worst:.4f}, {feasible}/{len(validation)} feasible)"
            )
        if callback is not None and callback(log.rows[-1]) is False:
            break
    return load_agent(out / POLICY_FILE, check_manifest=False)


_CLONE_ENTRIES = ("settings", "actor", "optimizer", "schedule", "rng", "torch_rng", "epoch",
                  "wall_time_s", "best")  # fmt: skip


def _read_clone_checkpoint(path):
    """A clone's checkpoint.pt; FileNotFoundError or ValueError naming the file where there is
    none to resume or it is not one."""
    import torch

    if not path.exists():
        raise FileNotFoundError(f"{path.parent}: no {path.name} to resume from")
    try:
        saved = torch.load(path, weights_only=False)
    except Exception:  # torch raises many kinds, in its own words, for a file not its own
        raise ValueError(
            f"{path} is not a clone's checkpoint: it cannot be read as one (truncated, corrupt "
            "or another program's file); train again without --resume"
        ) from None
    missing = [] if not isinstance(saved, dict) else [n for n in _CLONE_ENTRIES if n not in saved]
    if not isinstance(saved, dict) or missing:
        raise ValueError(
            f"{path} is not a clone's checkpoint"
            + (f": it has no {', '.join(missing)} entry" if missing else "")
        )
    return saved
