"""The MDP of Section III-A as a gymnasium environment over the shared model.

Every slot is one call of `model.transition.slot_transition`; the environment scales the agent's
action into a decision, keeps the UAV inside its flight box, forms the observation and the reward,
and keeps the episode's slots so that it can hand the episode over as a `model.plan.Plan` and
report the episode's figures with `model.evaluate.summarize`, exactly as `evaluate` judges that
plan. It computes no physics of its own.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import types
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from model.channel import ground_to_air_gain
from model.constraints import CONSTRAINTS, SlotViolations
from model.evaluate import Evaluation, Rollout, summarize
from model.geometry import spherical_step_inverse, spherical_step_m
from model.plan import Plan
from model.rates import rate_bps, uav_sinr
from model.scenario import Scenario, random_users
from model.transition import (
    SlotFlows,
    SlotState,
    check_scheme,
    initial_state,
    positions_of,
    slot_transition,
    time_share,
)
from solvers.safety import LocalTail, local_tail, local_tail_cost, shield_decision

__all__ = [
    "DEFAULT_MAX_SLOTS",
    "ENV_ID",
    "OBSERVATIONS",
    "POWER_ACTIONS",
    "SHIELDS",
    "SILENCE_THRESHOLD",
    "ActionSlices",
    "EnvConfig",
    "GeneralObservationSlices",
    "ObservationSlices",
    "UavMecEnv",
    "action_size",
    "observation_size",
    "observation_slices",
]

ENV_ID = "uavmec/UavMec-v0"

# "safe": the safety layer of `solvers.safety` between the action and the model, and a mission
# that ends with the users finishing locally; "none": the paper's environment, unshielded.
SHIELDS = ("safe", "none")

# The time limit of an episode. The energy budget lasts at most ~318 slots (20 kJ at the most
# economical 126 W), so at the defaults an episode ends by termination; the limit is a safety net
# for other scenarios and the way to get short episodes.
DEFAULT_MAX_SLOTS = 400

# docs/model.md rule 2: a sigmoid never gives exactly 0, so a power action below this fraction of
# the range (p_k < 0.1 P_max = 10 mW at the defaults) is silence, p_k = 0. A user 100 m below the
# UAV still reaches ~10 Mbit/s at 10 mW, so the dead zone costs the policy no useful power level.
SILENCE_THRESHOLD = 0.1

# Section III's dimension expansion: q_S = (x, y, z) is repeated cyclically to 8 entries
# (x, y, z, x, y, z, x, y) and E_S to 5, so that the UAV's state is not outweighed by the 2K user
# entries in the first layer. Repetition adds no information the paper does not give.
POSITION_EXPANSION = (0, 1, 2, 0, 1, 2, 0, 1)
ENERGY_EXPANSION = 5

# How a power action above the silence threshold t becomes a power (see `UavMecEnv`): a P_max,
# the paper's, or (a - t) / (1 - t) P_max, which gives every power in (0, P_max] an action.
POWER_ACTIONS = ("paper", "shifted")

# The UAV's own decisions, first in the action, each scaled to its range in `UavMecEnv`.
MOTION_ACTIONS = ("speed", "polar_angle", "azimuth")


@dataclass(frozen=True)
class ObservationSlices:
    """Where each part of the observation lies for K users: the table in `UavMecEnv`.

    ``ObservationSlices.of(k)`` gives the slices; `num_users` inverts `size` (a saved actor's
    input size gives its K).
    """

    position: slice
    """q_S(n), expanded by `POSITION_EXPANSION`."""
    energy: slice
    """E_S(n) - E_S^min, repeated `ENERGY_EXPANSION` times."""
    secrecy: slice
    """R^sec_k of the slot just played, one per user."""
    remaining: slice
    """L_k(n), the data still to compute, one per user."""
    size: int
    """Entries in all, 2K + 13."""

    NAME: ClassVar[str] = "paper"
    UAV_ENTRIES: ClassVar[int] = len(POSITION_EXPANSION) + ENERGY_EXPANSION
    """Entries before the users' (13)."""

    @classmethod
    def of(cls, num_users: int) -> ObservationSlices:
        position = slice(0, len(POSITION_EXPANSION))
        energy = slice(position.stop, cls.UAV_ENTRIES)
        secrecy = slice(energy.stop, energy.stop + num_users)
        remaining = slice(secrecy.stop, secrecy.stop + num_users)
        return cls(position, energy, secrecy, remaining, remaining.stop)

    @classmethod
    def num_users(cls, size: int) -> int:
        """K of an observation with `size` entries; ValueError if no K gives that size."""
        num_users, odd = divmod(size - cls.UAV_ENTRIES, 2)
        if num_users < 1 or odd:
            raise ValueError(f"no number of users gives an observation of {size} entries")
        return num_users


@dataclass(frozen=True)
class ActionSlices:
    """Where each decision lies in the action for K users: the table in `UavMecEnv`."""

    motion: slice
    """The UAV's `MOTION_ACTIONS`: speed v(n), polar angle theta(n), azimuth phi(n)."""
    power: slice
    """Transmit power p_k(n), one per user."""
    cpu: slice
    """CPU frequency f_k(n), one per user."""
    size: int
    """Entries in all, 3 + 2K."""

    @classmethod
    def of(cls, num_users: int) -> ActionSlices:
        motion = slice(0, len(MOTION_ACTIONS))
        power = slice(motion.stop, motion.stop + num_users)
        cpu = slice(power.stop, power.stop + num_users)
        return cls(motion, power, cpu, cpu.stop)


