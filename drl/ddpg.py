"""DDPG-based TDRA (Section III-B, Algorithm 1): the agent, its training loop and its runs.

Read top to bottom: the configuration (Table IV), the networks, the replay buffer, the agent's
update, the training loop (collect, store, update, log, checkpoint) and the greedy rollout that
turns a trained actor into a plan.

    from drl.ddpg import DDPGConfig, train, load_agent, greedy_plan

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

import contextlib
import copy
import csv
import dataclasses
import itertools
import json
import math
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from drl.env import DEFAULT_MAX_SLOTS, SILENCE_THRESHOLD, UavMecEnv, action_size, observation_size
from model.atomic import atomic_path, atomic_write_text
from model.evaluate import VIOLATION_KINDS, Evaluation
from model.plan import Plan
from model.scenario import Scenario
from model.scenario_file import save_scenario

__all__ = [
    "MLP",
    "DDPGAgent",
    "DDPGConfig",
    "ReplayBatch",
    "ReplayBuffer",
    "TrainedAgent",
    "TrainingDivergedError",
    "TrainingRun",
    "greedy_episode",
    "greedy_plan",
    "load_agent",
    "noise_scale",
    "polyak_update",
    "train",
]

CHECKPOINT_FILE = "checkpoint.pt"
POLICY_FILE = "policy.pt"
LOG_FILE = "log.csv"
GREEDY_LOG_FILE = "greedy.csv"
CHECKPOINT_FORMAT = 1


# --- configuration ----------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class DDPGConfig:
    """Everything a training run is set up with; the defaults are Table IV where it has them."""

    episodes: int = 1000
    """Total training episodes M_ep (Table IV)."""
    buffer_size: int = 10_000
    """Replay memory capacity M_r (Table IV); the oldest experience goes first."""
    batch_size: int = 128
    """Mini-batch size M_b (Table IV)."""
    actor_lr: float = 1e-4
    """Adam learning rate of the actor (Table IV)."""
    critic_lr: float = 6e-4
    """Adam learning rate of the critic (Table IV)."""
    tau: float = 0.001
    """Soft-update rate of the target networks (Table IV)."""
    gamma: float = 0.99
    """Discount factor beta (Table IV)."""
    hidden_sizes: tuple[int, ...] = (64, 128, 256, 256, 128, 64)
    """Hidden layers of the actor and of the critic (Section IV-A)."""
    noise_start: float = 0.3
    """Standard deviation of the Gaussian exploration noise in the first episode (chosen: the
    paper says only that the noise decreases). Actions live in [0, 1]."""
    noise_decay: float = 0.995
    """Factor on the noise's standard deviation per episode (chosen: 0.3 falls to 0.02 after
    540 episodes of the paper's 1000)."""
    noise_end: float = 0.02
    """Floor of the noise's standard deviation (chosen)."""
    learning_starts: int = 128
    """Transitions stored before the first update (chosen: one mini-batch)."""
    max_slots: int = DEFAULT_MAX_SLOTS
    """Time limit of an episode, in slots (see `drl.env.DEFAULT_MAX_SLOTS`)."""
    random_layout: bool = False
    """Draw a new user layout every episode instead of the scenario's."""
    silence_threshold: float = SILENCE_THRESHOLD
    """Power actions below it are silence (see `drl.env.SILENCE_THRESHOLD`)."""
    checkpoint_every: int = 10
    """Episodes between checkpoints; an interrupted run loses at most this many."""
    seed: int = 0
    """Seed of the networks' initialisation, the noise, the replay sampling and the layouts."""
    device: str = "cpu"
    """Torch device of the networks and the replay buffer ("cpu" or "cuda")."""

    def __post_init__(self) -> None:
        positive = ("episodes", "buffer_size", "batch_size", "checkpoint_every", "max_slots")
        for name in positive:
            if getattr(self, name) < 1:
                raise ValueError(f"DDPGConfig.{name} = {getattr(self, name)!r}; allowed: >= 1")
        if not 0.0 < self.tau <= 1.0 or not 0.0 <= self.gamma <= 1.0:
            raise ValueError(f"DDPGConfig: tau = {self.tau!r} must be in (0, 1], gamma in [0, 1]")
        if self.batch_size > self.buffer_size:
            raise ValueError("DDPGConfig.batch_size must not exceed buffer_size")
        object.__setattr__(self, "hidden_sizes", tuple(int(n) for n in self.hidden_sizes))

    def to_dict(self) -> dict:
        """Plain values for JSON and checkpoints."""
        values = dataclasses.asdict(self)
        values["hidden_sizes"] = list(self.hidden_sizes)
        return values

    @classmethod
    def from_dict(cls, values: dict) -> DDPGConfig:
        """The inverse of `to_dict`; an unknown key is an error."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown DDPGConfig field(s): {', '.join(unknown)}")
        return cls(**values)


def noise_scale(config: DDPGConfig, episode: int) -> float:
    """Standard deviation of the exploration noise N_n in an episode (0-based): it decays
    geometrically from `noise_start` to the floor `noise_end`."""
    return max(config.noise_end, config.noise_start * config.noise_decay**episode)


# --- networks ---------------------------------------------------------------------------------
# ReLU's own backward kernel (what autograd runs for it): passes the gradient where the output > 0.
_relu_backward = torch.ops.aten.threshold_backward


class MLP(nn.Module):
    """Fully connected layers with ReLU between them, and their backward pass written out.

    `forward` is the usual one and autograd works through it. The update does without autograd:
    `forward` can keep each layer's input (``kept``) and `backward` then forms the gradients by
    the chain rule, for y = x W^T + b: dL/dW = delta^T x, dL/db = sum_i delta_i, dL/dx = delta W,
    and a ReLU passes delta where its output is positive. Writing them straight into a gradient
    allocated once skips autograd's graph bookkeeping (a fifth of an update's time on the CPU,
    benchmarks/bench_ddpg.py); tests/test_ddpg.py checks the gradients against autograd's.

    Every weight and bias lives in one flat parameter, `flat` (the layers' tensors are views of
    it), so that Adam and the soft update handle one tensor per network, not two per layer.
    The layers are initialised as `torch.nn.Linear` initialises them.

    Parameters
    ----------
    sizes : sequence of int
        Input size, hidden sizes and output size.
    sigmoid_output : bool
        Squash the output into (0, 1) (the actor); a linear output otherwise (the critic).
    """

    def __init__(self, sizes: Iterable[int], *, sigmoid_output: bool = False) -> None:
        super().__init__()
        layers = [nn.Linear(n_in, n_out) for n_in, n_out in itertools.pairwise(list(sizes))]
        self.shapes = [(layer.out_features, layer.in_features) for layer in layers]
        self.flat = nn.Parameter(
            torch.cat([p.detach().reshape(-1) for layer in layers for p in layer.parameters()])
        )
        self.sigmoid_output = sigmoid_output
        self._views: dict[str, tuple[int, list]] = {}

    @property
    def input_size(self) -> int:
        return self.shapes[0][1]

    @property
    def output_size(self) -> int:
        return self.shapes[-1][0]

    def _layers(self, flat: torch.Tensor, name: str) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """(weight, bias) of each layer as views of `flat`, cached until `flat` moves."""
        cached = self._views.get(name)
        if cached is None or cached[0] != flat.data_ptr():
            sizes = [n for out, inp in self.shapes for n in (out * inp, out)]
            pieces = flat.split(sizes)
            views = [
                (pieces[2 * i].view(shape), pieces[2 * i + 1])
                for i, shape in enumerate(self.shapes)
            ]
            cached = self._views[name] = (flat.data_ptr(), views)
        return cached[1]

    def forward(self, x: torch.Tensor, kept: list | None = None) -> torch.Tensor:
        """The network's output; with a list `kept`, also append what `backward` needs."""
        layers = self._layers(self.flat, "parameters")
        last = len(layers) - 1
        for i, (weight, bias) in enumerate(layers):
            if kept is not None:
                kept.append(x)
            x = torch.addmm(bias, x, weight.t())
            if i < last:
                x = x.relu_()  # in place on the fresh product, which nothing else holds
        if self.sigmoid_output:
            x = torch.sigmoid(x)
            if kept is not None:
                kept.append(x)
        return x

    @torch.no_grad()
    def backward(
        self,
        grad_output: torch.Tensor,
        kept: list,
        *,
        parameter_grads: bool = True,
        input_grad: bool = False,
    ) -> torch.Tensor | None:
        """Back-propagate dL/d(output) through the layers of the `forward` that filled `kept`.

        Parameters
        ----------
        grad_output : torch.Tensor
            (B, output_size) gradient of the loss with respect to the output.
        kept : list
            Filled by `forward(x, kept)`.
        parameter_grads : bool
            Write dL/d(flat) into ``flat.grad`` (overwritten, not summed).
        input_grad : bool
            Return dL/dx, (B, input_size); None otherwise.
        """
        if parameter_grads and self.flat.grad is None:
            self.flat.grad = torch.zeros_like(self.flat)
        layers = self._layers(self.flat, "parameters")
        grads = self._layers(self.flat.grad, "gradients") if parameter_grads else None
        delta = grad_output
        if self.sigmoid_output:
            output = kept[-1]
            delta = delta * output * (1.0 - output)  # d sigmoid(z)/dz = s (1 - s)
        for i in range(len(layers) - 1, -1, -1):
            weight, layer_input = layers[i][0], kept[i]
            if grads is not None:
                weight_grad, bias_grad = grads[i]
                torch.mm(delta.t(), layer_input, out=weight_grad)
                torch.sum(delta, dim=0, out=bias_grad)
            if i > 0:
                delta = _relu_backward(torch.mm(delta, weight), layer_input, 0.0)
            elif input_grad:
                return torch.mm(delta, weight)
        return None


