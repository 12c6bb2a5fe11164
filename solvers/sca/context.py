"""What every block needs to know: the scenario's scales, the merit, and the current iterate.

The subproblems are posed in scaled units (`Units`) so that Clarabel sees numbers near 1 while
the model stays in SI. An `Iterate` is a plan together with the model's evaluation of it and
the quantities the blocks expand around (effective powers, remaining data, the schedule).

The merit. The model's delay counts slots (a user's delay is delta_t times the number of slots it
starts with data, docs/model.md rule 5): the delay is delta_t ||L_k(0..N-1)||_0, the l0 "norm" of
the remaining-data sequence. The optimiser minimises the merit

    Phi = w_1 c_E E_c / K + (w_2 c_T delta_t / K) sum_k sum_n psi(L_k(n)),
    psi(x) = log(1 + x / epsilon) / log(1 + L_k / epsilon),

the model's cost with the indicator 1[L_k(n) > 0] replaced by the log surrogate of the l0 norm
(Candes, Wakin and Boyd 2008); psi(0) = 0 and psi(L_k) = 1. Each subproblem minimises the
first-order expansion of psi at the iterate, a weighted sum of the remaining data with weights
1 / (epsilon + L_k(n)) ("reweighted l1"), which majorises psi because psi is concave: a user close
to finishing weighs most, so the surrogate drives users to finish one after another.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from model.constraints import constraint_scales
from model.cost import delay_price, energy_price
from model.evaluate import Evaluation, evaluate
from model.plan import Plan
from model.scenario import Scenario
from model.transition import Positions, positions_of, time_share
from solvers.sca.settings import SCASettings

__all__ = ["Context", "Iterate", "Units", "make_iterate", "merit_of", "worst_violation"]


@dataclass(frozen=True)
class Units:
    """The scales of the subproblems' variables and data (SI values of one unit).

    The rate unit is forced by the logarithms: a rate of the share s of the slot is
    B s log2(1 + SINR) = (B s / ln 2) ln(1 + SINR), so in units of B s / ln 2 it is a plain
    natural logarithm, which cvxpy takes without a coefficient (a coefficient that depends on the
    scenario would be a parameter, and a parameter times a parametrised expression is not DPP).
    Data follows as one rate unit for one slot, and UAV computing energy as the energy of one
    rate unit computed for one slot, for the same reason.
    """

    rate_bps: float  # B s / ln 2 [bit/s]
    bits: float  # rate_bps * delta_t [bit]
    power_w: float  # P_max [W]
    cpu_hz: float  # F_max [Hz]
    length_m: float  # V_max delta_t, the longest step [m]
    compute_energy_j: float  # delta_t phi_S (C_S rate_bps)^3 [J]

    @classmethod
    def of(cls, scenario, time_share: float) -> Units:
        s = scenario
        rate = s.bandwidth_hz * time_share / math.log(2.0)
        return cls(
            rate_bps=rate,
            bits=rate * s.slot_s,
            power_w=s.max_tx_power_w,
            cpu_hz=s.max_user_cpu_hz,
            length_m=s.max_speed_mps * s.slot_s,
            compute_energy_j=s.slot_s * s.uav_capacitance * (s.uav_cycles_per_bit * rate) ** 3,
        )


@dataclass(frozen=True, eq=False)
class Context:
    """The fixed part of one optimisation: scenario, scheme, settings, user positions and scales."""

    scenario: Scenario
    scheme: str
    settings: SCASettings
    positions: Positions
    units: Units
    smoothing_bits: float  # epsilon of psi [bit]

    @classmethod
    def build(cls, scenario: Scenario, scheme: str, settings: SCASettings) -> Context:
        share = time_share(scheme, scenario.num_users)
        smoothing = settings.delay_smoothing_bits
        if smoothing is None:
            smoothing = scenario.slot_s * scenario.min_secrecy_rate_bps
        units = Units.of(scenario, share)
        return cls(scenario, scheme, settings, positions_of(scenario), units, smoothing)

    @property
    def noma(self) -> bool:
        return self.scheme == "noma"

    @property
    def time_share(self) -> float:
        """s: the share of the slot a user transmits in (1 for NOMA, 1/K for TDMA)."""
        return time_share(self.scheme, self.scenario.num_users)

    @property
    def energy_price_per_j(self) -> float:
        """w_1 c_E / K: the cost U_c of one joule of the users' energy (`model.cost`). [1/J]"""
        return energy_price(self.scenario) / self.scenario.num_users

    @property
    def delay_price_per_slot(self) -> float:
        """w_2 c_T delta_t / K: the cost U_c of one slot of one user's delay (`model.cost`). [1]"""
        s = self.scenario
        return delay_price(s) * s.slot_s / s.num_users

    @property
    def objective_unit(self) -> float:
        """The cost one unit of a subproblem's objective stands for. [1]

        One slot of one user's delay, which keeps the objectives' coefficients near 1; where
        delay weighs nothing (w_1 = 1), the energy of one slot at P_max instead.
        """
        if self.delay_price_per_slot > 0.0:
            return self.delay_price_per_slot
        s = self.scenario
        return self.energy_price_per_j * s.max_tx_power_w * s.slot_s

    def delay_surrogate(self, remaining_bits) -> np.ndarray:
        """psi(L_k(n)) of the module docstring, elementwise. [1]"""
        eps = self.smoothing_bits
        log_span = math.log1p(self.scenario.task_bits / eps)
        return np.log1p(np.asarray(remaining_bits) / eps) / log_span

    def delay_weight_per_bit(self, remaining_bits) -> np.ndarray:
        """The reweighted-l1 weights: the merit's slope in L_k(n), in objective units. [1/bit]

        w_2 c_T delta_t / K psi'(L_k(n)), divided by `objective_unit`.
        """
        eps = self.smoothing_bits
        log_span = math.log1p(self.scenario.task_bits / eps)
        slope = 1.0 / ((eps + np.asarray(remaining_bits)) * log_span)
        return slope * (self.delay_price_per_slot / self.objective_unit)

    @property
    def energy_weight_per_j(self) -> float:
        """One joule of the users' energy, in objective units. [1/J]"""
        return self.energy_price_per_j / self.objective_unit


