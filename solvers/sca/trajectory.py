"""The trajectory block: the UAV's positions over a window, the powers and CPUs fixed.

A model of the rates inside a trust region. The secrecy rates depend on the UAV position
through the probabilistic-LoS gain, for which there is no simple bound, so each scheduled
user's rate is modelled as R0 + g . d - (c/2) |d|^2 where it is credited and must be secure, and
R0 + g . d + (c/2) |d|^2 where the UAV is charged for it, with d = q_S(n) - q0_S(n) and g and the
curvature margin c (a factor times the curvature at q0) from
`surrogates.secrecy_rate_position_model`, inside a box |d| <= rho per coordinate. Without the
margin the model overestimates the data wherever the rate is concave in the position, and with
the users' completions left tight by the power block almost every step would leave one
unfinished. The driver accepts a step only when the model's merit falls by at least
`accept_ratio` of the fall this model predicts; on a rejection it halves rho and doubles the
curvature factor, and where the model turns out much too cautious (the merit falls more than
twice what it predicts) it halves the factor.

The rest is exact or conservative: the speed bound eq. (26a) (eq:1a) is a second-order cone, the
altitude bounds eq. (26d) (eq:1d) are linear, and the propulsion energy is the upper bound of
`surrogates.induced_slack_expansion`. Collision avoidance eq. (26b) (eq:1b) holds along each flight
q_S(n) -> q_S(n+1), not only at its ends, through a convex sufficient condition: with y_n the
disk's point nearest the iterate's flight, at its nearest point p_n, and g_n the unit normal from
y_n to p_n (`surrogates.collision_linearization` at p_n), both ends must satisfy
g_n . (q - y_n) >= d_min. That half-space does not meet the keep-out region (d < d_min), and it
is convex, so the whole new flight lies in it and clears; at the iterate the flight lies in it
already (g_n separates the disk from the flight, with the gap d(p_n) >= d_min).

The power block leaves many transmissions exactly at R_min^sec, and any move that lowers one of
those rates breaks its secrecy; the driver therefore lets a step that the model rejects for
secrecy alone raise the affected powers to the least secure ones (`schedule.restore_secrecy`)
before it judges the step again.

Positions are in units of V_max delta_t, the longest step, so the speed bound reads |step| <= 1.
Slot s's rate depends on q_S(s) and its flight ends at q_S(s+1); a window moves q_S(s) ..
q_S(s+W-1) for s >= 1 (q_S(0) is the scenario's) between the fixed q_S(s-1) and q_S(s+W).
Where the UAV's mission ends early (slots M .. N-1 not serving), the positions after q_S(M) and
the flights after slot M-1 are dead like those past the plan's end: unbounded, uncharged, and
not written back by the driver; the subproblem sees them as the UAV staying at q_S(M), whatever
the plan holds there.
"""

from __future__ import annotations

from typing import NamedTuple

import cvxpy as cp
import numpy as np

from model.geometry import speed_mps
from solvers.sca.margins import ROOM
from solvers.sca.power import CUBE_SCALE, WindowRates, secrecy_floor, uav_cpu_cap
from solvers.sca.surrogates import (
    PropulsionBound,
    collision_linearization,
    induced_slack_expansion,
    secrecy_rate_position_model,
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
    "TrajectoryParams",
    "TrajectoryWindowProblem",
    "build_trajectory_problem",
    "flight_halfspaces",
    "trajectory_values",
]

# Speed bound of a segment past the plan's end or the UAV's mission, where the positions do not
# matter. [length unit]
LOOSE_STEP = 1e3


class TrajectoryParams(NamedTuple):
    position_before: cp.Parameter  # (1, 3) q_S(s-1), fixed
    position_after: cp.Parameter  # (1, 3) q_S(s+W), fixed
    position_expansion: cp.Parameter  # (W, 3) q0_S(s .. s+W-1)
    trust_radius: cp.Parameter  # () rho
    rate_offset: cp.Parameter  # (W, K) r0 - g . q0 of each first-order rate [rate unit]
    rate_gradient: tuple  # 3 x (W, K) g along x, y, z [rate unit per length unit]
    rate_curvature: cp.Parameter  # (W, K) c/2 of the curvature margin [rate unit / length^2]
    secrecy_floor: cp.Parameter  # (W, K) see `power.secrecy_floor`
    local_bits: cp.Parameter  # (W, K) [bit unit]
    uav_cpu_cap: cp.Parameter  # ()
    altitude_low: cp.Parameter  # (W,) Z_min with margin
    altitude_high: cp.Parameter  # (W,)
    collision_offset: cp.Parameter  # (W+1,) -g_n . y_n of each segment's half-space
    collision_gradient: tuple  # 3 x (W+1,) g_n
    collision_floor_start: cp.Parameter  # (W+1,) d_min with margin at each segment's start
    collision_floor_end: cp.Parameter  # (W+1,) and at its end
    speed_cap: cp.Parameter  # (W+1,) longest step of each segment
    slack_constant: cp.Parameter  # (W+1,) -y0^2 - c^2 |u0|^2 of the slack's tangent
    slack_slope: cp.Parameter  # (W+1,) 2 y0
    slack_step: tuple  # 3 x (W+1,) 2 c^2 u0 along x, y, z
    blade_energy: cp.Parameter  # (W+1,) energy of |step|^2 in each live segment
    induced_energy: cp.Parameter  # (W+1,) energy of the slack y in each live segment
    parasite_energy: cp.Parameter  # (W+1,) energy of |step|^3 in each live segment
    energy_cap: cp.Parameter  # () UAV energy the window may use
    progress: ProgressParams