@torch.no_grad()
def actor_action(actor: MLP, observation: np.ndarray, device) -> np.ndarray:
    """mu(s) for one observation: the greedy action, float32 in [0, 1]."""
    state = torch.as_tensor(observation, dtype=torch.float32, device=device).unsqueeze(0)
    return actor(state)[0].cpu().numpy()


def make_actor(observation_size_: int, action_size_: int, hidden_sizes) -> MLP:
    """mu(s; theta^mu): the state's 2K + 13 entries in, 3 + 2K actions in [0, 1] out (sigmoid)."""
    return MLP([observation_size_, *hidden_sizes, action_size_], sigmoid_output=True)


class Critic(nn.Module):
    """Q(s, a; theta^Q): the state and the action, 4K + 16 entries, in; one value out."""

    def __init__(self, observation_size_: int, action_size_: int, hidden_sizes) -> None:
        super().__init__()
        self.observation_size = observation_size_
        self.net = MLP([observation_size_ + action_size_, *hidden_sizes, 1])

    def forward(self, observations, actions, kept: list | None = None) -> torch.Tensor:
        return self.net(torch.cat([observations, actions], dim=1), kept)

    def backward(self, grad_value: torch.Tensor, kept: list) -> None:
        """Gradients of the critic's own parameters from dL/dQ."""
        self.net.backward(grad_value, kept)

    def action_gradient(self, grad_value: torch.Tensor, kept: list) -> torch.Tensor:
        """dL/da from dL/dQ, the critic's parameters untouched (the actor's chain rule)."""
        grad_input = self.net.backward(grad_value, kept, parameter_grads=False, input_grad=True)
        return grad_input[:, self.observation_size :]


