"""`evaluate`: the one judge of every method's plan.

`evaluate(scenario, plan, scheme)` rolls the plan through the slot model of `model.transition`
and reports the cost, its energy and delay, the unfinished data, the UAV's energy and, for every
constraint of P1, how many slots break it and by how much at worst.

How a plan is rolled out. `slot_flows` needs only to know which users still hold data; given
that, all N slots are computed in one vectorised call. Which users hold data follows from the
flows, so the rollout iterates: guess every user active in every slot, compute the flows, carry
the remaining data through the slots with the model's own recursion, and repeat with the activity
found until it no longer changes. Each pass makes at least one more slot right (the slots before
the first wrong guess are computed exactly, so the next pass's guess is right one slot further), so
it ends within N + 1 passes; in practice there is one more pass than users finishing at distinct
times. The fixed point is the plan's sequential rollout, slot by slot the same numbers as
`slot_transition` gives an environment.

Two refusals keep a report honest. A plan whose rollout would need more than
`MAX_EVALUATION_BYTES` (the NOMA terms of every pair of users in every slot, about 16 N K^2
bytes) is refused before the memory is spent. And no figure is ever infinite or NaN: the plan's
numbers are bounded (`model.plan.PLAN_LIMITS`), and where a scenario's extremes still make the
model's arithmetic overflow, `rollout` raises a `PlanError` naming the first slot and quantity
that is not finite instead of reporting it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import pandas as pd

from model.computing import remaining_bits, uav_energy_left_j
from model.constraints import CONSTRAINTS, constraint, violation_kinds
from model.cost import average_cost
from model.plan import Plan, PlanError
from model.transition import (
    SlotFlows,
    check_scheme,
    positions_of,
    slot_flows,
    uav_energy_overrun_j,
)

__all__ = [
    "FIGURES",
    "MAX_EVALUATION_BYTES",
    "TABLE_COLUMNS",
    "VIOLATION_KINDS",
    "ConstraintReport",
    "Evaluation",
    "Figure",
    "Rollout",
    "evaluate",
    "rollout",
    "summarize",
    "violation_amount",
]

# Every constraint `evaluate` reports, with the unit of its worst violation: the registry's.
VIOLATION_KINDS = violation_kinds()

# The most memory a rollout may take (see the module docstring). [byte]
MAX_EVALUATION_BYTES = 4 * 2**30


def _rollout_bytes(num_slots: int, num_users: int) -> int:
    """About the peak memory of a rollout: a few (N, K, K) arrays of the NOMA interference
    terms and some dozens of (N, K) ones (measured: 10-14 bytes per N K^2 element). [byte]"""
    return 16 * num_slots * num_users * num_users + 400 * num_slots * num_users


class Rollout(NamedTuple):
    """A plan rolled out slot by slot: the flows of each slot and the state carried between."""

    plan: Plan
    flows: SlotFlows  # every field with a leading slot axis of length N
    remaining_bits: np.ndarray  # (N+1, K) L_k(n) at the start of each slot, and at the end
    uav_energy_left_j: np.ndarray  # (N+1,) E_S(n) - E_S^min
    uav_energy_overrun_j: np.ndarray  # (N,) energy used beyond the budget after each slot
    passes: int  # passes of the fixed point (see the module docstring)


def rollout(scenario, plan: Plan, scheme: str = "noma") -> Rollout:
    """Roll a plan through the slot model (see the module docstring for how).

    Parameters
    ----------
    scenario : Scenario
    plan : Plan
        Checked against the scenario's K and q_S(0) first.
    scheme : {"noma", "tdma"}
    """
    check_scheme(scheme)
    plan.check_fits(scenario)
    n, k = plan.num_slots, plan.num_users
    needed = _rollout_bytes(n, k)
    if needed > MAX_EVALUATION_BYTES:
        raise PlanError(
            f"a plan of {n} slots and K = {k} users needs about {needed / 1e9:.3g} GB to "
            f"evaluate, more than the {MAX_EVALUATION_BYTES / 1e9:.3g} GB allowed "
            "(model.evaluate.MAX_EVALUATION_BYTES); fewer slots or users fit"
        )
    positions = positions_of(scenario)
    # An overflow shows as a non-finite figure, which `_check_finite` names; no numpy warning.
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        flows, remaining, energy_left, passes = _fixed_point(
            scenario, positions, plan, scheme, np.ones((n, k), dtype=bool)
        )
    overrun = uav_energy_overrun_j(energy_left[1:])
    _check_finite(plan, flows, remaining, energy_left)
    return Rollout(plan, flows, remaining, energy_left, overrun, passes)


def _fixed_point(scenario, positions, plan: Plan, scheme: str, active):
    """The passes of the module docstring, from `active` as the first guess."""
    n = plan.num_slots
    start, end = plan.positions_m[:-1], plan.positions_m[1:]
    passes = 0
    while True:
        passes += 1
        flows = slot_flows(
            scenario,
            positions,
            start,
            end,
            plan.tx_power_w,
            plan.cpu_hz,
            plan.uav_serving,
            active,
            scheme=scheme,
        )
        remaining, energy_left = _carry(scenario, flows)
        found = remaining[:-1] > 0.0
        if np.array_equal(found, active) or passes > n:
            break
        active = found
    return flows, remaining, energy_left, passes


def _check_finite(plan: Plan, flows: SlotFlows, remaining, energy_left) -> None:
    """A PlanError naming the first slot (and quantity) whose figures are not finite."""
    quantities = {
        name: np.asarray(value) for name, value in flows._asdict().items() if name != "violations"
    }
    quantities |= {
        f"violation_{name}": np.asarray(v) for name, v in flows.violations._asdict().items()
    }
    quantities["remaining_bits"] = remaining[1:]
    quantities["uav_energy_left_j"] = energy_left[1:]
    first = None
    for name, value in quantities.items():
        if value.dtype == bool:
            continue
        finite = np.isfinite(value)
        if name == "rate_at_eve_bps":
            # +inf is the worst case of a user the eavesdropper can sit on (z_E = 0, inside its
            # disk): a true bound, whose secrecy rate is 0 (`model.rates.eve_channels`).
            finite |= np.isposinf(value)
        bad = ~finite.reshape(value.shape[0], -1).all(axis=1)
        if bad.any() and (first is None or int(np.argmax(bad)) < first[0]):
            first = (int(np.argmax(bad)), name)
    if first is None:
        return
    slot, name = first
    raise PlanError(
        f"the model's {name} is not finite in slot {slot} (the plan's numbers there: position "
        f"{plan.positions_m[slot].tolist()} -> {plan.positions_m[slot + 1].tolist()} m, powers "
        f"{plan.tx_power_w[slot].tolist()} W, CPU {plan.cpu_hz[slot].tolist()} Hz): the "
        "scenario's and the plan's values are too extreme for its arithmetic, so the plan "
        "cannot be judged"
    )


def _carry(scenario, flows: SlotFlows):
    """The recursion of `model.transition.advance`, slot after slot, over the whole plan."""
    n, k = flows.local_bits.shape
    remaining = np.empty((n + 1, k))
    energy_left = np.empty(n + 1)
    remaining[0] = scenario.task_bits
    energy_left[0] = scenario.uav_energy_budget_j
    left = remaining[0]
    energy = energy_left[0]
    for slot in range(n):
        left = remaining_bits(left, flows.local_bits[slot], flows.offloaded_bits[slot])
        energy = uav_energy_left_j(
            energy, flows.flight_energy_j[slot], flows.uav_computing_energy_j[slot]
        )
        remaining[slot + 1] = left
        energy_left[slot + 1] = energy
    return remaining, energy_left


@dataclass(frozen=True)
class ConstraintReport:
    """How one constraint fared over a plan."""

    slots: int  # slots in which it is broken
    worst: float  # the largest violation, in `unit` (0 if never broken)
    unit: str


class Figure(NamedTuple):
    """One scalar figure of an `Evaluation`: the name of its field (also its key in
    `Evaluation.to_dict`) and its column in a study's table (runs.csv), None where the table does
    not report it."""

    name: str
    column: str | None


# The scalar figures of an evaluation, in the order both forms write them: the one list the JSON
# (`Evaluation.to_dict`) and the table row (`Evaluation.table_row`) are derived from.
FIGURES = (
    Figure("cost", "cost"),
    Figure("energy_j", "energy_J"),
    Figure("delay_s", "delay_s"),
    Figure("unfinished_bits", "unfinished_bits"),
    Figure("uav_energy_j", "uav_energy_J"),
    Figure("uav_flight_energy_j", None),
    Figure("uav_computing_energy_j", None),
)

# The columns of `Evaluation.table_row`, in order: a study's runs.csv columns for a plan.
TABLE_COLUMNS = (
    *(figure.column for figure in FIGURES if figure.column is not None),
    *(f"violations_{kind}" for kind in VIOLATION_KINDS),
    "feasible",
    "num_slots",
)


@dataclass(frozen=True, eq=False)
class Evaluation:
    """What `evaluate` reports about a plan.

    It is written out in two forms, both derived from `FIGURES`: `to_dict`, the JSON of
    ``uavmec evaluate --json`` (a published interface: its keys are the field names, e.g.
    ``energy_j``), and `table_row`, a row of a study's table (runs.csv: the columns
    `TABLE_COLUMNS`, e.g. ``energy_J``).
    """

    scheme: str
    num_slots: int
    cost: float  # U_c, eq. (25) (AverCost)
    energy_j: float  # E_c, the users' energy
    delay_s: float  # T_c, the users' delay summed over users
    unfinished_bits: float  # sum_k L_k(N); a plan is infeasible unless it is 0
    uav_energy_j: float  # flight and computing energy the UAV used
    uav_flight_energy_j: float
    uav_computing_energy_j: float
    user_energy_j: np.ndarray  # (K,)
    user_delay_s: np.ndarray  # (K,)
    user_unfinished_bits: np.ndarray  # (K,)
    violations: dict[str, ConstraintReport]
    trace: Rollout = field(repr=False)

    @property
    def feasible(self) -> bool:
        """All data finished and no constraint broken in any slot."""
        return self.unfinished_bits == 0.0 and all(
            report.slots == 0 for report in self.violations.values()
        )

    @property
    def violation_slots(self) -> int:
        """Slots summed over every constraint kind."""
        return sum(report.slots for report in self.violations.values())

    def table_row(self) -> dict:
        """The row of a study's table (runs.csv) for this plan: the `TABLE_COLUMNS`."""
        row = {
            figure.column: getattr(self, figure.name)
            for figure in FIGURES
            if figure.column is not None
        }
        for kind in VIOLATION_KINDS:
            row[f"violations_{kind}"] = self.violations[kind].slots
        row["feasible"] = self.feasible
        row["num_slots"] = self.num_slots
        return row

    def to_dict(self) -> dict:
        """Plain numbers for JSON (``uavmec evaluate --json``); `cost` at the top level, every
        figure of `FIGURES` under its field's name."""
        figures = {figure.name: getattr(self, figure.name) for figure in FIGURES}
        return {
            "cost": figures.pop("cost"),
            "scheme": self.scheme,
            "feasible": self.feasible,
            "num_slots": self.num_slots,
            **figures,
            "user_energy_j": self.user_energy_j.tolist(),
            "user_delay_s": self.user_delay_s.tolist(),
            "user_unfinished_bits": self.user_unfinished_bits.tolist(),
            "violations": {
                kind: {"slots": r.slots, "worst": r.worst, "unit": r.unit}
                for kind, r in self.violations.items()
            },
        }

    def per_slot(self) -> pd.DataFrame:
        """One row per slot: position, rates, remaining data, energies, cost, violation flags."""
        trace = self.trace
        flows = trace.flows
        n, k = flows.local_bits.shape
        positions = trace.plan.positions_m
        columns: dict[str, np.ndarray] = {
            "slot": np.arange(n),
            "x_m": positions[:-1, 0],
            "y_m": positions[:-1, 1],
            "z_m": positions[:-1, 2],
            "uav_serving": trace.plan.uav_serving.astype(int),
            "speed_mps": flows.speed_mps,
        }
        for user in range(k):
            u = user + 1
            columns[f"remaining_{u}_bits"] = trace.remaining_bits[:-1, user]
            columns[f"active_{u}"] = flows.active[:, user].astype(int)
            columns[f"rate_at_uav_{u}_bps"] = flows.rate_at_uav_bps[:, user]
            columns[f"rate_at_eve_{u}_bps"] = flows.rate_at_eve_bps[:, user]
            columns[f"secrecy_rate_{u}_bps"] = flows.secrecy_rate_bps[:, user]
            columns[f"local_{u}_bits"] = flows.local_bits[:, user]
            columns[f"offloaded_{u}_bits"] = flows.offloaded_bits[:, user]
            columns[f"energy_{u}_j"] = flows.user_energy_j[:, user]
        columns["uav_flight_energy_j"] = flows.flight_energy_j
        columns["uav_computing_energy_j"] = flows.uav_computing_energy_j
        columns["uav_energy_left_j"] = trace.uav_energy_left_j[1:]
        columns["cost"] = flows.cost
        for kind, amount in _violation_amounts(trace).items():
            columns[f"violates_{kind}"] = (amount > 0.0).astype(int)
        return pd.DataFrame(columns)