def worst_violation(evaluation: Evaluation, scenario) -> tuple[float, str]:
    """The largest violation of a plan relative to the bound it breaks, and its kind.

    Each kind is divided by the scale of its bound, the `scale` of its entry in
    `model.constraints.CONSTRAINTS` (V_max, the altitude range, d_min, R_min^sec, F_S^max, the
    UAV's energy budget, P_max, F_max); unfinished data counts as the kind "unfinished",
    relative to L_k. (0.0, "") for a feasible plan.
    """
    s = scenario
    scales = constraint_scales(s)
    worst, kind = 0.0, ""
    for name, report in evaluation.violations.items():
        relative = report.worst / scales[name] if scales[name] > 0.0 else report.worst
        if report.slots and relative > worst:
            worst, kind = relative, name
    unfinished = float(np.max(evaluation.user_unfinished_bits)) / s.task_bits
    if unfinished > worst:
        worst, kind = unfinished, "unfinished"
    return worst, kind


@dataclass(frozen=True, eq=False)
class Iterate:
    """A plan with the model's evaluation and what the blocks expand around.

    Feasible iterates are trimmed to their last completion (trailing slots with no user active
    would only cost the UAV flight energy) and hold zeros where a user is idle, which the model
    ignores anyway, and for a user the eavesdropper can sit on (`make_iterate`). The UAV serves
    in every slot unless the start's mission ends early; the blocks then keep that tail's
    positions and silence (nothing sent there is received).
    """

    plan: Plan
    evaluation: Evaluation
    merit: float

    @property
    def num_slots(self) -> int:
        return self.plan.num_slots

    @property
    def serving_slots(self) -> int:
        """M, the slots the UAV serves: all N but for a start whose mission ends early (its
        slots M .. N-1 a local-computing tail with the UAV gone, `model.transition`)."""
        return int(np.count_nonzero(self.plan.uav_serving))

    @property
    def cost(self) -> float:
        return self.evaluation.cost

    @property
    def feasible(self) -> bool:
        return self.evaluation.feasible

    @property
    def flows(self):
        return self.evaluation.trace.flows

    @property
    def remaining_bits(self) -> np.ndarray:
        """(N+1, K) L_k(n) at the start of each slot and at the end. [bit]"""
        return self.evaluation.trace.remaining_bits

    @property
    def active(self) -> np.ndarray:
        """(N, K) users that start each slot with data."""
        return self.flows.active

    @property
    def transmitting(self) -> np.ndarray:
        """(N, K) the schedule: active users with p > 0, whose transmissions must be secure."""
        return self.flows.transmitting

    @cached_property
    def effective_power_w(self) -> np.ndarray:
        """(N, K) the powers the model applies: the plan's, zero where a user is idle. [W]"""
        return self.flows.tx_power_w

    @property
    def delivered_bits(self) -> np.ndarray:
        """(N, K) local and credited offloaded bits of each slot. [bit]"""
        return self.flows.local_bits + self.flows.offloaded_bits

    @property
    def uav_energy_used_j(self) -> float:
        return self.evaluation.uav_energy_j