def polyak_update(params: Iterable[torch.Tensor], target_params: Iterable[torch.Tensor], tau):
    """Soft update theta' <- tau theta + (1 - tau) theta', eq. (target critic weight) and
    (target actor weight)."""
    with torch.no_grad():
        for param, target in zip(params, target_params, strict=True):
            target.lerp_(param, tau)


@contextlib.contextmanager
def flush_denormals():
    """Treat subnormal floats as zero inside the block (this thread), then restore the default.

    Adam's moment estimates of weights whose gradient is zero (a dead ReLU) decay towards zero
    and become subnormal, which the CPU computes on a slow path: measured, Adam's fused kernel
    took 10x longer. Flushing them changes values below 1.2e-38 only. The environment's physics
    runs outside the block, in full IEEE arithmetic.
    """
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


def start_worker_threads_flushing_denormals() -> None:
    """Start torch's intra-op worker threads with subnormals flushed, for good.

    `flush_denormals` sets the calling thread only, but a new thread takes its floating-point
    mode from the thread that starts it, and torch starts its workers at the first parallel
    operation of the process and keeps them. Started here, inside the flush, they flush from
    then on (they run torch's kernels only; numpy's physics stays on the calling thread).
    Where the workers already run, this changes nothing: with two threads their share of the
    update then stays on the slow path (measured: 3.8 ms rising to 5.1 ms per update).
    """
    with flush_denormals():
        torch.ones(1 << 17).mul_(2.0)  # large enough to be split over the threads