class TrajectoryVariables(NamedTuple):
    positions: cp.Variable  # (W+2, 3) q_S(s-1 .. s+W)
    step: cp.Variable  # (W, 3) q_S(s .. s+W-1) - q0_S
    induced: cp.Variable  # (W+1,) slack y of each segment's induced power
    charged: cp.Variable  # (W, K) the UAV's computing load, >= the first-order rate
    progress: ProgressVariables


class TrajectoryWindowProblem(NamedTuple):
    problem: cp.Problem
    params: TrajectoryParams
    variables: TrajectoryVariables
    rates: cp.Expression  # (W, K) the modelled secrecy rates credited


def build_trajectory_problem(size: int, num_users: int) -> TrajectoryWindowProblem:
    """The trajectory subproblem of a window of `size` positions, every datum a parameter."""
    shape = (size, num_users)

    def vector(length, name, **kind):
        return cp.Parameter(length, name=name, **kind)

    params = TrajectoryParams(
        position_before=cp.Parameter((1, 3), name="position_before"),
        position_after=cp.Parameter((1, 3), name="position_after"),
        position_expansion=cp.Parameter((size, 3), name="position_expansion"),
        trust_radius=cp.Parameter(nonneg=True, name="trust_radius"),
        rate_offset=cp.Parameter(shape, name="rate_offset"),
        rate_gradient=tuple(cp.Parameter(shape, name=f"rate_gradient_{c}") for c in "xyz"),
        rate_curvature=cp.Parameter(shape, nonneg=True, name="rate_curvature"),
        secrecy_floor=cp.Parameter(shape, name="secrecy_floor"),
        local_bits=cp.Parameter(shape, nonneg=True, name="local_bits"),
        uav_cpu_cap=cp.Parameter(nonneg=True, name="uav_cpu_cap"),
        altitude_low=vector(size, "altitude_low"),
        altitude_high=vector(size, "altitude_high"),
        collision_offset=vector(size + 1, "collision_offset"),
        collision_gradient=tuple(vector(size + 1, f"collision_gradient_{c}") for c in "xyz"),
        collision_floor_start=vector(size + 1, "collision_floor_start"),
        collision_floor_end=vector(size + 1, "collision_floor_end"),
        speed_cap=vector(size + 1, "speed_cap", nonneg=True),
        slack_constant=vector(size + 1, "slack_constant"),
        slack_slope=vector(size + 1, "slack_slope", nonneg=True),
        slack_step=tuple(vector(size + 1, f"slack_step_{c}") for c in "xyz"),
        blade_energy=vector(size + 1, "blade_energy", nonneg=True),
        induced_energy=vector(size + 1, "induced_energy", nonneg=True),
        parasite_energy=vector(size + 1, "parasite_energy", nonneg=True),
        energy_cap=cp.Parameter(nonneg=True, name="energy_cap"),
        progress=None,
    )
    positions = cp.Variable((size + 2, 3), name="positions")
    step = cp.Variable((size, 3), name="step")
    induced = cp.Variable(size + 1, nonneg=True, name="induced")
    charged = cp.Variable(shape, nonneg=True, name="charged")
    moving = positions[1 : size + 1]
    steps = positions[1:] - positions[:-1]  # (W+1, 3): the flight of slots s-1 .. s+W-1
    step_length = cp.norm(steps, 2, axis=1)
    linear = params.rate_offset + sum(
        cp.multiply(params.rate_gradient[c], moving[:, [c]]) for c in range(3)
    )
    margin = cp.multiply(
        params.rate_curvature, cp.reshape(cp.sum(cp.square(step), axis=1), (size, 1), order="C")
    )
    rates = linear - margin  # credited, and held to the secrecy floor
    charged_rates = linear + margin  # what the UAV computes

    def clearance(ends):  # g_n . (q - y_n) at one end of each segment
        return params.collision_offset + sum(
            cp.multiply(params.collision_gradient[c], ends[:, c]) for c in range(3)
        )

    slack_tangent = (
        params.slack_constant
        + cp.multiply(params.slack_slope, induced)
        + sum(cp.multiply(params.slack_step[c], steps[:, c]) for c in range(3))
    )
    flight_energy = (
        cp.sum(cp.multiply(params.blade_energy, cp.sum(cp.square(steps), axis=1)))
        + params.induced_energy @ induced
        + cp.sum(cp.multiply(params.parasite_energy, cp.power(step_length, 3)))
    )
    progress, progress_variables, progress_constraints, progress_objective = progress_part(
        params.local_bits + rates, size, num_users
    )
    params = params._replace(progress=progress)
    constraints = [
        positions[:1] == params.position_before,
        positions[size + 1 :] == params.position_after,
        moving == params.position_expansion + step,
        cp.abs(step) <= params.trust_radius,
        step_length <= params.speed_cap,  # eq. (26a) (eq:1a)
        moving[:, 2] >= params.altitude_low,  # eq. (26d) (eq:1d)
        moving[:, 2] <= params.altitude_high,
        # eq. (26b) (eq:1b), conservative
        clearance(positions[:-1]) >= params.collision_floor_start,
        clearance(positions[1:]) >= params.collision_floor_end,
        rates >= params.secrecy_floor,  # eq. (13) (ratesec)
        charged >= charged_rates,
        cp.sum(charged_rates, axis=1) <= params.uav_cpu_cap,  # eq. (17) (Lkoff)
        cp.power(induced, -2) <= slack_tangent,  # the propulsion bound's slack
        # eq. (20) (ESN)
        flight_energy + cp.sum(cp.power(charged / CUBE_SCALE, 3)) <= params.energy_cap,
        *progress_constraints,
    ]
    problem = cp.Problem(cp.Minimize(progress_objective), constraints)
    variables = TrajectoryVariables(positions, step, induced, charged, progress_variables)
    return TrajectoryWindowProblem(problem, params, variables, rates)


