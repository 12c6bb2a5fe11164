"""DDPG-based TDRA (Section III-B, Algorithm 1): the configuration and the agent's update.

Read top to bottom: the configuration (Table IV), the exploration noise, and the agent, whose
`DDPGAgent.update` is one step of Algorithm 1 as CleanRL's ddpg_continuous_action.py writes it.
The networks are in `drl.networks`, the replay buffer in `drl.buffer`, and the training loop,
its run directory and the greedy rollout in `drl.runs`.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass

import numpy as np
import torch
from torch.nn.functional import mse_loss

from drl.buffer import ReplayBatch
from drl.env import (
    DEFAULT_MAX_SLOTS,
    OBSERVATIONS,
    POWER_ACTIONS,
    SHIELDS,
    SILENCE_THRESHOLD,
    EnvConfig,
)
from drl.networks import (
    ACTORS,
    BACKWARDS,
    Critic,
    actor_action,
    flush_denormals,
    frozen,
    make_actor,
    polyak_update,
    start_worker_threads_flushing_denormals,
)

__all__ = ["REPLAY_ACTIONS", "DDPGAgent", "DDPGConfig", "noise_scale"]

REPLAY_ACTIONS = ("proposed", "executed")


# --- configuration ----------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class DDPGConfig:
    """Everything a training run is set up with; the defaults are Table IV where it has them.

    The environment's settings among them (`max_slots`, `random_layout`, `silence_threshold`,
    `shield`, `intervention_penalty`, `reward_shaping`, `power_action`, `observation`) reach its
    environments as one `drl.env.EnvConfig` (`env_config`), checked there.
    """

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
    twin_critic: bool = False
    """TD3's clipped double Q (Fujimoto et al., 2018), not the paper's: two critics, the target
    y from the smaller of their targets, the actor trained on the first."""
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
    shield: str = "safe"
    """The environment's safety layer (`drl.env.UavMecEnv`): "safe", every slot projected onto
    what P1 allows and a mission that ends with the users finishing locally; "none", the
    paper's unshielded environment."""
    replay_action: str = "proposed"
    """What the replay buffer stores as a(n) under the layer: "proposed", the actor's action
    (the layer is then part of the environment the critic learns), or "executed", the action
    the layer played (see docs/drl.md, "Learning under the layer")."""
    intervention_penalty: float = 0.0
    """Reward charged per change the layer makes (a user raised or silenced, a step moved)."""
    reward_shaping: bool | None = None
    """Under the layer, shape the reward by the potential -(the cost of finishing locally),
    discounted by `gamma` (`drl.env.UavMecEnv`'s `shaping_discount`; chosen, not the paper's:
    see docs/drl.md, "Learning under the layer"). None: on with the layer, off without it."""
    actor: str = "mlp"
    """The actor's architecture (`drl.networks.ACTORS`): "mlp", the paper's, or "user-set", a
    network equivariant in the users for the general observation (`UserSetActor`)."""
    power_action: str = "paper"
    """How a power action scales (`drl.env.POWER_ACTIONS`): "paper", a P_max, or "shifted",
    the range above the silence threshold onto (0, P_max] (the general policy's)."""
    observation: str = "paper"
    """What the agent observes (`drl.env.OBSERVATIONS`): "paper", Section III-B's observation,
    or "general", the layout-aware one (users, eavesdropper and jammer relative to the UAV) of
    the general policy."""
    initial_policy: str | None = None
    """A policy file (a run's or a clone's ``policy.pt`` / ``best_policy.pt``) whose actor
    starts this run's actor and target actor instead of a random initialisation: how the general
    policy's clone is fine-tuned. Its observation, actor and hidden sizes must be this run's."""
    critic_warmup_episodes: int = 0
    """Episodes at the start in which only the critic and its target learn (chosen, for a run
    from `initial_policy`: a fresh critic's gradient would first undo what the actor knows)."""
    clone_alpha: float | None = None
    """With `initial_policy`: keep the actor near the initial one as TD3+BC does (Fujimoto and
    Gu, 2021), its loss -lambda Q(s, mu(s)) + |mu(s) - mu_0(s)|^2 with lambda = alpha / mean |Q|
    and mu_0 the initial actor (frozen); None is DDPG's loss -Q."""
    validation_layouts: int = 0
    """With `random_layout` and the general observation: judge each checkpoint's greedy policy
    by its mean cost over this many fixed validation layouts (`drl.general.
    VALIDATION_LAYOUT_SEEDS`) instead of the scenario's own layout; 0 keeps the scenario's."""
    num_envs: int = 1
    """Environments stepped side by side (`drl.vector_env.UavMecVectorEnv`, chosen, not the
    paper's): each step collects one transition from each and makes one update, as
    stable-baselines3 and CleanRL do with vectorised environments. 1 is the paper's loop, step
    for step; more needs ``shield = "safe"``. The episodes are counted as they end, in any
    environment, and the noise of a step is that of the episodes ended before it."""
    backward: str = "manual"
    """Who forms the networks' gradients: "manual", their hand-written backward pass (faster),
    or "autograd", the reference (see `drl.networks`); the same to float rounding."""

    def __post_init__(self) -> None:
        for name in ("critic_warmup_episodes", "validation_layouts"):
            if getattr(self, name) < 0:
                raise ValueError(f"DDPGConfig.{name} = {getattr(self, name)!r}; allowed: >= 0")
        if self.clone_alpha is not None and not (
            self.initial_policy is not None and self.clone_alpha > 0.0
        ):
            raise ValueError(
                f"DDPGConfig.clone_alpha = {self.clone_alpha!r}; allowed: None, or > 0 with an "
                "initial_policy"
            )
        if self.validation_layouts and not (self.random_layout and self.observation == "general"):
            raise ValueError(
                "DDPGConfig.validation_layouts needs random_layout and the 'general' observation"
            )
        positive = (
            "episodes", "buffer_size", "batch_size", "checkpoint_every", "max_slots", "num_envs"
        )  # fmt: skip
        for name in positive:
            if getattr(self, name) < 1:
                raise ValueError(f"DDPGConfig.{name} = {getattr(self, name)!r}; allowed: >= 1")
        if not 0.0 < self.tau <= 1.0 or not 0.0 <= self.gamma <= 1.0:
            raise ValueError(f"DDPGConfig: tau = {self.tau!r} must be in (0, 1], gamma in [0, 1]")
        if self.batch_size > self.buffer_size:
            raise ValueError("DDPGConfig.batch_size must not exceed buffer_size")
        if self.shield not in SHIELDS:
            raise ValueError(f"DDPGConfig.shield = {self.shield!r}; allowed: {SHIELDS}")
        if self.replay_action not in REPLAY_ACTIONS:
            raise ValueError(
                f"DDPGConfig.replay_action = {self.replay_action!r}; allowed: {REPLAY_ACTIONS}"
            )
        if not self.intervention_penalty >= 0.0:
            raise ValueError(
                f"DDPGConfig.intervention_penalty = {self.intervention_penalty!r}; allowed: >= 0"
            )
        if self.num_envs > 1 and self.shield != "safe":
            raise ValueError(
                f"DDPGConfig.num_envs = {self.num_envs!r} needs shield = 'safe' (the vectorised "
                f"environment is the safety layer's batch); shield = {self.shield!r}"
            )
        if self.reward_shaping is None:
            object.__setattr__(self, "reward_shaping", self.shield == "safe")
        if self.reward_shaping and self.shield != "safe":
            raise ValueError("DDPGConfig.reward_shaping needs shield = 'safe'")
        if self.actor not in ACTORS:
            raise ValueError(f"DDPGConfig.actor = {self.actor!r}; allowed: {', '.join(ACTORS)}")
        if self.actor == "user-set" and self.observation != "general":
            raise ValueError("DDPGConfig.actor = 'user-set' reads the 'general' observation only")
        if self.power_action not in POWER_ACTIONS:
            raise ValueError(
                f"DDPGConfig.power_action = {self.power_action!r}; allowed: "
                f"{', '.join(POWER_ACTIONS)}"
            )
        if self.observation not in OBSERVATIONS:
            raise ValueError(
                f"DDPGConfig.observation = {self.observation!r}; allowed: {', '.join(OBSERVATIONS)}"
            )
        if self.backward not in BACKWARDS:
            raise ValueError(f"DDPGConfig.backward = {self.backward!r}; allowed: {BACKWARDS}")
        object.__setattr__(self, "hidden_sizes", tuple(int(n) for n in self.hidden_sizes))

    def env_config(self, random_layout: bool | None = None) -> EnvConfig:
        """The settings of the environments this run trains in (`random_layout` None: the run's
        own) or rolls its greedy policy out in (False: the scenario's layout, or one given at
        reset). A general policy's random layouts are drawn from
        `drl.general.FINE_TUNING_LAYOUT_SEEDS`; the shaping's discount is `gamma`."""
        from drl.general import FINE_TUNING_LAYOUT_SEEDS

        random_layout = self.random_layout if random_layout is None else random_layout
        general = random_layout and self.observation == "general"
        return EnvConfig(
            random_layout=random_layout,
            layout_seeds=FINE_TUNING_LAYOUT_SEEDS if general else None,
            max_slots=self.max_slots,
            silence_threshold=self.silence_threshold,
            power_action=self.power_action,
            shield=self.shield,
            intervention_penalty=self.intervention_penalty,
            shaping_discount=self.gamma if self.reward_shaping else None,
            observation=self.observation,
        )

    def to_dict(self) -> dict:
        """Plain values for JSON and checkpoints."""
        values = dataclasses.asdict(self)
        values["hidden_sizes"] = list(self.hidden_sizes)
        return values

    @classmethod
    def from_dict(cls, values: dict) -> DDPGConfig:
        """The inverse of `to_dict`; an unknown key is an error, a missing one takes its
        default (a run saved before the field existed ran with the default)."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown DDPGConfig field(s): {', '.join(unknown)}")
        # A run saved before the safety layer existed trained without it, and one saved before
        # the shaping existed without that.
        return cls(**{"shield": "none", "reward_shaping": False, **values})


def noise_scale(config: DDPGConfig, episode: int) -> float:
    """Standard deviation of the exploration noise N_n in an episode (0-based): it decays
    geometrically from `noise_start` to the floor `noise_end`."""
    return max(config.noise_end, config.noise_start * config.noise_decay**episode)


# --- the agent --------------------------------------------------------------------------------
class DDPGAgent:
    """Actor, critic, their target copies and Adam optimisers; acting and one update step.

    With `DDPGConfig.twin_critic`, a second critic (`critic2`) and its target join them, under
    the critic's optimiser.

    Parameters
    ----------
    observation_size, action_size : int
        2K + 13 and 3 + 2K.
    config : DDPGConfig
        Learning rates, tau, gamma, hidden sizes and device. The networks are initialised from
        torch's global generator: seed it first (`train` does).
    """

    def __init__(self, observation_size: int, action_size: int, config: DDPGConfig) -> None:
        start_worker_threads_flushing_denormals()
        self.config = config
        self.device = torch.device(config.device)
        sizes = (observation_size, action_size, config.hidden_sizes, config.backward)
        self.actor = make_actor(*sizes, architecture=config.actor).to(self.device)
        self.critic = Critic(*sizes).to(self.device)
        # Algorithm 1: theta^mu' <- theta^mu, theta^Q' <- theta^Q.
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        critics = [self.critic]
        # The actor the loss stays near with `clone_alpha` (`drl.runs.train` sets it from
        # `initial_policy`); None: DDPG's own loss.
        self.reference_actor: torch.nn.Module | None = None
        self.critic2 = self.critic2_target = None
        if config.twin_critic:
            self.critic2 = Critic(*sizes).to(self.device)
            self.critic2_target = copy.deepcopy(self.critic2).requires_grad_(False)
            critics.append(self.critic2)
        # Fused Adam: one kernel for all of a network's tensors.
        self.actor_optimizer = torch.optim.Adam(
            self.actor.parameters(), lr=config.actor_lr, fused=True
        )
        self.critic_optimizer = torch.optim.Adam(
            [p for critic in critics for p in critic.parameters()], lr=config.critic_lr, fused=True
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

    def explore_batch(self, observations: np.ndarray, noise_std: float, rng) -> np.ndarray:
        """`explore` for a batch of observations (N, ...) at once: (N, 3 + 2K) float32."""
        state = torch.as_tensor(observations, dtype=torch.float32, device=self.device)
        with torch.no_grad():
            greedy = self.actor(state).cpu().numpy()
        noise = rng.normal(0.0, noise_std, greedy.shape)
        return np.clip(greedy + noise, 0.0, 1.0).astype(np.float32)

    def update(
        self, batch: ReplayBatch, *, update_actor: bool = True
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One gradient step of the critic, then of the actor, then the soft target updates.

        Returns the critic's loss (with twin critics, the sum of both) and the actor's, as 0-d
        tensors, without a host sync. With `update_actor` False (the critic's warm-up) the actor
        and its target stay as they are; the actor's loss is still computed and returned.
        """
        c = self.config
        with flush_denormals():
            # Critic: minimise L = mean_i (y_i - Q(s_i, a_i))^2 (eq. (38) (loss)) with the target
            # y_i = r_i + beta Q'(s_{i+1}, mu'(s_{i+1})), not bootstrapped past a terminal state.
            with torch.no_grad():
                next_actions = self.actor_target(batch.next_observations)
                next_value = self.critic_target(batch.next_observations, next_actions)
                if self.critic2 is not None:  # clipped double Q: the smaller target value
                    next_value2 = self.critic2_target(batch.next_observations, next_actions)
                    next_value = torch.minimum(next_value, next_value2)
                target = batch.rewards + c.gamma * (1.0 - batch.terminated) * next_value
            critic_loss = mse_loss(self.critic(batch.observations, batch.actions), target)
            if self.critic2 is not None:
                critic_loss = critic_loss + mse_loss(
                    self.critic2(batch.observations, batch.actions), target
                )
            self.critic_optimizer.zero_grad()
            critic_loss.backward()
            self.critic_optimizer.step()

            # Actor: ascend J = mean_i Q(s_i, mu(s_i)) (eq. (37) (policygradient)): the gradient is
            # dQ/da at a = mu(s), passed back through the actor. The critic's own weights get
            # no gradient here.
            with frozen(self.critic):
                proposed = self.actor(batch.observations)
                value = self.critic(batch.observations, proposed)
                if self.reference_actor is None:
                    actor_loss = -value.mean()
                else:  # TD3+BC's loss around the initial actor (DDPGConfig.clone_alpha)
                    with torch.no_grad():
                        anchor = self.reference_actor(batch.observations)
                    scale = c.clone_alpha / value.abs().mean().detach().clamp(min=1e-12)
                    actor_loss = -scale * value.mean() + mse_loss(proposed, anchor)
            if update_actor:
                self.actor_optimizer.zero_grad()
                actor_loss.backward()
                self.actor_optimizer.step()

            # Targets: eqs. (40a) (target critic weight) and (40b) (target actor weight).
            polyak_update(self.critic.parameters(), self.critic_target.parameters(), c.tau)
            if self.critic2 is not None:
                polyak_update(self.critic2.parameters(), self.critic2_target.parameters(), c.tau)
            if update_actor:
                polyak_update(self.actor.parameters(), self.actor_target.parameters(), c.tau)
        return critic_loss.detach(), actor_loss.detach()

    def networks(self) -> dict[str, torch.nn.Module]:
        """The networks by their names in `state_dict`."""
        names = ["actor", "critic", "actor_target", "critic_target"]
        if self.critic2 is not None:
            names += ["critic2", "critic2_target"]
        return {name: getattr(self, name) for name in names}

    def state_dict(self) -> dict:
        return {
            **{name: net.state_dict() for name, net in self.networks().items()},
            "actor_optimizer": self.actor_optimizer.state_dict(),
            "critic_optimizer": self.critic_optimizer.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        for name, net in self.networks().items():
            net.load_state_dict(state[name])
        self.actor_optimizer.load_state_dict(state["actor_optimizer"])
        self.critic_optimizer.load_state_dict(state["critic_optimizer"])