# --- replay buffer ----------------------------------------------------------------------------
class ReplayBatch(NamedTuple):
    """A mini-batch of experience (s_i, a_i, r_i, s_{i+1}) with the end-of-episode flag."""

    observations: torch.Tensor  # (B, 2K + 13)
    actions: torch.Tensor  # (B, 3 + 2K), as executed (noise added, clipped)
    rewards: torch.Tensor  # (B, 1)
    next_observations: torch.Tensor  # (B, 2K + 13)
    terminated: torch.Tensor  # (B, 1) 1.0 where s_{i+1} ends the mission: no bootstrapping


class ReplayBuffer:
    """Experience memory B of fixed capacity M_r, preallocated; the oldest goes first.

    A truncated episode (the time limit) is stored as not terminated, so that its last
    transition still bootstraps from s_{i+1}: the mission did not end there.

    Parameters
    ----------
    capacity : int
        M_r, the most transitions held.
    observation_size_, action_size_ : int
        Sizes of s and a.
    rng : numpy.random.Generator
        The only source of the sampling's randomness.
    device : str or torch.device
        Where the memory lives (the networks' device).
    """

    def __init__(self, capacity, observation_size_, action_size_, rng, device="cpu") -> None:
        self.capacity = int(capacity)
        self.rng = rng
        self.device = torch.device(device)
        self.observations = torch.zeros(capacity, observation_size_, device=self.device)
        self.actions = torch.zeros(capacity, action_size_, device=self.device)
        self.rewards = torch.zeros(capacity, 1, device=self.device)
        self.next_observations = torch.zeros(capacity, observation_size_, device=self.device)
        self.terminated = torch.zeros(capacity, 1, device=self.device)
        self.position = 0  # where the next transition goes
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(self, observation, action, reward: float, next_observation, terminated: bool):
        """Store one transition (numpy arrays from the environment and the agent)."""
        i = self.position
        self.observations[i] = torch.from_numpy(observation)
        self.actions[i] = torch.from_numpy(action)
        self.rewards[i] = reward
        self.next_observations[i] = torch.from_numpy(next_observation)
        self.terminated[i] = float(terminated)
        self.position = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int) -> ReplayBatch:
        """A mini-batch drawn uniformly, with replacement, from the stored transitions."""
        indices = torch.from_numpy(self.rng.integers(0, self.size, batch_size)).to(self.device)
        return ReplayBatch(
            self.observations.index_select(0, indices),
            self.actions.index_select(0, indices),
            self.rewards.index_select(0, indices),
            self.next_observations.index_select(0, indices),
            self.terminated.index_select(0, indices),
        )

    def state_dict(self) -> dict:
        """The stored transitions (only the filled rows) and the write position."""
        rows = slice(0, self.size)
        return {
            "observations": self.observations[rows].cpu(),
            "actions": self.actions[rows].cpu(),
            "rewards": self.rewards[rows].cpu(),
            "next_observations": self.next_observations[rows].cpu(),
            "terminated": self.terminated[rows].cpu(),
            "position": self.position,
        }

    def load_state_dict(self, state: dict) -> None:
        size = state["rewards"].shape[0]
        if size > self.capacity:
            raise ValueError(f"replay buffer holds {size} transitions; capacity {self.capacity}")
        for name in ("observations", "actions", "rewards", "next_observations", "terminated"):
            getattr(self, name)[:size] = state[name].to(self.device)
        self.size = size
        self.position = int(state["position"])