def violation_amount(kind: str, violations, uav_energy_overrun_j):
    """How far a slot (or each of many) breaks constraint `kind` of `VIOLATION_KINDS`: the
    state's energy overrun for the constraint whose source is the state (eq. (20) (ESN)), else the
    transition's own term; per user where the constraint is per user, 0 where it holds."""
    if constraint(kind).source == "state":
        return uav_energy_overrun_j
    return getattr(violations, kind)


def _violation_amounts(trace: Rollout) -> dict[str, np.ndarray]:
    """Per slot, the largest violation of each kind (over users where it is per user)."""
    per_slot = {}
    for c in CONSTRAINTS:
        amount = violation_amount(c.name, trace.flows.violations, trace.uav_energy_overrun_j)
        per_slot[c.name] = amount.max(axis=-1) if c.per == "user" else amount
    return per_slot


def summarize(scenario, trace: Rollout, scheme: str) -> Evaluation:
    """The figures of a rolled-out plan (also what an environment reports for its episode).

    Sums over slots use `math.fsum`, correctly rounded, so they do not depend on the order in
    which the slots were added up: an environment summing as it goes gets the same numbers.
    """
    flows = trace.flows
    n = flows.local_bits.shape[0]
    user_energy = np.array([math.fsum(column) for column in flows.user_energy_j.T])
    user_delay = scenario.slot_s * flows.active.sum(axis=0)
    energy = math.fsum(user_energy)
    delay = float(scenario.slot_s * flows.active.sum())
    flight = math.fsum(flows.flight_energy_j)
    computing = math.fsum(flows.uav_computing_energy_j)
    violations = {}
    for kind, amount in _violation_amounts(trace).items():
        broken = amount > 0.0
        violations[kind] = ConstraintReport(
            slots=int(broken.sum()),
            worst=float(amount.max()) if broken.any() else 0.0,
            unit=VIOLATION_KINDS[kind],
        )
    unfinished = trace.remaining_bits[-1]
    return Evaluation(
        scheme=scheme,
        num_slots=n,
        cost=float(average_cost(energy, delay, scenario)),
        energy_j=energy,
        delay_s=delay,
        unfinished_bits=math.fsum(unfinished),
        uav_energy_j=float(scenario.uav_energy_budget_j - trace.uav_energy_left_j[-1]),
        uav_flight_energy_j=flight,
        uav_computing_energy_j=computing,
        user_energy_j=user_energy,
        user_delay_s=user_delay,
        user_unfinished_bits=unfinished.copy(),
        violations=violations,
        trace=trace,
    )


def evaluate(scenario, plan: Plan, scheme: str = "noma") -> Evaluation:
    """Judge a plan: cost, energy, delay, unfinished data, UAV energy and every violation.

    Parameters
    ----------
    scenario : Scenario
    plan : Plan
        Its K and start must be the scenario's.
    scheme : {"noma", "tdma"}
        NOMA at the UAV, or the TDMA benchmark.

    Returns
    -------
    Evaluation
    """
    return summarize(scenario, rollout(scenario, plan, scheme), scheme)