def flight_halfspaces(scenario, start_m, end_m):
    """The half-space g . q + c >= d_min that keeps each flight `start_m` -> `end_m` (J, 3)
    clear of the eavesdropper's disk when both its ends lie in it (the module docstring).

    g is the unit normal from the disk's point y nearest the flight to the flight's nearest point
    p (`surrogates.collision_linearization` at p) and c = -g . y, so g . q + c is the distance
    to the disk linearised at p, which at p is the flight's least distance d(p). y maximises
    g . y over the disk, so the half-space g . q + c >= d_min keeps d_min from every disk point,
    and the flight lies in g . q + c >= d(p) (g separates it from the disk).

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        (J, 3) normals g [1] and (J,) offsets c [m].
    """
    s = scenario
    nearest_m = s.eve_disk.segment_closest_point_m(start_m, end_m)
    distance_m, normal = collision_linearization(s, nearest_m)
    return normal, distance_m - np.einsum("jc,jc->j", normal, nearest_m)


def trajectory_values(
    context, iterate, window, params: TrajectoryParams, radius_m: float, curvature_factor: float
) -> dict:
    """Every parameter's value for the window at the iterate.

    `radius_m` is the trust region's half-width [m]; `curvature_factor` multiplies the
    curvature measured at the iterate in the rates' margin (see the module docstring).
    """
    s = context.scenario
    units = context.units
    margin = context.settings.relative_margin
    w = window.size
    plan_slots = iterate.num_slots
    # Positions and flights are judged while the UAV serves: q_S(0 .. M) and slots 0 .. M-1
    # (M = N unless the start's mission ends early; the tail's positions are then dead).
    serving_slots = iterate.serving_slots
    start, stop = window.start, window.stop
    length = units.length_m
    positions_m = iterate.plan.positions_m  # (N+1, 3)
    if serving_slots < plan_slots:  # the dead tail seen as the UAV staying at q_S(M)
        positions_m = positions_m.copy()
        positions_m[serving_slots + 1 :] = positions_m[serving_slots]

    # Rows j = 0 .. W-1 are q_S(start + j); those past q_S(N) are dead.
    moving_m = pad_rows(positions_m[start : min(start + w, plan_slots + 1)], w, edge=True)
    position_live = start + np.arange(w) <= serving_slots
    after_m = positions_m[min(start + w, plan_slots)]
    before_m = positions_m[start - 1]

    # First-order secrecy rates of the scheduled pairs (rate rows are slots start + j < N).
    live = slice(start, stop)
    schedule = pad_rows(iterate.transmitting[live], w).astype(bool)
    active = pad_rows(iterate.active[live], w).astype(bool)
    power_w = pad_rows(iterate.effective_power_w[live], w)
    model = secrecy_rate_position_model(context, moving_m, power_w, active)
    rates = WindowRates(schedule, np.where(schedule, model.rate_bps / units.rate_bps, 0.0))
    gradient = np.where(schedule[..., None], model.gradient * (length / units.rate_bps), 0.0)
    curvature = model.curvature * (length**2 / units.rate_bps) * schedule
    moving = moving_m / length

    # The position bounds keep their margins even where the iterate is closer to the bound
    # than that: every bounded position can move, so the subproblem can still meet them.
    collision_floor = s.min_eve_distance_m * (1.0 + margin) / length
    altitude = moving[:, 2]
    z_low = s.min_altitude_m * (1.0 + margin) / length
    z_high = s.max_altitude_m * (1.0 - margin) / length

    # Segments j = 0 .. W: the flight of slot start - 1 + j, live if that slot is in the plan.
    all_positions = np.vstack([before_m[None, :], moving_m, after_m[None, :]])
    steps = np.diff(all_positions, axis=0) / length
    segment_live = start - 1 + np.arange(w + 1) < serving_slots
    # Each segment's half-space (module docstring). A fixed end (q_S(s-1), q_S(s+W)) or a dead
    # segment gets a floor below its value: the iterate is feasible, so a fixed end of a live
    # flight is at least d_min into the half-space already.
    distance_gradient, collision_offset_m = flight_halfspaces(
        s, all_positions[:-1], all_positions[1:]
    )
    collision_offset = collision_offset_m / length
    clearance = collision_offset + np.einsum(
        "jc,ijc->ij", distance_gradient, np.stack([all_positions[:-1], all_positions[1:]]) / length
    )  # (2, W+1): each segment's start and end
    moving_end = np.stack([np.arange(w + 1) >= 1, np.arange(w + 1) < w])
    collision_floors = np.where(moving_end & segment_live, collision_floor, clearance - 1.0)
    step_length = np.linalg.norm(steps, axis=1)
    speed_cap = np.where(segment_live, 1.0 - margin, LOOSE_STEP)
    induced0 = induced_slack_expansion(
        speed_mps(all_positions[:-1], all_positions[1:], s.slot_s), s
    )
    tangent_scale = (length / (s.slot_s * s.hover_induced_speed_mps)) ** 2
    bound = PropulsionBound.of(s)
    energy_unit = units.compute_energy_j * CUBE_SCALE**3
    live_segments = np.flatnonzero(segment_live)
    flight = iterate.flows.flight_energy_j
    segment_slots = start - 1 + live_segments
    window_flight = float(flight[segment_slots].sum())
    window_computing = float(iterate.flows.uav_computing_energy_j[live].sum())
    other = iterate.uav_energy_used_j - window_flight - window_computing
    hover_blade = s.slot_s * bound.hover_blade_w * live_segments.size
    energy_cap = s.uav_energy_budget_j * (1.0 - margin) - other - hover_blade
    # Never tighter than the iterate (plus room): its window energy under the (tight) bound.
    current = window_flight + window_computing - hover_blade + ROOM * margin * energy_cap

    values = {
        params.position_before: before_m[None, :] / length,
        params.position_after: after_m[None, :] / length,
        params.position_expansion: moving,
        params.trust_radius: radius_m / length,
        params.rate_offset: rates.secrecy - np.einsum("wkc,wc->wk", gradient, moving),
        params.rate_curvature: 0.5 * curvature_factor * curvature,
        params.secrecy_floor: secrecy_floor(context, rates),
        params.local_bits: delivered_or_idle(
            pad_rows(iterate.flows.local_bits[live], w) / units.bits, active
        ),
        params.uav_cpu_cap: uav_cpu_cap(context, rates),
        params.altitude_low: np.where(position_live, z_low, altitude - 1.0),
        params.altitude_high: np.where(position_live, z_high, altitude + 1.0),
        params.collision_offset: collision_offset,
        params.collision_floor_start: collision_floors[0],
        params.collision_floor_end: collision_floors[1],
        params.speed_cap: speed_cap,
        params.slack_constant: -(induced0**2) - tangent_scale * step_length**2,
        params.slack_slope: 2.0 * induced0,
        params.blade_energy: segment_live
        * (s.slot_s * bound.blade_per_speed2 * (length / s.slot_s) ** 2 / energy_unit),
        params.induced_energy: segment_live * (s.slot_s * bound.induced_w / energy_unit),
        params.parasite_energy: segment_live
        * (s.slot_s * bound.parasite_per_speed3 * (length / s.slot_s) ** 3 / energy_unit),
        params.energy_cap: max(energy_cap, current) / energy_unit,
    }
    for c in range(3):
        values[params.rate_gradient[c]] = gradient[..., c]
        values[params.collision_gradient[c]] = distance_gradient[:, c]
        values[params.slack_step[c]] = 2.0 * tangent_scale * steps[:, c]
    values.update(progress_values(context, iterate, window, params.progress))
    return values