@dataclass(frozen=True)
class GeneralObservationSlices:
    """The layout-aware observation ("general") for K users: where each part lies.

    Everything a plan depends on that the paper's observation leaves out, relative to the UAV,
    so that one policy can fly any layout: the users, the eavesdropper's disk and the jammer as
    seen from the UAV, the UAV's place in its flight box, and the time left. The scales are in
    `UavMecEnv`'s table; every entry lies in [-1, 1].
    """

    users: slice
    """(x_k - x) / X_max, (y_k - y) / Y_max for each user in turn (user 1's pair first)."""
    uav: slice
    """x / X_max, y / Y_max, (z - Z_min) / (Z_max - Z_min)."""
    eavesdropper: slice
    """(x_E - x) / X_max, (y_E - y) / Y_max of the disk's centre, and its radius / X_max."""
    jammer: slice
    """(x_J - x) / X_max, (y_J - y) / Y_max."""
    time_left: slice
    """1 - n / `max_slots`: the share of the episode's time limit still ahead."""
    energy: slice
    """E_S(n) / E_S^max, the UAV's energy left."""
    secrecy: slice
    """R^sec_k of the slot just played / R^sec_max, one per user."""
    remaining: slice
    """L_k(n) / L_k(0), one per user."""
    size: int
    """Entries in all, 4K + 10."""

    NAME: ClassVar[str] = "general"
    FIXED_ENTRIES: ClassVar[int] = 10
    """Entries that are not per user: the UAV's 3, the eavesdropper's 3, the jammer's 2, time
    and energy."""

    @classmethod
    def of(cls, num_users: int) -> GeneralObservationSlices:
        users = slice(0, 2 * num_users)
        uav = slice(users.stop, users.stop + 3)
        eavesdropper = slice(uav.stop, uav.stop + 3)
        jammer = slice(eavesdropper.stop, eavesdropper.stop + 2)
        time_left = slice(jammer.stop, jammer.stop + 1)
        energy = slice(time_left.stop, time_left.stop + 1)
        secrecy = slice(energy.stop, energy.stop + num_users)
        remaining = slice(secrecy.stop, secrecy.stop + num_users)
        return cls(users, uav, eavesdropper, jammer, time_left, energy, secrecy, remaining,
                   remaining.stop)  # fmt: skip

    @classmethod
    def num_users(cls, size: int) -> int:
        """K of an observation with `size` entries; ValueError if no K gives that size."""
        num_users, odd = divmod(size - cls.FIXED_ENTRIES, 4)
        if num_users < 1 or odd:
            raise ValueError(f"no number of users gives a general observation of {size} entries")
        return num_users


# The observations an environment can give, by name: the paper's (the default, which its
# agent and shipped runs use) and the layout-aware one of the general policy.
OBSERVATIONS = {"paper": ObservationSlices, "general": GeneralObservationSlices}


def observation_slices(num_users: int, observation: str = "paper"):
    """The slices of the observation named `observation` for K users."""
    try:
        kind = OBSERVATIONS[observation]
    except KeyError:
        raise ValueError(
            f"observation = {observation!r}; allowed: {', '.join(OBSERVATIONS)}"
        ) from None
    return kind.of(num_users)


def observation_size(num_users: int, observation: str = "paper") -> int:
    """Entries of the observation (the actor's input): 2K + 13 for the paper's, 4K + 10 for
    the general one."""
    return observation_slices(num_users, observation).size


def action_size(num_users: int) -> int:
    """Entries of the action, 3 + 2K."""
    return ActionSlices.of(num_users).size


def peak_secrecy_rate_bps(scenario: Scenario, scheme: str) -> float:
    """R^sec_max, the normaliser of the observed secrecy rates. [bit/s]

    The rate of a lone user at P_max straight below the UAV at Z_min: the largest gain any
    position gives, no interference, and no eavesdropper taken off, so no secrecy rate of the
    scheme exceeds it.
    """
    gain = ground_to_air_gain(np.zeros(1), scenario.min_altitude_m, scenario)
    noma = scheme == "noma"
    sinr = uav_sinr(gain, np.full(1, scenario.max_tx_power_w), scenario.noise_at_uav_w, noma=noma)
    return float(rate_bps(sinr, scenario.bandwidth_hz, time_share(scheme, scenario.num_users))[0])


def shaping_reward(tail_cost_before, tail_cost_after, discount):
    """Potential-based shaping gamma Phi(s') - Phi(s), Phi(s) = -(the cost of finishing locally
    from s), Phi = 0 once done (pass a tail cost of 0 after the last slot). Broadcasts."""
    return tail_cost_before - discount * tail_cost_after


def slot_reward(reward_offload, cost, tail_cost, penalty_intervention, shaping):
    """A slot's reward: the offloading credit less the slot's cost U_c(n), the local tail's
    cost where the mission ends, the safety layer's intervention penalty, plus the shaping
    (0 without it). Broadcasts over environments."""
    return reward_offload - cost - tail_cost - penalty_intervention + shaping


