"""N copies of the shielded environment stepped as one batch: gymnasium's vector API over the
model's batched slot.

`UavMecVectorEnv` is N `drl.env.UavMecEnv`s with ``shield="safe"`` whose slots are played side
by side: one call of the action scaling, of the safety layer (`solvers.safety.shield_decision`)
and of the model's transition (`model.transition.slot_transition`) for all N, each with its own
users' positions (`model.transition.stack_positions`). Only what happens once per episode runs
environment by environment: a reset, the local tail at a mission's end, and the finished episode's
`evaluate`. Every environment of the batch gives, step for step, the observation, reward,
termination and info that a `UavMecEnv` of its own gives with the same seed and actions (a
test holds them equal).

Each environment's episode is kept slot by slot in a ring of `max_slots` vector steps (one copy
per field and step for the whole batch); at its end it is summarised as `UavMecEnv` summarises
its own (`model.evaluate.summarize`), from the same numbers.

Autoreset is gymnasium's SAME_STEP mode: an environment whose episode ends is reset in the same
`step`; its observation is then the new episode's first, and `info["final_obs"]` (with the mask
`info["_final_obs"]`) holds the last one, to bootstrap from, and `info["final_evaluation"]` the
finished episode's `Evaluation` (what `UavMecEnv.episode_evaluation` gives).
"""

from __future__ import annotations

import dataclasses
import math
import types
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from drl.env import EnvConfig, UavMecEnv, broken_constraints, shaping_reward, slot_reward
from model.constraints import SlotViolations
from model.evaluate import Rollout, summarize
from model.plan import Plan
from model.scenario import Scenario
from model.transition import SlotFlows, SlotState, positions_of, slot_transition, stack_positions
from solvers.safety import local_tail, local_tail_cost, shield_decision

__all__ = ["UavMecVectorEnv"]


