"""The power block: the users' transmit powers over a window, the trajectory and CPUs fixed.

SCA with lower bounds: the secrecy rate of every scheduled transmission is replaced by the
concave lower bound of `surrogates.secrecy_rate_bounds` (the subtracted concave terms linearised
at the iterate), so the secrecy constraints and the data credited hold for the model whenever
they hold for the subproblem; the UAV's CPU load and computing energy are charged at the convex
upper bound. Both bounds are tight at the iterate, so the iterate is feasible for the
subproblem and the merit cannot rise: no trust region is needed. The SIC order at S depends on
the gains only, fixed with the trajectory.

Which users transmit is the schedule, fixed within the solve: a scheduled pair must be secure
(docs/model.md rule 2); an unscheduled one is silent, its surrogate the constant 0 and its power
without effect (`surrogates.normalized_terms`), and it is written as 0 into the plan.
"""

from __future__ import annotations

from typing import NamedTuple

import cvxpy as cp
import numpy as np

from model.channel import ground_to_air_gain
from model.computing import transmit_energy_j
from model.geometry import horizontal_distance_m
from solvers.sca.margins import ROOM
from solvers.sca.surrogates import (
    TERM_ORDER,
    normalized_terms,
    secrecy_dc_form,
    secrecy_rate_bounds,
)
from solvers.sca.window import (
    ProgressParams,
    ProgressVariables,
    delivered_or_idle,
    pad_rows,
    progress_part,
    progress_values,
)

__all__ = [
    "CUBE_SCALE",
    "SILENT_FLOOR",
    "PowerParams",
    "PowerWindowProblem",
    "SecrecyBoundParams",
    "WindowRates",
    "build_power_problem",
    "power_values",
    "secrecy_bound_params",
    "secrecy_bound_values",
    "secrecy_floor",
    "transmit_cost_per_power",
    "uav_cpu_cap",
]

# The secrecy floor of a silent pair, whose surrogate is the constant 0 at the optimum. Not 0:
# the bound would pin the variables of its constant logarithms to their cone's boundary, which
# Clarabel handles badly (inaccurate or failed solves); one rate unit leaves them room.
SILENT_FLOOR = -1.0

# Rates in units of B s / ln 2 are natural logarithms of 1 + SINR, under 15 for any plausible SNR;
# the computing energy charges their cubes, divided by this so its terms stay near 1.
CUBE_SCALE = 10.0


class SecrecyBoundParams(NamedTuple):
    """Parameters of `surrogates.secrecy_rate_bounds` for a window (rates in `Units.rate_bps`)."""

    term_offsets: tuple  # 4 x (W, K), `surrogates.TERM_ORDER`
    term_weights: tuple  # 4 x K x (W, K)
    secrecy_at_expansion: cp.Parameter  # (W, K) R_{k,S} - R^ub_{k,E} at the iterate, 0 if silent


def secrecy_bound_params(size: int, num_users: int) -> SecrecyBoundParams:
    shape = (size, num_users)
    return SecrecyBoundParams(
        term_offsets=tuple(
            cp.Parameter(shape, nonneg=True, name=f"{t}_offset") for t in TERM_ORDER
        ),
        term_weights=tuple(
            tuple(
                cp.Parameter(shape, nonneg=True, name=f"{t}_weight_{u}") for u in range(num_users)
            )
            for t in TERM_ORDER
        ),
        secrecy_at_expansion=cp.Parameter(shape, name="secrecy_at_expansion"),
    )


class WindowRates(NamedTuple):
    """The iterate's transmissions over a window (dead slots padded as silent)."""

    schedule: np.ndarray  # (W, K) bool, the pairs that transmit
    secrecy: np.ndarray  # (W, K) their model secrecy rates [rate unit], 0 where silent


def secrecy_bound_values(context, iterate, window, params: SecrecyBoundParams):
    """Values of the secrecy bounds' parameters at the iterate, and its window rates."""
    s = context.scenario
    units = context.units
    w, k = window.size, s.num_users
    live = slice(window.start, window.stop)
    positions = pad_rows(iterate.plan.positions_m[live], w, edge=True)
    power_w = pad_rows(iterate.effective_power_w[live], w)
    schedule = pad_rows(iterate.transmitting[live], w).astype(bool)
    # R_{k,S} - R^ub_{k,E} before its [.]^+ (the same as R^sec for the secure pairs scheduled).
    flows = iterate.flows
    difference = flows.rate_at_uav_bps[live] - flows.rate_at_eve_bps[live]
    secrecy = pad_rows(difference, w) * schedule / units.rate_bps
    gain = ground_to_air_gain(
        horizontal_distance_m(context.positions.users_xy_m, positions[:, None, :]),
        positions[:, None, 2],
        s,
    )
    form = secrecy_dc_form(s, context.positions, gain, noma=context.noma)
    offsets, weights = normalized_terms(form, power_w, units.power_w, schedule)
    values = {params.secrecy_at_expansion: secrecy}
    for t in range(len(TERM_ORDER)):
        values[params.term_offsets[t]] = offsets[t]
        for user in range(k):
            values[params.term_weights[t][user]] = weights[t, user]
    return values, WindowRates(schedule, secrecy)