@dataclass(frozen=True, kw_only=True)
class EnvConfig:
    """How a `UavMecEnv` is set up beside its scenario and scheme; every field is checked here.

    A training run builds its environments' config from its `drl.ddpg.DDPGConfig`
    (`DDPGConfig.env_config`).
    """

    random_layout: bool = False
    """Draw the users anew at every reset (`model.scenario.random_users`, from the environment's
    seeded generator) instead of flying the scenario's layout."""
    layout_seeds: range | None = None
    """With `random_layout`, draw a layout seed from this range at every reset (from the
    environment's generator) and fly `model.scenario.with_random_users`'s layout of that seed, so
    that the layouts an agent trains on are named by seeds a study can keep out
    (`drl.general.TRAINING_LAYOUT_SEEDS`); the episode's seed is `UavMecEnv.layout_seed`."""
    max_slots: int = DEFAULT_MAX_SLOTS
    """The time limit of an episode, in slots (see `DEFAULT_MAX_SLOTS`)."""
    silence_threshold: float = SILENCE_THRESHOLD
    """Power actions below it are silence (see `SILENCE_THRESHOLD`)."""
    power_action: str = "paper"
    """How a power action above the threshold t scales (`POWER_ACTIONS`; see `UavMecEnv`'s
    action table): "paper", a P_max, or "shifted", (a - t) / (1 - t) P_max."""
    shield: str = "safe"
    """"safe": the safety layer of `solvers.safety` between the scaled action and the model, and
    a mission that ends with a local tail where the next slot would overspend the UAV's energy or
    the time limit comes with data left; every exported plan is then feasible, the reward is
    r_off - U_c minus the tail's cost at the end (no kappa or zeta terms: nothing they punish can
    happen), an episode always terminates, and `info` adds `shield_raised`, `shield_silenced`,
    `shield_moved`, `tail_slots`, `tail_cost`, `uav_serving`, `executed_action`,
    `penalty_intervention` and `shaping`. "none": the paper's environment, unshielded."""
    intervention_penalty: float = 0.0
    """With the layer, reward charged per change it makes (users raised or silenced, a step
    moved)."""
    shaping_discount: float | None = None
    """With the layer, add the potential-based shaping gamma Phi(s') - Phi(s), Phi = -(the cost
    of finishing locally, `solvers.safety.local_tail_cost`), with this gamma; None: no shaping."""
    observation: str = "paper"
    """The paper's observation ("paper") or the layout-aware one ("general"; `OBSERVATIONS`)."""

    def __post_init__(self) -> None:
        if self.shield not in SHIELDS:
            raise ValueError(f"EnvConfig.shield = {self.shield!r}; allowed: {', '.join(SHIELDS)}")
        if not (math.isfinite(self.intervention_penalty) and self.intervention_penalty >= 0.0):
            raise ValueError(
                f"EnvConfig.intervention_penalty = {self.intervention_penalty!r}; allowed: a "
                "number >= 0"
            )
        discount = self.shaping_discount
        if discount is not None and not 0.0 < discount <= 1.0:
            raise ValueError(f"EnvConfig.shaping_discount = {discount!r}; allowed: None or (0, 1]")
        if discount is not None and self.shield != "safe":
            raise ValueError(
                "EnvConfig.shaping_discount: the shaping's potential needs shield='safe'"
            )
        if not (isinstance(self.max_slots, numbers.Integral) and self.max_slots >= 1):
            raise ValueError(f"EnvConfig.max_slots = {self.max_slots!r}; allowed: an integer >= 1")
        if not 0.0 <= self.silence_threshold < 1.0:
            raise ValueError(
                f"EnvConfig.silence_threshold = {self.silence_threshold!r}; allowed: [0, 1)"
            )
        if self.power_action not in POWER_ACTIONS:
            raise ValueError(
                f"EnvConfig.power_action = {self.power_action!r}; allowed: "
                f"{', '.join(POWER_ACTIONS)}"
            )
        if self.observation not in OBSERVATIONS:
            raise ValueError(
                f"EnvConfig.observation = {self.observation!r}; allowed: {', '.join(OBSERVATIONS)}"
            )
        seeds = self.layout_seeds
        if seeds is not None and not (isinstance(seeds, range) and seeds):
            raise ValueError(
                f"EnvConfig.layout_seeds = {seeds!r}; allowed: None or a non-empty range"
            )
        object.__setattr__(self, "max_slots", int(self.max_slots))
        object.__setattr__(self, "random_layout", bool(self.random_layout))
        object.__setattr__(self, "silence_threshold", float(self.silence_threshold))
        object.__setattr__(self, "intervention_penalty", float(self.intervention_penalty))

    def replaced(self, **settings: Any) -> EnvConfig:
        """This config with the fields in `settings` changed (an unknown name is an error)."""
        known = {field.name for field in dataclasses.fields(self)}
        unknown = sorted(set(settings) - known)
        if unknown:
            raise TypeError(
                f"unknown EnvConfig field(s): {', '.join(unknown)}; allowed: "
                f"{', '.join(sorted(known))}"
            )
        return dataclasses.replace(self, **settings)


