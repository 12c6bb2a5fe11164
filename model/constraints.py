"""The constraints of P1: the one list every report, flag, column and scale is built from.

Each `Constraint` names a constraint of problem P1, the unit its violation is measured in,
whether it is checked per user or per slot, where its amount comes from, and the scale of its
bound (what the SCA/BCD optimiser divides a violation by to compare kinds). From `CONSTRAINTS`
follow `model.transition.SlotViolations` (the per-slot terms `slot_flows` computes),
`model.evaluate.VIOLATION_KINDS` and its report, the environment's ``violates_<kind>`` info flags,
the studies' ``violations_<kind>`` columns and the optimiser's scales.

Adding a constraint is an entry here and its check in `model.transition.slot_flows` (a keyword of
the `SlotViolations` it returns, the amount by which the slot breaks it, zero where it holds).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np

__all__ = [
    "CONSTRAINTS",
    "Constraint",
    "SlotViolations",
    "constraint",
    "constraint_scales",
    "violation_kinds",
]


@dataclass(frozen=True)
class Constraint:
    """One constraint of P1 and how its violation is measured."""

    name: str
    """The key of `evaluate`'s report, of the environment's ``violates_<name>`` flag and of the
    studies' ``violations_<name>`` column."""
    unit: str
    """The unit of the amount by which a slot breaks it."""
    per: Literal["slot", "user"]
    """Checked once per slot (a (...,) amount) or per user (a (..., K) amount)."""
    equation: str
    """The paper's equation label."""
    scale: Callable[..., float]
    """The scale of the bound, from the scenario: a violation divided by it is comparable
    across kinds (the optimiser's worst violation)."""
    source: Literal["slot", "state"] = "slot"
    """Where the amount comes from: "slot", a field of the `SlotViolations` that `slot_flows`
    returns; "state", the energy carried between slots (`uav_energy_overrun_j`), which only the
    recursion knows."""


CONSTRAINTS: tuple[Constraint, ...] = (
    Constraint("speed", "m/s", "slot", "eq:1a", lambda s: s.max_speed_mps),
    Constraint("altitude", "m", "slot", "eq:1d", lambda s: s.max_altitude_m - s.min_altitude_m),
    # d_min from every point of E's disk along the slot's whole flight (docs/model.md rule 6)
    Constraint("collision", "m", "slot", "eq:1b", lambda s: s.min_eve_distance_m),
    Constraint("secrecy", "bit/s", "user", "ratesec", lambda s: s.min_secrecy_rate_bps),
    Constraint("uav_cpu", "Hz", "slot", "Lkoff", lambda s: s.max_uav_cpu_hz),
    Constraint("uav_energy", "J", "slot", "ESN", lambda s: s.uav_energy_budget_j, source="state"),
    Constraint("power", "W", "user", "eq:1e", lambda s: s.max_tx_power_w),
    Constraint("frequency", "Hz", "user", "eq:1f", lambda s: s.max_user_cpu_hz),
)

_BY_NAME = {c.name: c for c in CONSTRAINTS}
if len(_BY_NAME) != len(CONSTRAINTS):
    raise RuntimeError("model.constraints.CONSTRAINTS: two constraints share a name")


def constraint(name: str) -> Constraint:
    """The registry entry called `name`, or a KeyError naming the known ones."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"constraint {name!r} is not known; known: {', '.join(_BY_NAME)}") from None


def constraint_scales(scenario) -> dict[str, float]:
    """Every constraint's name with the scale of its bound in `scenario`, in registry order."""
    return {c.name: c.scale(scenario) for c in CONSTRAINTS}


def violation_kinds() -> dict[str, str]:
    """Every constraint's name with the unit of its violation, in registry order."""
    return {c.name: c.unit for c in CONSTRAINTS}


# The per-slot terms `slot_flows` computes: one field per constraint whose amount is the slot's
# own, in registry order. Each field holds how far the slot breaks it, zero where it holds:
# (...,) for a per-slot constraint, (..., K) for a per-user one. The altitude is checked at the
# slot's end q_S(n+1) (q_S(0) is in the range and the range is convex, so the flight between two
# checked ends stays in it); collision avoidance along the whole straight flight q_S(n) ->
# q_S(n+1), whose inner points can come closer to the disk than either end (the disk's keep-out
# region is convex, its complement is not). The trajectory terms are zero once the UAV has left.
SlotViolations = NamedTuple(
    "SlotViolations",
    [(c.name, np.ndarray) for c in CONSTRAINTS if c.source == "slot"],
)
SlotViolations.__doc__ = (
    "How far each constraint of P1 whose amount is the slot's own is broken in a slot; zero "
    "where it holds. Fields: the names of `model.constraints.CONSTRAINTS` with source 'slot'."
)
SlotViolations.__module__ = __name__