class UavMecVectorEnv(gym.vector.VectorEnv):
    """`num_envs` shielded `UavMecEnv`s in one batch (see the module docstring).

    Parameters
    ----------
    num_envs : int
        N, the environments of the batch.
    scenario : Scenario, optional
        The system (the paper's by default); each environment flies its own layout of it.
    scheme : {"noma", "tdma"}
    executed_action : bool
        Put the action the layer played (``info["executed_action"]``, (N, 3 + 2K)) in every
        step's info; off by default, since it costs one inverse of the scaling per environment.
    config : EnvConfig, optional
        Every environment's settings (`UavMecEnv`'s); its `shield` must be "safe", the layer's
        batch being what this class steps.
    **settings
        Fields of `EnvConfig` that replace the config's, as for `UavMecEnv`.
    """

    metadata: ClassVar[dict[str, Any]] = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self,
        num_envs: int,
        scenario: Scenario | None = None,
        scheme: str = "noma",
        config: EnvConfig | None = None,
        *,
        executed_action: bool = False,
        **settings: Any,
    ) -> None:
        if not (isinstance(num_envs, int) and num_envs >= 1):
            raise ValueError(f"num_envs = {num_envs!r}; allowed: an integer >= 1")
        self.envs = [UavMecEnv(scenario, scheme, config, **settings) for _ in range(num_envs)]
        first = self.envs[0]
        if first.config.shield != "safe":
            raise ValueError(
                f"shield = {first.config.shield!r}; allowed for a vectorised environment: "
                "'safe' (its batch is the safety layer's)"
            )
        self.config = first.config
        self.num_envs = num_envs
        self.scenario = first.scenario
        self.scheme = first.scheme
        self.executed_action = bool(executed_action)
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(first.observation_space, num_envs)
        self.action_space = batch_space(first.action_space, num_envs)
        self._state: SlotState | None = None
        self._slot = np.zeros(num_envs, dtype=np.int64)
        self._positions = None
        self._ring = _SlotRing(first.config.max_slots)
        self._start = np.zeros(num_envs, dtype=np.int64)  # the vector step each episode began
        self._first_state: SlotState | None = None  # every episode's q_S(0), L_k(0), E_S(0)

    # --- gymnasium's vector API ---------------------------------------------------------------
    def reset(self, *, seed=None, options=None):
        """Start every environment's mission (each as `UavMecEnv.reset`).

        Parameters
        ----------
        seed : int or sequence of int, optional
            One seed for all (environment i gets ``seed + i``, as gymnasium's vector
            environments seed) or one per environment.
        options : dict, optional
            Passed to every environment's reset.
        """
        if seed is None or isinstance(seed, int):
            seeds = [None if seed is None else seed + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"{len(seeds)} seeds for {self.num_envs} environments")
        for env, one in zip(self.envs, seeds, strict=True):
            env.reset(seed=one, options=options)
        self._positions = stack_positions(env._positions for env in self.envs)
        self._state = SlotState(
            np.stack([env._state.position_m for env in self.envs]),
            np.stack([env._state.remaining_bits for env in self.envs]),
            np.array([env._state.uav_energy_left_j for env in self.envs]),
        )
        self._first_state = SlotState(*(part.copy() for part in self._state))
        self._slot[:] = 0
        self._ring = _SlotRing(self.config.max_slots)
        self._start[:] = 0
        return self._observe(np.zeros((self.num_envs, self.scenario.num_users))), {}

    def step(self, actions):
        """Play one slot in every environment (see `UavMecEnv.step` with the layer)."""
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(actions, dtype=float)
        if a.shape != self.action_space.shape:
            raise ValueError(f"actions of shape {a.shape}; allowed: {self.action_space.shape}")
        if not np.isfinite(a).all():
            raise ValueError("actions have non-finite entries; allowed: numbers in [0, 1]")
        a = np.clip(a, 0.0, 1.0)
        s = self.scenario
        first = self.envs[0]
        state = self._state
        proposed, power, cpu, clipped_altitude, clipped_area = first._proposal(a, state.position_m)
        decision = shield_decision(
            s, self._positions, state.position_m, state.remaining_bits, proposed, power, cpu,
            scheme=self.scheme,
        )  # fmt: skip
        outcome = slot_transition(
            s, self._positions, state, decision.next_position_m, decision.tx_power_w,
            decision.cpu_hz, scheme=self.scheme,
        )  # fmt: skip
        flows = outcome.flows
        # A slot that would overspend the UAV's budget is not played: the mission ends before it.
        served = outcome.uav_energy_overrun_j <= 0.0
        keep = served[:, None]
        position = np.where(keep, outcome.state.position_m, state.position_m)
        remaining = np.where(keep, outcome.state.remaining_bits, state.remaining_bits)
        energy_left = np.where(served, outcome.state.uav_energy_left_j, state.uav_energy_left_j)
        reward_offload = np.where(
            served, s.offload_reward_per_bit * np.add.reduce(flows.offloaded_bits, axis=-1), 0.0
        )
        cost = np.where(served, flows.cost, 0.0)
        self._ring.write(decision, outcome)  # a row not served is never read back
        self._slot += 1
        data_left = remaining.any(axis=-1)
        mission_over = data_left & (
            ~served | (energy_left <= 0.0) | (self._slot >= first.config.max_slots)
        )
        tail_cost = np.zeros(self.num_envs)
        tail_slots = np.zeros(self.num_envs, dtype=np.int64)
        tails = {}
        for i in np.flatnonzero(mission_over):
            env = self.envs[i]
            ended = SlotState(position[i], remaining[i], energy_left[i])
            tails[i] = local_tail(env.episode_scenario, env._positions, ended, scheme=self.scheme)
            tail_cost[i], tail_slots[i] = math.fsum(tails[i].flows.cost), tails[i].num_slots
            remaining[i] = tails[i].remaining_bits[-1]
        terminated = ~data_left | mission_over
        self._state = SlotState(position, remaining, energy_left)

        interventions = (
            np.add.reduce(decision.raised, axis=-1) + np.add.reduce(decision.silenced, axis=-1)
            + decision.moved
        )  # fmt: skip
        penalty_intervention = self.config.intervention_penalty * interventions
        shaping = np.zeros(self.num_envs)
        if self.config.shaping_discount is not None:  # as in `UavMecEnv`: gamma Phi(s') - Phi(s)
            before = local_tail_cost(s, state.remaining_bits)
            after = np.where(terminated, 0.0, local_tail_cost(s, remaining))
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
            "uav_serving": served.astype(np.int64),
            "shield_raised": np.add.reduce(decision.raised, axis=-1),
            "shield_silenced": np.add.reduce(decision.silenced, axis=-1),
            "shield_moved": decision.moved,
            **_violation_flags(flows.violations, outcome.uav_energy_overrun_j, served),
            "clipped_altitude": clipped_altitude,
            "clipped_area": clipped_area,
        }
        if self.executed_action:
            info["executed_action"] = np.stack([
                first._action_of(state.position_m[i], _row(decision, i), a[i].astype(np.float32))
                for i in range(self.num_envs)
            ])  # fmt: skip
        secrecy = flows.secrecy_rate_bps * keep
        observation = self._observe(secrecy)
        if terminated.any():
            self._autoreset(terminated, served, tails, observation, info)
        self._ring.step += 1
        return observation, reward, terminated, np.zeros(self.num_envs, dtype=bool), info

    # --- checkpoints ----------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Everything a training run needs to continue mid-episode, as tensors and numbers
        (what ``torch.load(weights_only=True)`` reads): the batch's state, the ring of its
        episodes' slots, and each environment's generator and layout."""
        if self._state is None:
            raise RuntimeError("call reset() before state_dict()")
        return {
            "state": [torch.from_numpy(np.array(part)) for part in self._state],
            "first_state": [torch.from_numpy(np.array(part)) for part in self._first_state],
            "slot": torch.from_numpy(self._slot.copy()),
            "start": torch.from_numpy(self._start.copy()),
            "ring": self._ring.state_dict(),
            "envs": [
                {
                    "rng": env.np_random.bit_generator.state,
                    "layout_seed": env.layout_seed,
                    "users_xy_m": (
                        None
                        if env.episode_scenario is env.scenario
                        else torch.from_numpy(np.array(env.episode_scenario.users_xy_m))
                    ),
                }
                for env in self.envs
            ],
        }

    def load_state_dict(self, state: dict) -> None:
        """Continue from `state_dict()`'s output exactly where it was taken."""
        if len(state["envs"]) != self.num_envs:
            raise ValueError(
                f"a state of {len(state['envs'])} environments for {self.num_envs}; allowed: "
                "the same number"
            )
        for env, saved in zip(self.envs, state["envs"], strict=True):
            env.reset()
            env.np_random.bit_generator.state = saved["rng"]
            env.layout_seed = saved["layout_seed"]
            if saved["users_xy_m"] is not None:
                users = saved["users_xy_m"].numpy().copy()
                env.episode_scenario = dataclasses.replace(env.scenario, users_xy_m=users)
            env._positions = positions_of(env.episode_scenario)
        self._positions = stack_positions(env._positions for env in self.envs)
        self._state = SlotState(*(part.numpy().copy() for part in state["state"]))
        self._first_state = SlotState(*(part.numpy().copy() for part in state["first_state"]))
        self._slot = state["slot"].numpy().copy()
        self._start = state["start"].numpy().copy()
        self._ring.load_state_dict(state["ring"])

    # --- helpers --------------------------------------------------------------------------------
    def _observe(self, secrecy_rate_bps) -> np.ndarray:
        return self.envs[0].observe(
            self._state, secrecy_rate_bps, self._positions.users_xy_m, self._slot
        )

    def _autoreset(self, terminated, served, tails, observation, info) -> None:
        """SAME_STEP autoreset of the environments whose episode ended in this step."""
        final_obs = np.zeros_like(observation)
        final_evaluation = np.full(self.num_envs, None, dtype=object)
        for i in np.flatnonzero(terminated):
            env = self.envs[i]
            final_obs[i] = observation[i]
            trace = self._episode_trace(i, int(self._slot[i]) - (not served[i]), tails.get(i))
            final_evaluation[i] = summarize(env.episode_scenario, trace, self.scheme)
            env.reset()
            self._positions.users_xy_m[i] = env._positions.users_xy_m
            for part, new in zip(self._positions.eve, env._positions.eve, strict=True):
                part[i] = new
            self._state.position_m[i] = env._state.position_m
            self._state.remaining_bits[i] = env._state.remaining_bits
            self._state.uav_energy_left_j[i] = env._state.uav_energy_left_j
            self._slot[i] = 0
            self._start[i] = self._ring.step + 1
            observation[i] = env._observation(env._state, np.zeros(self.scenario.num_users))
        info["final_obs"], info["_final_obs"] = final_obs, terminated.copy()
        info["final_evaluation"], info["_final_evaluation"] = final_evaluation, terminated.copy()

    def _episode_trace(self, i: int, played: int, tail) -> Rollout:
        """Environment i's episode as `UavMecEnv.episode_evaluation` rolls its own: the
        `played` slots from the ring, then the local tail, if any."""
        slots = self._ring.read(i, int(self._start[i]), played)
        first = self._first_state
        parts = {
            "positions_m": [first.position_m[i][None], slots["next_position_m"]],
            "tx_power_w": [slots["tx_power_w"]],
            "cpu_hz": [slots["cpu_hz"]],
            "uav_serving": [np.ones(played, dtype=bool)],
            "remaining_bits": [first.remaining_bits[i][None], slots["remaining_bits"]],
            "uav_energy_left_j": [first.uav_energy_left_j[i][None], slots["uav_energy_left_j"]],
            "uav_energy_overrun_j": [slots["uav_energy_overrun_j"]],
        }
        flows = {name: [slots[name]] for name in _FLOW_FIELDS}
        violations = {name: [slots[name]] for name in SlotViolations._fields}
        if tail is not None:
            for name, value in (
                ("positions_m", tail.next_position_m), ("tx_power_w", tail.tx_power_w),
                ("cpu_hz", tail.cpu_hz), ("uav_serving", np.zeros(tail.num_slots, dtype=bool)),
                ("remaining_bits", tail.remaining_bits),
                ("uav_energy_left_j", tail.uav_energy_left_j),
                ("uav_energy_overrun_j", tail.uav_energy_overrun_j),
            ):  # fmt: skip
                parts[name].append(value)
            for name in _FLOW_FIELDS:
                flows[name].append(getattr(tail.flows, name))
            for name in SlotViolations._fields:
                violations[name].append(getattr(tail.flows.violations, name))
        whole = {name: np.concatenate(value) for name, value in parts.items()}
        return Rollout(
            plan=Plan(
                positions_m=whole["positions_m"],
                tx_power_w=whole["tx_power_w"],
                cpu_hz=whole["cpu_hz"],
                uav_serving=whole["uav_serving"],
            ),
            flows=SlotFlows(
                **{name: np.concatenate(value) for name, value in flows.items()},
                violations=SlotViolations(
                    **{name: np.concatenate(value) for name, value in violations.items()}
                ),
            ),
            remaining_bits=whole["remaining_bits"],
            uav_energy_left_j=whole["uav_energy_left_j"],
            uav_energy_overrun_j=whole["uav_energy_overrun_j"],
            passes=1,
        )