class UavMecEnv(gym.Env):
    """The UAV-MEC system of the paper as an MDP: one step is one slot of length delta_t.

    The agent is the UAV: each slot it picks its velocity and every user's transmit power and
    CPU frequency (Section III-A). The physics is `model.transition.slot_transition`.

    ## Observation, Box(0, 1, (2K + 13,), float32), sliced by `ObservationSlices`

    | entries        | value                                   | normalised by        |
    |----------------|-----------------------------------------|----------------------|
    | 0-7            | q_S(n) = (x, y, z) as x, y, z, x, y, z, x, y | X_max, Y_max, Z_max |
    | 8-12           | E_S(n) - E_S^min, five times            | E_S^max - E_S^min    |
    | 13 .. 12+K     | R^sec_k of the slot just played (0 at reset) | R^sec_max         |
    | 13+K .. 12+2K  | L_k(n), the data still to compute       | L_k(0)               |

    R^sec_max is `peak_secrecy_rate_bps`; every entry is clipped to [0, 1] (only the energy can
    leave it, by going negative in the last slot).

    ## Observation "general", Box(-1, 1, (4K + 10,), float32), sliced by `GeneralObservationSlices`

    | entries        | value                                        | normalised by        |
    |----------------|----------------------------------------------|----------------------|
    | 0 .. 2K-1      | x_k - x, y_k - y for each user in turn        | X_max, Y_max         |
    | 2K .. 2K+2     | x, y, z - Z_min                              | X_max, Y_max, Z_max - Z_min |
    | 2K+3 .. 2K+5   | x_E - x, y_E - y of the disk's centre; r_E    | X_max, Y_max; X_max  |
    | 2K+6 .. 2K+7   | x_J - x, y_J - y                             | X_max, Y_max         |
    | 2K+8           | slots left before the time limit, N_max - n  | N_max (`max_slots`)  |
    | 2K+9           | E_S(n), the UAV's energy left                | E_S^max              |
    | 2K+10 .. 3K+9  | R^sec_k of the slot just played (0 at reset) | R^sec_max            |
    | 3K+10 .. 4K+9  | L_k(n), the data still to compute            | L_k(0)               |

    Every entry is clipped to [-1, 1]; relative positions lie in it by construction (the users,
    the disk's centre and the jammer are in the area; a scenario that puts one outside is
    clipped at the area's width from the UAV).

    ## Action, Box(0, 1, (3 + 2K,), float32), sliced by `ActionSlices`

    | entries       | decision                        | scaled to            |
    |---------------|---------------------------------|----------------------|
    | 0             | speed v(n)                      | [0, V_max]           |
    | 1             | polar angle theta(n) from +z    | [0, pi]              |
    | 2             | azimuth phi(n) from +x          | [0, 2 pi]            |
    | 3 .. 2+K      | transmit power p_k(n)           | [0, P_max]; 0 below `silence_threshold` |
    | 3+K .. 2+2K   | CPU frequency f_k(n)            | [0, F_max]           |

    With ``power_action="shifted"`` the power entries above the threshold t scale to
    (a - t) / (1 - t) P_max instead of a P_max: every power in (0, P_max] then has an action, so
    an expert's plan replays exactly, and silence keeps a dead zone of width t.

    The UAV moves by eq. (27) (x0)-(z0) (`model.geometry.spherical_step_m`) and is then projected
    onto its flight box [0, X_max] x [0, Y_max] x [Z_min, Z_max]: a step that would leave the
    altitude range or the area stops at its boundary. The projection never lengthens the step, so
    the speed bound still holds; every slot in which it moved the UAV is flagged in `info`
    (`clipped_altitude`, `clipped_area`). An action outside [0, 1] is clipped first.

    ## Reward, r(n) = r_off(n) + r_p(n) - U_c(n) with Table IV's constants

    - r_off = kappa_f sum_k vartheta_k L^off_k(n): kappa_f delta_t R^sec_k for each user with data
      whose transmission is secure (docs/model.md rule 2: a transmission below R^sec_min is not
      credited, so it earns nothing);
    - r_p = -kappa_ac [collision avoidance broken] - kappa_rc [UAV CPU exceeded] - kappa_er, where
      kappa_er = zeta sum_k L_k(n+1) in the slot that ends the episode by spending the UAV's
      energy (eq. (32) (conrew));
    - U_c(n), the slot's share of the cost (eq. (25) (AverCost)), from the model.

    ## Episode end

    Terminated when every user's data is done or the UAV's energy budget is spent (the energy left
    after the slot is <= 0; that slot then breaks eq. (20) (ESN) by its overrun, which `evaluate`
    reports). Truncated after `max_slots` slots otherwise; a truncation is a time limit, so it
    carries no penalty and an agent should bootstrap from the final observation.

    ## Info

    `slot` (n), `reward_offload`, `penalty_collision`, `penalty_uav_cpu`, `penalty_unfinished`,
    `cost` (U_c(n)), `violates_<kind>` for each constraint of `model.constraints.CONSTRAINTS` (the
    slot's constraint checks, as `evaluate` counts them), `clipped_altitude` and `clipped_area`.

    Parameters
    ----------
    scenario : Scenario, optional
        The system; the paper's by default.
    scheme : {"noma", "tdma"}
        NOMA at the UAV, or the TDMA benchmark of Section IV.
    config : EnvConfig, optional
        Its settings (time limit, silence threshold, power scaling, safety layer, reward
        shaping, observation, random layouts); `EnvConfig()`'s defaults when left out.
    **settings
        Fields of `EnvConfig` that replace the config's (``UavMecEnv(max_slots=10)``, or through
        ``gymnasium.make(ENV_ID, max_slots=10)``).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(
        self,
        scenario: Scenario | None = None,
        scheme: str = "noma",
        config: EnvConfig | None = None,
        *,
        render_mode: str | None = None,
        **settings: Any,
    ) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode = {render_mode!r}: this environment does not render")
        self.config = EnvConfig() if config is None else config
        if not isinstance(self.config, EnvConfig):
            raise TypeError(f"config = {config!r}; allowed: an EnvConfig or None")
        if settings:
            self.config = self.config.replaced(**settings)
        self.scenario = Scenario() if scenario is None else scenario
        self.scheme = check_scheme(scheme)
        self.layout_seed: int | None = None
        self.render_mode = render_mode

        s = self.scenario
        k = s.num_users
        observation = self.config.observation
        self.observation_slices = observation_slices(k, observation)
        self.action_slices = ActionSlices.of(k)
        low = -1.0 if observation == "general" else 0.0
        self.observation_space = spaces.Box(low, 1.0, (self.observation_slices.size,), np.float32)
        self.action_space = spaces.Box(0.0, 1.0, (self.action_slices.size,), np.float32)

        # Action scaling of Section III-B: multiply by (V_max, pi, 2 pi, P_max, F_max).
        self._power_scale = s.max_tx_power_w
        self._cpu_scale = s.max_user_cpu_hz
        self._motion_scale = np.array([s.max_speed_mps, math.pi, 2.0 * math.pi])
        self._box_low = np.array([0.0, 0.0, s.min_altitude_m])
        self._box_high = np.array([s.area_m[0], s.area_m[1], s.max_altitude_m])
        self._box_span = self._box_high - self._box_low
        # Observation normalisers of Section III-B.
        self._position_scale = np.array([s.area_m[0], s.area_m[1], s.max_altitude_m])
        self._secrecy_scale = peak_secrecy_rate_bps(s, self.scheme)

        self.episode_scenario = s
        self._positions = positions_of(s)
        self._state: SlotState | None = None
        self._slot = 0
        self._episode: _EpisodeRecord | None = None

    # --- gymnasium API ------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start a mission at q_S(0) with every task whole and the full energy budget.

        Parameters
        ----------
        seed : int, optional
            Seeds the environment's generator (used only by a random layout).
        options : dict, optional
            ``{"users_xy_m": (K, 2) array}`` fixes this episode's layout [m].
        """
        super().reset(seed=seed)
        users = None if options is None else options.get("users_xy_m")
        self.layout_seed = None
        if users is None and self.config.random_layout and self.config.layout_seeds is not None:
            index = int(self.np_random.integers(len(self.config.layout_seeds)))
            self.layout_seed = self.config.layout_seeds[index]
            users = random_users(self.scenario, np.random.default_rng(self.layout_seed))
        elif users is None and self.config.random_layout:
            users = random_users(self.scenario, self.np_random)
        if users is None:
            self.episode_scenario = self.scenario
        else:
            self.episode_scenario = dataclasses.replace(
                self.scenario, users_xy_m=np.asarray(users, dtype=float)
            )
        self._positions = positions_of(self.episode_scenario)
        self._state = initial_state(self.episode_scenario)
        self._slot = 0
        self._episode = _EpisodeRecord(self._state)
        k = self.scenario.num_users
        return self._observation(self._state, np.zeros(k)), {}

    def step(self, action):
        """Play one slot: scale the action, (shield it,) call the model's transition, score it."""
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        s = self.episode_scenario
        a = np.asarray(action, dtype=float)
        if not np.isfinite(a).all():
            raise ValueError(f"action = {a!r} has non-finite entries; allowed: numbers in [0, 1]")
        a = np.clip(a, 0.0, 1.0)
        state = self._state
        next_position, tx_power_w, cpu_hz, clipped_altitude, clipped_area = self._proposal(
            a, state.position_m
        )
        clipped_altitude, clipped_area = bool(clipped_altitude), bool(clipped_area)
        if self.config.shield == "safe":
            return self._shielded_step(
                a, next_position, tx_power_w, cpu_hz, clipped_altitude, clipped_area
            )

        outcome = slot_transition(
            s, self._positions, state, next_position, tx_power_w, cpu_hz, scheme=self.scheme
        )
        flows, violations = outcome.flows, outcome.flows.violations
        self._state = outcome.state
        self._slot += 1
        self._episode.add(next_position, tx_power_w, cpu_hz, outcome)

        all_done = not outcome.state.remaining_bits.any()
        energy_spent = bool(outcome.state.uav_energy_left_j <= 0.0)
        terminated = all_done or energy_spent
        truncated = not terminated and self._slot >= self.config.max_slots

        flags = _violation_flags(violations, outcome.uav_energy_overrun_j)
        reward_offload = s.offload_reward_per_bit * float(np.add.reduce(flows.offloaded_bits))
        penalty_collision = s.collision_penalty * flags["violates_collision"]
        penalty_uav_cpu = s.uav_cpu_penalty * flags["violates_uav_cpu"]
        penalty_unfinished = (
            s.unfinished_penalty_per_bit * float(np.add.reduce(outcome.state.remaining_bits))
            if energy_spent
            else 0.0
        )
        cost = float(flows.cost)
        reward = reward_offload - penalty_collision - penalty_uav_cpu - penalty_unfinished - cost

        info = {
            "slot": self._slot - 1,
            "reward_offload": reward_offload,
            "penalty_collision": penalty_collision,
            "penalty_uav_cpu": penalty_uav_cpu,
            "penalty_unfinished": penalty_unfinished,
            "cost": cost,
            **flags,
            "clipped_altitude": clipped_altitude,
            "clipped_area": clipped_area,
        }
        observation = self._observation(outcome.state, flows.secrecy_rate_bps)
        return observation, reward, terminated, truncated, info

    def _shielded_step(self, action, next_position, tx_power_w, cpu_hz, clipped_altitude,
                       clipped_area):  # fmt: skip
        """The step of `shield="safe"`: the safety layer between the action and the model, and
        a mission that ends with the users finishing locally (see the class docstring)."""
        s = self.episode_scenario
        state = self._state
        decision = shield_decision(
            s, self._positions, state.position_m, state.remaining_bits, next_position, tx_power_w,
            cpu_hz, scheme=self.scheme,
        )  # fmt: skip
        outcome = slot_transition(
            s, self._positions, state, decision.next_position_m, decision.tx_power_w,
            decision.cpu_hz, scheme=self.scheme,
        )  # fmt: skip
        overspends = bool(outcome.uav_energy_overrun_j > 0.0)
        if overspends:
            # The slot would overspend the UAV's budget: the mission ends before it.
            flows, reward_offload, cost, served = None, 0.0, 0.0, 0
        else:
            flows = outcome.flows
            self._state = outcome.state
            self._episode.add(decision.next_position_m, decision.tx_power_w, decision.cpu_hz,
                              outcome)  # fmt: skip
            reward_offload = s.offload_reward_per_bit * float(np.add.reduce(flows.offloaded_bits))
            cost = float(flows.cost)
            served = 1
        self._slot += 1
        data_left = bool(self._state.remaining_bits.any())
        mission_over = data_left and (
            overspends
            or self._state.uav_energy_left_j <= 0.0
            or self._slot >= self.config.max_slots
        )
        tail_cost, tail_slots = 0.0, 0
        if mission_over:
            tail = local_tail(s, self._positions, self._state, scheme=self.scheme)
            self._episode.add_tail(tail)
            tail_cost, tail_slots = math.fsum(tail.flows.cost), tail.num_slots
            self._state = self._state._replace(remaining_bits=tail.remaining_bits[-1])
        terminated = not data_left or mission_over

        interventions = int(decision.raised.sum() + decision.silenced.sum() + decision.moved)
        penalty_intervention = self.config.intervention_penalty * interventions
        shaping = 0.0
        if self.config.shaping_discount is not None:
            # Potential-based shaping (Ng, Harada and Russell 1999), gamma Phi(s') - Phi(s) with
            # Phi(s) = -(the cost of finishing locally from s) and Phi = 0 once done: it credits
            # each slot with the local cost it saves, where otherwise the tail's cost would fall
            # in one sum at the mission's end; it leaves the optimal policy unchanged.
            before = float(local_tail_cost(s, state.remaining_bits))
            after = 0.0 if terminated else float(local_tail_cost(s, self._state.remaining_bits))
            shaping = shaping_reward(before, after, self.config.shaping_discount)
        reward = slot_reward(reward_offload, cost, tail_cost, penalty_intervention, shaping)
        info = {
            "slot": self._slot - 1,
            "reward_offload": reward_offload,
            "penalty_intervention": penalty_intervention,
            "shaping": shaping,
            "cost": cost,
            "tail_cost": tail_cost,
            "tail_slots": tail_slots,
            "uav_serving": served,
            "shield_raised": int(decision.raised.sum()),
            "shield_silenced": int(decision.silenced.sum()),
            "shield_moved": decision.moved,
            "executed_action": self._action_of(state.position_m, decision, action),
            **(
                _violation_flags(flows.violations, outcome.uav_energy_overrun_j)
                if flows is not None
                else dict.fromkeys(_FLAG_KEYS, False)
            ),
            "clipped_altitude": clipped_altitude,
            "clipped_area": clipped_area,
        }
        secrecy = flows.secrecy_rate_bps if flows is not None else np.zeros(s.num_users)
        observation = self._observation(self._state, secrecy)
        return observation, reward, terminated, False, info

    @property
    def uav_position_m(self) -> np.ndarray:
        """q_S(n), the UAV's position now (a copy). [m]"""
        if self._state is None:
            raise RuntimeError("call reset() first")
        return self._state.position_m.copy()

    def action_of(self, next_position_m, tx_power_w, cpu_hz) -> np.ndarray:
        """The action in [0, 1] that plays this slot's decision from the UAV's position now: the
        inverse of the action scaling (an expert's plan as actions).

        One-to-one but where the scaling is not: a step of length 0 has no angles (both are 0
        here), with the paper's `power_action` a power below `silence_threshold` of P_max is
        played as silence (the "shifted" one gives every power an action), and a decision
        outside the ranges (a step longer than V_max delta_t, a power above P_max) is clipped to
        them. Powers are rounded up to float32, so that a power raised to exactly the least
        secure one stays secure.
        """
        if self._state is None:
            raise RuntimeError("call reset() before action_of()")
        decision = types.SimpleNamespace(
            next_position_m=np.asarray(next_position_m, dtype=float),
            tx_power_w=np.asarray(tx_power_w, dtype=float),
            cpu_hz=np.asarray(cpu_hz, dtype=float),
        )
        return self._action_of(
            self._state.position_m, decision, np.zeros(self.action_slices.size, np.float32)
        )

    def _proposal(self, action, position_m):
        """The decision an action in [0, 1] proposes from `position_m`, before any layer: the
        action table's scaling, the step by eq. (27) (x0)-(z0) and the flight box's projection, with
        whether the projection changed the altitude and the area position. Broadcasts over
        leading batch axes (a vectorised environment's slot)."""
        slices = self.action_slices
        speed, polar, azimuth = np.moveaxis(action[..., slices.motion] * self._motion_scale, -1, 0)
        tx_power_w = self._power_of(action[..., slices.power])
        cpu_hz = action[..., slices.cpu] * self._cpu_scale
        heading = spherical_step_m(position_m, speed, polar, azimuth, self.scenario.slot_s)
        next_position = np.clip(heading, self._box_low, self._box_high)
        clipped_altitude = heading[..., 2] != next_position[..., 2]
        clipped_area = (heading[..., :2] != next_position[..., :2]).any(axis=-1)
        return next_position, tx_power_w, cpu_hz, clipped_altitude, clipped_area

    def _power_of(self, power_action: np.ndarray) -> np.ndarray:
        """p_k(n) of power actions in [0, 1]: the action table's scaling. [W]"""
        t = self.config.silence_threshold
        if self.config.power_action == "shifted":
            share = (power_action - t) * (1.0 / (1.0 - t))
            return np.where(power_action < t, 0.0, share * self._power_scale)
        return np.where(power_action < t, 0.0, power_action * self._power_scale)

    def _action_of(self, position_m, decision, proposed) -> np.ndarray:
        """The action in [0, 1] that plays `decision` (the layer's output) from `position_m`:
        the inverse of the action scaling, the proposed angles kept for a step of length 0."""
        slices = self.action_slices
        executed = np.array(proposed, dtype=np.float32)
        speed, polar, azimuth = spherical_step_inverse(
            position_m, decision.next_position_m, self.episode_scenario.slot_s
        )
        if math.isnan(polar):  # no step: the proposed angles stay
            executed[slices.motion][0] = 0.0
        else:
            executed[slices.motion] = np.array([speed, polar, azimuth]) / self._motion_scale
        # Rounded up to float32: a power raised to exactly the least secure one stays secure.
        share = decision.tx_power_w / self._power_scale
        if self.config.power_action == "shifted":
            t = self.config.silence_threshold
            share = np.where(decision.tx_power_w > 0.0, t + (1.0 - t) * share, 0.0)
        power = share.astype(np.float32)
        short = self._power_of(power.astype(float)) < decision.tx_power_w
        executed[slices.power] = np.where(short, np.nextafter(power, np.float32(2.0)), power)
        executed[slices.cpu] = decision.cpu_hz / self._cpu_scale
        return np.clip(executed, 0.0, 1.0, out=executed)

    # --- the episode as a plan ----------------------------------------------------------------
    def export_plan(self) -> Plan:
        """The slots played since the last reset as a plan (judge it on `episode_scenario`)."""
        episode = self._require_episode()
        return Plan(
            positions_m=np.array(episode.positions_m),
            tx_power_w=np.array(episode.tx_power_w),
            cpu_hz=np.array(episode.cpu_hz),
            uav_serving=np.array(episode.uav_serving),
        )

    def episode_evaluation(self) -> Evaluation:
        """The episode's figures: `evaluate` of `export_plan()`, computed from the played slots.

        `model.evaluate.summarize` of the slots as they were played; since `evaluate` reproduces
        sequential slot transitions to the bit, the two agree exactly.
        """
        episode = self._require_episode()
        trace = Rollout(
            plan=self.export_plan(),
            flows=_stack_flows(episode.flows),
            remaining_bits=np.array(episode.remaining_bits),
            uav_energy_left_j=np.array(episode.uav_energy_left_j),
            uav_energy_overrun_j=np.array(episode.uav_energy_overrun_j),
            passes=1,
        )
        return summarize(self.episode_scenario, trace, self.scheme)

    # --- helpers ------------------------------------------------------------------------------
    def _observation(self, state: SlotState, secrecy_rate_bps) -> np.ndarray:
        return self.observe(state, secrecy_rate_bps, self._positions.users_xy_m, self._slot)

    def observe(self, state: SlotState, secrecy_rate_bps, users_xy_m, slot) -> np.ndarray:
        """The observation of `state` after a slot with these secrecy rates, the users at
        `users_xy_m` (K, 2) and `slot` slots played: the tables above. Broadcasts over leading
        batch axes of every argument (a vectorised environment's observations), row for row as
        one environment's."""
        s = self.scenario  # an episode's scenario differs from it in the users only
        position = state.position_m
        batch = position.shape[:-1]
        slices = self.observation_slices
        observation = np.empty((*batch, slices.size), dtype=np.float32)
        observation[..., slices.secrecy] = np.asarray(secrecy_rate_bps) / self._secrecy_scale
        observation[..., slices.remaining] = state.remaining_bits / s.task_bits
        energy = np.asarray(state.uav_energy_left_j)[..., None] / s.uav_energy_budget_j
        if self.config.observation == "general":
            xy = position[..., :2]
            area = self._position_scale[:2]
            users = (users_xy_m - xy[..., None, :]) / area
            observation[..., slices.users] = users.reshape(*batch, 2 * s.num_users)
            observation[..., slices.uav] = (position - self._box_low) / self._box_span
            observation[..., slices.eavesdropper][..., :2] = (s.eve_centre - xy) / area
            observation[..., slices.eavesdropper][..., 2] = s.eve_radius_m / area[0]
            observation[..., slices.jammer] = (s.jammer_xy - xy) / area
            left = (self.config.max_slots - np.asarray(slot)) / self.config.max_slots
            observation[..., slices.time_left] = left[..., None]
            observation[..., slices.energy] = energy
            return np.clip(observation, -1.0, 1.0, out=observation)
        observation[..., slices.position] = (position / self._position_scale)[
            ..., list(POSITION_EXPANSION)
        ]
        observation[..., slices.energy] = energy
        return np.clip(observation, 0.0, 1.0, out=observation)

    def _require_episode(self) -> _EpisodeRecord:
        if self._episode is None or not self._episode.flows:
            raise RuntimeError("no slot played since reset(): nothing to export")
        return self._episode