# --- the agent --------------------------------------------------------------------------------
class DDPGAgent:
    """Actor, critic, their target copies and Adam optimisers; acting and one update step.

    Parameters
    ----------
    observation_size_, action_size_ : int
        2K + 13 and 3 + 2K.
    config : DDPGConfig
        Learning rates, tau, gamma, hidden sizes and device. The networks are initialised from
        torch's global generator: seed it first (`train` does).
    """

    def __init__(self, observation_size_: int, action_size_: int, config: DDPGConfig) -> None:
        start_worker_threads_flushing_denormals()
        self.config = config
        self.device = torch.device(config.device)
        self.actor = make_actor(observation_size_, action_size_, config.hidden_sizes)
        self.critic = Critic(observation_size_, action_size_, config.hidden_sizes)
        self.actor.to(self.device)
        self.critic.to(self.device)
        # Algorithm 1: theta^mu' <- theta^mu, theta^Q' <- theta^Q.
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        # Fused Adam: one kernel for all of a network's tensors.
        self.actor_optimizer = torch.optim.Adam(
            self.actor.parameters(), lr=config.actor_lr, fused=True
        )
        self.critic_optimizer = torch.optim.Adam(
            self.critic.parameters(), lr=config.critic_lr, fused=True
        )

    def greedy_action(self, observation: np.ndarray) -> np.ndarray:
        """mu(s): the actor's action for one observation, float32 in [0, 1]."""
        return actor_action(self.actor, observation, self.device)

    def explore(self, observation: np.ndarray, noise_std: float, rng) -> np.ndarray:
        """a(n) = mu(s(n)) + N_n, clipped to [0, 1] (Section III-B), with Gaussian N_n.

        Parameters
        ----------
        observation : numpy.ndarray
            s(n), float32.
        noise_std : float
            Standard deviation of N_n (`noise_scale`).
        rng : numpy.random.Generator
            The noise's only source of randomness.
        """
        noise = rng.normal(0.0, noise_std, self.actor.output_size)
        return np.clip(self.greedy_action(observation) + noise, 0.0, 1.0).astype(np.float32)

    @torch.no_grad()
    def update(self, batch: ReplayBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """One gradient step of the critic, then of the actor, then the soft target updates.

        The gradients are formed by `MLP.backward` (see its docstring for why not autograd).
        Returns the critic's and the actor's loss as 0-d tensors, without a host sync.
        """
        c = self.config
        batch_size = batch.rewards.shape[0]
        with flush_denormals():
            # Critic: minimise L = mean_i (y_i - Q(s_i, a_i))^2 (eq. (loss)) with the target
            # y_i = r_i + beta Q'(s_{i+1}, mu'(s_{i+1})), not bootstrapped past a terminal state.
            next_value = self.critic_target(
                batch.next_observations, self.actor_target(batch.next_observations)
            )
            target = batch.rewards + c.gamma * (1.0 - batch.terminated) * next_value
            kept: list[torch.Tensor] = []
            error = self.critic(batch.observations, batch.actions, kept) - target
            critic_loss = error.square().mean()
            self.critic.backward(error * (2.0 / batch_size), kept)  # dL/dQ
            self.critic_optimizer.step()

            # Actor: ascend J = mean_i Q(s_i, mu(s_i)) (eq. (policygradient)): the gradient is
            # dQ/da at a = mu(s), passed back through the actor. The critic's own weights get
            # no gradient here.
            actor_kept: list[torch.Tensor] = []
            kept = []
            action = self.actor(batch.observations, actor_kept)
            value = self.critic(batch.observations, action, kept)
            actor_loss = -value.mean()
            grad_action = self.critic.action_gradient(
                torch.full_like(value, -1.0 / batch_size), kept
            )
            self.actor.backward(grad_action, actor_kept)
            self.actor_optimizer.step()

            # Targets: eq. (target critic weight) and (target actor weight).
            polyak_update(self.critic.parameters(), self.critic_target.parameters(), c.tau)
            polyak_update(self.actor.parameters(), self.actor_target.parameters(), c.tau)
        return critic_loss, actor_loss

    def state_dict(self) -> dict:
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "actor_optimizer": self.actor_optimizer.state_dict(),
            "critic_optimizer": self.critic_optimizer.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        for name in ("actor", "critic", "actor_target", "critic_target"):
            getattr(self, name).load_state_dict(state[name])
        self.actor_optimizer.load_state_dict(state["actor_optimizer"])
        self.critic_optimizer.load_state_dict(state["critic_optimizer"])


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
    except Exception as error:  # torch raises many kinds for a file that is not its own
        raise ValueError(
            f"{path} is not a uavmec DDPG checkpoint: torch cannot read it "
            f"({type(error).__name__}: {error})"
        ) from None
    if not isinstance(saved, dict) or saved.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not a uavmec DDPG checkpoint (format {CHECKPOINT_FORMAT})")
    return saved


def load_agent(path, device: str = "cpu") -> TrainedAgent:
    """The actor of a run: a ``policy.pt`` or ``checkpoint.pt`` file, or a run directory.

    Parameters
    ----------
    path : str or Path
        A ``*.pt`` file written by `train`, or the run directory (its ``policy.pt``).
    device : str
        Where to put the actor.
    """
    path = Path(path)
    if path.is_dir():
        path = path / POLICY_FILE
    saved = read_saved(path, device)
    config = dataclasses.replace(DDPGConfig.from_dict(saved["config"]), device=device)
    scenario = Scenario(**saved["scenario"])
    k = scenario.num_users
    actor = make_actor(observation_size(k), action_size(k), config.hidden_sizes).to(device)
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
    expected = agent.actor.input_size
    if observation_size(scenario.num_users) != expected:
        raise ValueError(
            f"the agent was trained for {(expected - 13) // 2} users; the scenario has "
            f"K = {scenario.num_users}"
        )
    config = agent.config
    env = UavMecEnv(
        scenario,
        scheme,
        max_slots=config.max_slots,
        silence_threshold=config.silence_threshold,
    )
    options = None if users_xy_m is None else {"users_xy_m": users_xy_m}
    observation, _ = env.reset(options=options)
    while True:
        observation, _, terminated, truncated, _ = env.step(agent.greedy_action(observation))
        if terminated or truncated:
            break
    return GreedyEpisode(
        env.export_plan(), env.episode_evaluation(), env.episode_scenario, terminated
    )


def greedy_plan(
    agent, scenario: Scenario | None = None, scheme: str | None = None, *, users_xy_m=None
) -> Plan:
    """The greedy policy's episode as a plan (see `greedy_episode`); judge it with `evaluate`."""
    return greedy_episode(agent, scenario, scheme, users_xy_m=users_xy_m).plan


# --- training ---------------------------------------------------------------------------------
class TrainingDivergedError(RuntimeError):
    """A loss or a return became NaN or infinite; the run stopped, its last checkpoint kept."""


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

    def __init__(self, path, columns) -> None:
        self.path = Path(path)
        self.columns = tuple(columns)
        self.rows: list[dict] = []

    def load(self, up_to_episode: int) -> None:
        """Read the log of a resumed run, keeping the rows of episodes <= `up_to_episode`."""
        if self.path.exists():
            with open(self.path, newline="", encoding="utf-8") as handle:
                rows = list(csv.DictReader(handle))
            self.rows = [row for row in rows if int(row["episode"]) <= up_to_episode]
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


def _figures(evaluation: Evaluation, terminated: bool) -> dict:
    """The `_FIGURE_COLUMNS` of an episode; floats written so that they read back exactly."""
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
    figures.update(steps=evaluation.num_slots, end=end)
    return figures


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


def run_settings(out_dir) -> tuple[Scenario, str, DDPGConfig]:
    """The scenario, scheme and configuration of the run in `out_dir` (from its checkpoint)."""
    path = Path(out_dir) / CHECKPOINT_FILE
    if not path.exists():
        raise FileNotFoundError(f"{out_dir}: no {CHECKPOINT_FILE} to resume from")
    saved = read_saved(path, "cpu")
    return Scenario(**saved["scenario"]), saved["scheme"], DDPGConfig.from_dict(saved["config"])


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
        The run directory (created). A new run refuses a directory that holds one.
    resume : bool
        Continue the run in `out_dir` from its checkpoint: the episode counter, the logs (cut
        back to the checkpoint's episode), networks, optimisers, replay buffer and every random
        state. Its scenario, scheme and configuration must be the run's, except `episodes`
        (to extend or shorten the run) and `device`.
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
    env = UavMecEnv(
        scenario,
        scheme,
        random_layout=config.random_layout,
        max_slots=config.max_slots,
        silence_threshold=config.silence_threshold,
    )
    # Every random stream comes from the seed: torch's for the networks' initialisation, and
    # one numpy generator each for the noise, the replay sampling and the environment.
    torch.manual_seed(config.seed)
    noise_seed, replay_seed, env_seed = np.random.SeedSequence(config.seed).spawn(3)
    noise_rng = np.random.default_rng(noise_seed)
    env.np_random = np.random.default_rng(env_seed)
    agent = DDPGAgent(observation_size(k), action_size(k), config)
    buffer = ReplayBuffer(
        config.buffer_size,
        observation_size(k),
        action_size(k),
        np.random.default_rng(replay_seed),
        config.device,
    )
    episodes_done, steps, wall_time_s = 0, 0, 0.0
    if resume:
        if not checkpoint_path.exists():
            raise FileNotFoundError(f"{out}: no {CHECKPOINT_FILE} to resume from")
        saved = read_saved(checkpoint_path, config.device)
        _check_same_run(saved, scenario, scheme, config)
        agent.load_state_dict(saved["agent"])
        buffer.load_state_dict(saved["replay_buffer"])
        noise_rng.bit_generator.state = saved["rng"]["noise"]
        buffer.rng.bit_generator.state = saved["rng"]["replay"]
        env.np_random.bit_generator.state = saved["rng"]["env"]
        torch.set_rng_state(saved["rng"]["torch"])
        episodes_done, steps = int(saved["episodes"]), int(saved["steps"])
        wall_time_s = float(saved["wall_time_s"])
        log.load(up_to_episode=episodes_done)
        greedy_log.load(up_to_episode=episodes_done)
    else:
        if checkpoint_path.exists() or log.path.exists():
            raise FileExistsError(
                f"{out} holds a run; resume it (--resume) or choose another directory"
            )
        out.mkdir(parents=True, exist_ok=True)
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
                "env": env.np_random.bit_generator.state,
                "torch": torch.get_rng_state(),
            },
            counters={"episodes": episodes_done, "steps": steps, "wall_time_s": wall_time_s},
            scenario=scenario,
            scheme=scheme,
            config=config,
        )
        # On its own environment and the scenario's layout: no random stream is touched.
        greedy = greedy_episode(agent, scenario, scheme)
        greedy_log.append(
            {"episode": episodes_done, **_figures(greedy.evaluation, greedy.terminated)}
        )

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
    for episode in range(episodes_done, config.episodes):
        noise_std = noise_scale(config, episode)
        observation, _ = env.reset()
        episode_return = 0.0
        clipped_altitude = clipped_area = 0
        critic_loss_sum, actor_loss_sum, updates = zero.clone(), zero.clone(), 0
        while True:
            # Collect: a(n) = mu(s(n)) + N_n, clipped to [0, 1], played for one slot.
            action = agent.explore(observation, noise_std, noise_rng)
            next_observation, reward, terminated, truncated, info = env.step(action)
            # Store (s(n), a(n), r(n), s(n+1)); a time limit is not a terminal state.
            buffer.add(observation, action, reward, next_observation, terminated)
            # Update the critic, the actor and the targets on a random mini-batch.
            if len(buffer) >= config.learning_starts:
                critic_loss, actor_loss = agent.update(buffer.sample(config.batch_size))
                critic_loss_sum += critic_loss
                actor_loss_sum += actor_loss
                updates += 1
            episode_return += reward
            clipped_altitude += info["clipped_altitude"]
            clipped_area += info["clipped_area"]
            observation = next_observation
            if terminated or truncated:
                break

        # Check: the losses cross to the host once per episode, not once per step.
        critic_loss_mean, actor_loss_mean = (
            torch.stack([critic_loss_sum, actor_loss_sum]) / max(updates, 1)
        ).tolist()
        if not all(map(math.isfinite, (critic_loss_mean, actor_loss_mean, episode_return))):
            kept = (
                f"{checkpoint_path} keeps episode {episodes_done}"
                if checkpoint_path.exists()
                else "no checkpoint was written yet"
            )
            raise TrainingDivergedError(
                f"training diverged in episode {episode + 1}: critic loss {critic_loss_mean}, "
                f"actor loss {actor_loss_mean}, return {episode_return}; the run stopped and "
                f"{kept}. Lower the learning rates or check the rewards."
            )

        # Log the episode as `evaluate` judges its plan.
        evaluation = env.episode_evaluation()
        episodes_done = episode + 1
        steps += evaluation.num_slots
        wall_time_s = time.perf_counter() - started
        row = {
            "episode": episodes_done,
            "return": repr(episode_return),
            **_figures(evaluation, terminated),
            "clipped_altitude": clipped_altitude,
            "clipped_area": clipped_area,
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
    bar.close()
    return TrainingRun(out, episodes_done, steps, load_agent(out / POLICY_FILE, config.device))


def _save(out: Path, *, agent, buffer, rng, counters, scenario, scheme, config) -> None:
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
    }
    with atomic_path(out / CHECKPOINT_FILE) as temporary:
        torch.save(checkpoint, temporary)
    with atomic_path(out / POLICY_FILE) as temporary:
        torch.save({**common, "actor": agent.actor.state_dict()}, temporary)


def _check_same_run(saved: dict, scenario: Scenario, scheme: str, config: DDPGConfig) -> None:
    """A resumed run must be the run it continues (its total episodes and device may change)."""
    differences = []
    if saved["scheme"] != scheme:
        differences.append(f"scheme {saved['scheme']!r}, not {scheme!r}")
    if Scenario(**saved["scenario"]) != scenario:
        differences.append("another scenario")
    free = ("episodes", "device")
    settled = {key: v for key, v in saved["config"].items() if key not in free}
    wanted = {key: v for key, v in config.to_dict().items() if key not in free}
    differences += [
        f"{key} = {settled[key]!r}, not {wanted[key]!r}"
        for key in settled
        if settled[key] != wanted[key]
    ]
    if differences:
        raise ValueError("cannot resume: the run was trained with " + "; ".join(differences))