def make_iterate(context: Context, plan: Plan) -> Iterate:
    """Evaluate a plan; a feasible one is trimmed to its last completion and tidied.

    Tidying silences a user the eavesdropper can sit on (an unbounded worst-case gain,
    `model.rates.EveChannels`): its secrecy rate is 0 at every power, so a feasible plan can
    only have it send where R_min^sec = 0, delivering nothing; silent, it saves the energy and
    interferes with nobody (at E it is never weaker than anyone everywhere in the disk, as it
    lies in the disk), so the plan stays feasible and the blocks never schedule it, which keeps
    its infinite gain out of their subproblems.
    """
    evaluation = evaluate(context.scenario, plan, context.scheme)
    if evaluation.feasible:
        sendable = ~np.isposinf(context.positions.eve.user_gain_ub)
        active = evaluation.trace.flows.active
        tidy = _tidied(plan, active, active & sendable)
        if tidy is not plan:
            plan, evaluation = tidy, evaluate(context.scenario, tidy, context.scheme)
    return Iterate(plan, evaluation, merit_of(context, evaluation))


def _tidied(plan: Plan, active, sending=None) -> Plan:
    """The plan cut after the last slot in which a user is active, zeros where users are idle
    (the model ignores those decisions anyway) and powers zero where `sending` (N, K) is False
    (`active` by default); the plan itself if that changes nothing."""
    sending = active if sending is None else sending
    last = int(np.flatnonzero(active.any(axis=1))[-1]) + 1 if active.any() else 1
    power = np.where(sending[:last], plan.tx_power_w[:last], 0.0)
    cpu = np.where(active[:last], plan.cpu_hz[:last], 0.0)
    if (
        last == plan.num_slots
        and np.array_equal(power, plan.tx_power_w)
        and np.array_equal(cpu, plan.cpu_hz)
    ):
        return plan
    return plan.with_changes(
        positions_m=plan.positions_m[: last + 1],
        tx_power_w=power,
        cpu_hz=cpu,
        uav_serving=plan.uav_serving[:last],
    )


def merit_of(context: Context, evaluation: Evaluation) -> float:
    """Phi of the module docstring for an evaluated plan. [1]"""
    remaining = evaluation.trace.remaining_bits[:-1]
    delay = context.delay_price_per_slot * math.fsum(context.delay_surrogate(remaining).ravel())
    return context.energy_price_per_j * evaluation.energy_j + delay