# The flows' fields but the violations, which `_SlotRing` keeps by their own names.
_FLOW_FIELDS = tuple(name for name in SlotFlows._fields if name != "violations")


class _SlotRing:
    """The last `length` vector steps' slots of every environment, field by field: an array
    (length, N, ...) per field, written one whole batch per step. An episode lasts at most
    `max_slots` steps, so its slots are all still there when it ends."""

    def __init__(self, length: int) -> None:
        self.length = length
        self.step = 0  # the vector step being played
        self.fields: dict[str, np.ndarray] = {}

    def write(self, decision, outcome) -> None:
        values = {
            "next_position_m": decision.next_position_m,
            "tx_power_w": decision.tx_power_w,
            "cpu_hz": decision.cpu_hz,
            "remaining_bits": outcome.state.remaining_bits,
            "uav_energy_left_j": outcome.state.uav_energy_left_j,
            "uav_energy_overrun_j": outcome.uav_energy_overrun_j,
            **{name: getattr(outcome.flows, name) for name in _FLOW_FIELDS},
            **outcome.flows.violations._asdict(),
        }
        row = self.step % self.length
        for name, value in values.items():
            field = self.fields.get(name)
            if field is None:
                field = self.fields[name] = np.zeros((self.length, *np.shape(value)),
                                                     np.asarray(value).dtype)  # fmt: skip
            field[row] = value

    def read(self, i: int, start: int, count: int) -> dict[str, np.ndarray]:
        """Environment i's `count` slots from vector step `start` on, each field (count, ...)."""
        rows = (start + np.arange(count)) % self.length
        return {name: field[rows, i] for name, field in self.fields.items()}

    def state_dict(self) -> dict:
        return {
            "step": self.step,
            "fields": {name: torch.from_numpy(field.copy()) for name, field in self.fields.items()},
        }

    def load_state_dict(self, state: dict) -> None:
        self.step = int(state["step"])
        self.fields = {name: field.numpy().copy() for name, field in state["fields"].items()}


def _row(decision, i: int):
    """Row i of a batched `ShieldedDecision`, as `UavMecEnv._action_of` reads one."""
    return types.SimpleNamespace(
        next_position_m=decision.next_position_m[i],
        tx_power_w=decision.tx_power_w[i],
        cpu_hz=decision.cpu_hz[i],
    )


def _violation_flags(violations, uav_energy_overrun_j, served) -> dict[str, np.ndarray]:
    """`drl.env.broken_constraints` of each environment's slot, False where it was not played."""
    flags = broken_constraints(violations, uav_energy_overrun_j)
    return {key: broken & served for key, broken in flags.items()}