def secrecy_floor(context, rates: WindowRates) -> np.ndarray:
    """R_min^sec with margin where a pair transmits, `SILENT_FLOOR` where it is silent.

    Never above the iterate's own rate less `ROOM` of the margin, so the iterate is strictly
    feasible: with the floor exactly at its rate (where the last solve left it) Clarabel often
    stalls; a tenth of the margin below it, it does not. [rate unit]
    """
    margin = context.settings.relative_margin
    floor = context.scenario.min_secrecy_rate_bps * (1.0 + margin) / context.units.rate_bps
    room = ROOM * margin * floor
    return np.where(rates.schedule, np.minimum(floor, rates.secrecy - room), SILENT_FLOOR)


def uav_cpu_cap(context, rates: WindowRates) -> float:
    """F_S^max / C_S with margin, never below the iterate's own load (plus room). [rate unit]"""
    s = context.scenario
    margin = context.settings.relative_margin
    cap = s.max_uav_cpu_hz / (s.uav_cycles_per_bit * context.units.rate_bps) * (1.0 - margin)
    return max(cap, rates.secrecy.sum(axis=1).max() + ROOM * margin * cap)


class PowerParams(NamedTuple):
    bounds: SecrecyBoundParams
    secrecy_floor: cp.Parameter  # (W, K) see `secrecy_floor` [rate unit]
    local_bits: cp.Parameter  # (W, K) [bit unit]
    uav_cpu_cap: cp.Parameter  # () F_S^max / C_S [rate unit]
    compute_energy_cap: cp.Parameter  # () UAV energy for the window's computing / CUBE_SCALE^3
    energy_cost_per_power: cp.Parameter  # () energy of one slot at P_max, in objective units
    progress: ProgressParams


class PowerVariables(NamedTuple):
    power: cp.Variable  # (W, K) p_k(n) / P_max
    progress: ProgressVariables


class PowerWindowProblem(NamedTuple):
    problem: cp.Problem
    params: PowerParams
    variables: PowerVariables
    lower: cp.Expression  # (W, K) the secrecy lower bound, for reading the solution
    upper: cp.Expression  # (W, K) the upper bound


def build_power_problem(size: int, num_users: int) -> PowerWindowProblem:
    """The power subproblem of a window of `size` slots, with every datum a parameter (DPP)."""
    shape = (size, num_users)
    power = cp.Variable(shape, nonneg=True, name="power")
    bounds = secrecy_bound_params(size, num_users)
    lower, upper = secrecy_rate_bounds(
        power, bounds.term_offsets, bounds.term_weights, bounds.secrecy_at_expansion
    )
    local_bits = cp.Parameter(shape, nonneg=True, name="local_bits")
    progress, progress_variables, progress_constraints, progress_objective = progress_part(
        local_bits + lower, size, num_users
    )
    params = PowerParams(
        bounds=bounds,
        secrecy_floor=cp.Parameter(shape, name="secrecy_floor"),
        local_bits=local_bits,
        uav_cpu_cap=cp.Parameter(nonneg=True, name="uav_cpu_cap"),
        compute_energy_cap=cp.Parameter(nonneg=True, name="compute_energy_cap"),
        energy_cost_per_power=cp.Parameter(nonneg=True, name="energy_cost_per_power"),
        progress=progress,
    )
    constraints = [
        power <= 1.0,  # eq. (26e) (eq:1e)
        lower >= params.secrecy_floor,  # eq. (13) (ratesec) for every scheduled transmission
        cp.sum(upper, axis=1) <= params.uav_cpu_cap,  # eq. (17) (Lkoff)
        cp.sum(cp.power(upper / CUBE_SCALE, 3)) <= params.compute_energy_cap,  # eq. (20) (ESN)
        *progress_constraints,
    ]
    objective = params.energy_cost_per_power * cp.sum(power) + progress_objective
    problem = cp.Problem(cp.Minimize(objective), constraints)
    return PowerWindowProblem(
        problem, params, PowerVariables(power, progress_variables), lower, upper
    )


def power_values(context, iterate, window, params: PowerParams) -> dict:
    """Every parameter's value for the window at the iterate (see the module docstring)."""
    s = context.scenario
    units = context.units
    live = slice(window.start, window.stop)
    values, rates = secrecy_bound_values(context, iterate, window, params.bounds)
    window_computing = float(iterate.flows.uav_computing_energy_j[live].sum())
    other_energy = iterate.uav_energy_used_j - window_computing
    energy_cap = s.uav_energy_budget_j * (1.0 - context.settings.relative_margin) - other_energy
    values.update(
        {
            params.secrecy_floor: secrecy_floor(context, rates),
            params.local_bits: delivered_or_idle(
                pad_rows(iterate.flows.local_bits[live], window.size) / units.bits,
                pad_rows(iterate.active[live], window.size),
            ),
            params.uav_cpu_cap: uav_cpu_cap(context, rates),
            # Never tighter than the iterate's own computing energy (plus room).
            params.compute_energy_cap: max(
                energy_cap,
                window_computing + ROOM * context.settings.relative_margin * energy_cap,
            )
            / (units.compute_energy_j * CUBE_SCALE**3),
            params.energy_cost_per_power: transmit_cost_per_power(context),
        }
    )
    values.update(progress_values(context, iterate, window, params.progress))
    return values


def transmit_cost_per_power(context) -> float:
    """The users' energy of one slot at P_max, in objective units (`Context.objective_unit`)."""
    s = context.scenario
    energy_j = transmit_energy_j(context.units.power_w, s.slot_s, context.time_share)
    return context.energy_weight_per_j * energy_j