class _EpisodeRecord:
    """The slots of the current episode, kept to export them as a plan and to summarise them."""

    def __init__(self, start: SlotState) -> None:
        self.positions_m = [start.position_m.copy()]
        self.tx_power_w: list[np.ndarray] = []
        self.cpu_hz: list[np.ndarray] = []
        self.flows: list[SlotFlows] = []
        self.remaining_bits = [start.remaining_bits.copy()]
        self.uav_energy_left_j = [start.uav_energy_left_j]
        self.uav_energy_overrun_j: list = []
        self.uav_serving: list[bool] = []

    def add(self, next_position_m, tx_power_w, cpu_hz, outcome) -> None:
        self.positions_m.append(next_position_m)
        self.tx_power_w.append(tx_power_w)
        self.cpu_hz.append(cpu_hz)
        self.flows.append(outcome.flows)
        self.remaining_bits.append(outcome.state.remaining_bits)
        self.uav_energy_left_j.append(outcome.state.uav_energy_left_j)
        self.uav_energy_overrun_j.append(outcome.uav_energy_overrun_j)
        self.uav_serving.append(True)

    def add_tail(self, tail: LocalTail) -> None:
        """The slots after the mission's end, one by one as if played."""
        for slot in range(tail.num_slots):
            self.positions_m.append(tail.next_position_m[slot])
            self.tx_power_w.append(tail.tx_power_w[slot])
            self.cpu_hz.append(tail.cpu_hz[slot])
            self.flows.append(_slot_of(tail.flows, slot))
            self.remaining_bits.append(tail.remaining_bits[slot])
            self.uav_energy_left_j.append(tail.uav_energy_left_j[slot])
            self.uav_energy_overrun_j.append(tail.uav_energy_overrun_j[slot])
            self.uav_serving.append(False)


def _slot_of(flows: SlotFlows, slot: int) -> SlotFlows:
    """One slot of flows with a leading slot axis."""
    return SlotFlows(
        *(field[slot] for field in flows[:-1]), SlotViolations(*(v[slot] for v in flows[-1]))
    )


# Per constraint of the registry, in its order: the info key, where the slot's amount is in
# `SlotViolations` (None: the state's energy overrun) and whether it is per user. Resolved once so
# that a step pays for a tuple index per kind, not for a lookup by name.
_FLAG_PLAN = tuple(
    (
        f"violates_{c.name}",
        SlotViolations._fields.index(c.name) if c.source == "slot" else None,
        c.per == "user",
    )
    for c in CONSTRAINTS
)


_FLAG_KEYS = tuple(key for key, _, _ in _FLAG_PLAN)


def _violation_flags(violations: SlotViolations, uav_energy_overrun_j) -> dict[str, bool]:
    """``violates_<kind>`` for every constraint of `model.constraints.CONSTRAINTS`: whether the
    slot breaks it (for any user, where it is per user), as `evaluate` counts it."""
    return {
        key: bool(broken)
        for key, broken in broken_constraints(violations, uav_energy_overrun_j).items()
    }


def broken_constraints(violations: SlotViolations, uav_energy_overrun_j) -> dict[str, np.ndarray]:
    """`_violation_flags` over leading batch axes (one slot per environment): arrays of bool."""
    flags = {}
    for key, index, per_user in _FLAG_PLAN:
        amount = np.asarray(uav_energy_overrun_j if index is None else violations[index])
        flags[key] = amount.any(axis=-1) if per_user else amount > 0.0
    return flags


def _stack_flows(flows: list[SlotFlows]) -> SlotFlows:
    """Slot-by-slot flows as one `SlotFlows` with a leading slot axis, as `rollout` returns."""
    stacked = {
        name: np.stack([getattr(slot, name) for slot in flows])
        for name in SlotFlows._fields
        if name != "violations"
    }
    stacked["violations"] = SlotViolations(
        *(
            np.stack([getattr(slot.violations, name) for slot in flows])
            for name in SlotViolations._fields
        )
    )
    return SlotFlows(**stacked)
