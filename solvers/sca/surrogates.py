"""Surrogates of the model's equations, the pieces the convex subproblems are made of.

The solver computes no physics of its own: every value it expands around comes from `model/`,
and the expressions that must be cvxpy expressions (logarithms of affine functions, squares,
cubes) restate a model equation in a form cvxpy accepts. Each surrogate's docstring names the
model function it stands for and says whether it is a bound (and which way) or a first-order
model; `tests/test_sca_surrogates.py` checks each against that model function.

Power block: the secrecy rate as a difference of concave functions (`secrecy_dc_form`), bounded
below and above by linearising one side (`secrecy_rate_bounds`). Trajectory block: models of the
secrecy rate in the UAV position, first order with a curvature margin
(`secrecy_rate_position_model`), used inside a trust region; the collision distance linearised
from outside (`collision_linearization`, a lower bound); the propulsion power bounded above
through a slack (`PropulsionBound` and `induced_slack_expansion`).
"""

from __future__ import annotations

from typing import NamedTuple

import cvxpy as cp
import numpy as np

from model.propulsion import induced_power_w
from model.rates import sic_decoded_after
from model.transition import slot_flows

__all__ = [
    "LogTerm",
    "PositionModel",
    "PropulsionBound",
    "SecrecyDCForm",
    "collision_linearization",
    "induced_slack_expansion",
    "log_term_value",
    "normalized_terms",
    "secrecy_dc_form",
    "secrecy_rate_bounds",
    "secrecy_rate_position_model",
]


# --- the secrecy rate in the powers -----------------------------------------------------------
class LogTerm(NamedTuple):
    """An affine function X(p) = offset + weights @ p of the powers, the argument of a log."""

    offset_w: np.ndarray  # (..., K) the constant part: noise, and at E the jamming [W]
    weights: np.ndarray  # (..., K, K) [k, l]: gain of user l's power in user k's term [1]


class SecrecyDCForm(NamedTuple):
    """R^sec_k / (B s / ln 2) = ln X_S^tot - ln X_S^int - ln X_E^tot + ln X_E^int.

    1 + SINR at S is X_S^tot / X_S^int (signal, interference and noise over interference and
    noise), and likewise at E for the worst-case SINR: the difference of the two rates is a
    difference of concave functions of the powers, for a fixed SIC order at S (it depends on the
    gains only, so on the UAV position, which the power block holds fixed).
    """

    uav_total: LogTerm
    uav_interference: LogTerm
    eve_total: LogTerm
    eve_interference: LogTerm


# The order in which the four terms are stacked everywhere below; the first two enter the
# secrecy rate with a plus sign (kept exact in the lower bound), the last two with a minus sign.
TERM_ORDER = ("uav_total", "eve_interference", "uav_interference", "eve_total")


def secrecy_dc_form(scenario, positions, gain_to_uav, *, noma: bool) -> SecrecyDCForm:
    """The model's secrecy rate as a difference of logarithms of affine functions of the powers.

    Restates `model.rates.uav_sinr` (eq. (4) (SNRkS), SIC by `sic_decoded_after`) and
    `model.rates.eve_worst_case_sinr` (R^ub_{k,E}, interference only from users weaker at E
    everywhere in the disk) as 1 + SINR = X^tot / X^int, so that with `rate_bps` and
    `secrecy_rate_bps` the rate is the `SecrecyDCForm` identity (while it is positive). With TDMA
    there is no interference: X^int is the noise at S and the jamming floor at E.

    A user the eavesdropper can sit on has h^ub_{k,E} = +inf (`model.rates.EveChannels`): its
    X_E^tot is infinite whenever it sends, so it can never be scheduled (the iterates keep it
    silent, `solvers.sca.context.make_iterate`); the weights are selected rather than masked by
    a product, so that its infinite gain leaves no NaN (inf * 0) in anyone else's terms.

    Parameters
    ----------
    scenario : Scenario
    positions : model.transition.Positions
        The users and the eavesdropper's worst-case channels.
    gain_to_uav : array_like
        (..., K) gains h_{k,S} at the UAV's position in each slot. [1]
    noma : bool
        NOMA at S, or the TDMA benchmark.
    """
    gain = np.asarray(gain_to_uav, dtype=float)
    shape, k = gain.shape, gain.shape[-1]
    own = np.eye(k, dtype=bool)
    eve = positions.eve
    if noma:
        uav_interference = sic_decoded_after(gain) * gain[..., None, :]
        eve_interference = np.broadcast_to(
            np.where(eve.weaker_everywhere, eve.user_gain_lb[..., None, :], 0.0), (*shape, k)
        )
    else:
        uav_interference = np.zeros((*shape, k))
        eve_interference = np.zeros((*shape, k))
    uav_noise = np.full(shape, scenario.noise_at_uav_w)
    eve_floor = np.full(
        shape, eve.jammer_gain_lb * scenario.jammer_power_w + scenario.noise_at_eve_w
    )
    return SecrecyDCForm(
        uav_total=LogTerm(uav_noise, uav_interference + own * gain[..., None, :]),
        uav_interference=LogTerm(uav_noise, uav_interference),
        eve_total=LogTerm(
            eve_floor, eve_interference + np.where(own, eve.user_gain_ub[..., None, :], 0.0)
        ),
        eve_interference=LogTerm(eve_floor, eve_interference),
    )


def log_term_value(term: LogTerm, power_w) -> np.ndarray:
    """X(p) of a `LogTerm`; a silent user adds nothing, even over an infinite gain. [W]"""
    power = np.asarray(power_w)
    weights = np.where(power[..., None, :] == 0.0, 0.0, term.weights)
    return term.offset_w + np.einsum("...kl,...l->...k", weights, power)


def normalized_terms(form: SecrecyDCForm, power_w, power_unit_w: float, schedule):
    """The four terms divided by their values at the expansion point p0, for scaled powers.

    X(p) / X(p0) = offset / X(p0) + sum_l (weights[k, l] P_unit / X_k(p0)) p_l / P_unit, so that
    each argument is 1 at p0 and its logarithm and its linearisation share one set of
    coefficients. A silent (unscheduled) user's terms are the constant 1 (offset 1, weights 0),
    so its surrogate is the constant 0, the model's secrecy rate of a silent user; and its power
    has weight 0 in everyone's terms, so in the subproblem it only costs energy and the optimum
    leaves it at 0 (no bound has to pin it there).

    Returns
    -------
    offsets : numpy.ndarray
        (4, ..., K) in `TERM_ORDER`. [1]
    weights : numpy.ndarray
        (4, K, ..., K): [term, l, ..., k] the coefficient of p_l / P_unit in term k. [1]
    """
    schedule = np.asarray(schedule, dtype=bool)
    pairs = schedule[..., :, None] & schedule[..., None, :]  # both users of [k, l] scheduled
    offsets, weights = [], []
    for name in TERM_ORDER:
        term = getattr(form, name)
        at_expansion = log_term_value(term, power_w)
        offsets.append(np.where(schedule, term.offset_w / at_expansion, 1.0))
        scaled = term.weights * (power_unit_w / at_expansion)[..., None]
        weights.append(np.moveaxis(np.where(pairs, scaled, 0.0), -1, 0))
    return np.stack(offsets), np.stack(weights)


def secrecy_rate_bounds(power, offsets, weights, rate_at_expansion):
    """cvxpy lower and upper bounds of the model's secrecy rate, both tight at the expansion.

    Stands for `model.rates.secrecy_rate_bps` of `rate_bps(uav_sinr(...))` and
    `rate_bps(eve_worst_case_sinr(...))` (the `SecrecyDCForm`), in units of B s / ln 2 (so a
    log needs no coefficient). With x_t = X_t(p) / X_t(p0) (each 1 at p0):

    - lower = R0 + ln x_S^tot + ln x_E^int - (x_S^int - 1) - (x_E^tot - 1): each subtracted
      concave ln x replaced by its tangent x - 1 >= ln x, so lower <= the rate everywhere and
      is concave (the secrecy constraint and the data it credits);
    - upper = R0 + (x_S^tot - 1) + (x_E^int - 1) - ln x_S^int - ln x_E^tot: the added concave
      terms replaced by their tangents, so upper >= the rate everywhere and is convex (the UAV's
      CPU and computing energy it charges).

    Parameters
    ----------
    power : cvxpy expression
        (W, K) powers in units of P_max.
    offsets : sequence of cvxpy.Parameter
        Four (W, K) offsets, in `TERM_ORDER`.
    weights : sequence of sequence of cvxpy.Parameter
        weights[t][l] is the (W, K) coefficient of user l's power in term t.
    rate_at_expansion : cvxpy.Parameter
        (W, K) R0, the model's R_{k,S} - R^ub_{k,E} at the expansion point: its secrecy rate
        before the [.]^+ (0 where unscheduled). Then lower <= R_{k,S} - R^ub_{k,E} <= R^sec_k
        <= max(upper, 0) everywhere.

    Returns
    -------
    (cvxpy expression, cvxpy expression)
        The (W, K) lower and upper bounds.
    """
    rows, users = power.shape
    ratio = {
        name: offsets[t]
        + sum(cp.multiply(weights[t][user], power[:, [user]]) for user in range(users))
        for t, name in enumerate(TERM_ORDER)
    }
    # One logarithm over the stacked arguments: one exponential-cone block for cvxpy to format.
    logs = cp.log(cp.vstack([ratio[name] for name in TERM_ORDER]))
    log_of = {name: logs[t * rows : (t + 1) * rows] for t, name in enumerate(TERM_ORDER)}
    lower = (
        rate_at_expansion
        + log_of["uav_total"]
        + log_of["eve_interference"]
        - (ratio["uav_interference"] - 1.0)
        - (ratio["eve_total"] - 1.0)
    )
    upper = (
        rate_at_expansion
        + (ratio["uav_total"] - 1.0)
        + (ratio["eve_interference"] - 1.0)
        - log_of["uav_interference"]
        - log_of["eve_total"]
    )
    return lower, upper


# --- the secrecy rate in the UAV position -----------------------------------------------------
class PositionModel(NamedTuple):
    """The secrecy rates near the expansion positions, from the model's own rates."""

    rate_bps: np.ndarray  # (W, K) R^sec_k(n) at q0 [bit/s]
    gradient: np.ndarray  # (W, K, 3) dR^sec_k(n) / dq_S(n) [bit/s/m]
    curvature: np.ndarray  # (W, K) sum of |d^2 R^sec_k(n) / dq_i^2| over the axes [bit/s/m^2]


def secrecy_rate_position_model(context, positions_m, power_w, active, step_m: float = 1e-2):
    """R^sec_k(n) in q_S(n): value, gradient and curvature by central differences.

    From the model's slot rates (`model.transition.slot_flows`); R^ub_{k,E} does not depend on
    the UAV, so these are the derivatives of R_{k,S}. The trajectory block models a rate as
    R0 + g . d -/+ (c/2) |d|^2 with c a factor times the curvature measured at q0:
    a lower (upper) model where the rate's curvature stays within that over the step. That is
    an estimate, not a bound (the curvature varies, and a SIC order at S may flip), so the
    block uses it only inside a trust region whose steps the model itself accepts or rejects,
    and the driver adapts the factor c / curvature to how the model's verdicts turn out.

    Parameters
    ----------
    context : solvers.sca.context.Context
    positions_m : numpy.ndarray
        (W, 3) q_S(n) of the slots. [m]
    power_w : numpy.ndarray
        (W, K) the powers in those slots. [W]
    active : numpy.ndarray
        (W, K) which users start each slot with data.
    step_m : float
        Half-width of the central differences. [m]
    """
    steps = np.concatenate([np.zeros((1, 3)), step_m * np.eye(3), -step_m * np.eye(3)])
    probes = positions_m[None, :, :] + steps[:, None, :]
    flows = slot_flows(
        context.scenario,
        context.positions,
        probes,
        probes,
        np.broadcast_to(power_w, (7, *power_w.shape)),
        np.zeros((7, *power_w.shape)),
        True,
        np.broadcast_to(active, (7, *active.shape)),
        scheme=context.scheme,
    )
    rate = flows.secrecy_rate_bps
    forward, backward = rate[1:4], rate[4:7]
    gradient = (forward - backward) / (2.0 * step_m)
    second = np.abs(forward + backward - 2.0 * rate[0]) / step_m**2
    return PositionModel(rate[0], np.moveaxis(gradient, 0, -1), second.sum(axis=0))


def collision_linearization(scenario, positions_m):
    """Value and gradient of the distance to the eavesdropper's disk, eq. (26b) (eq:1b).

    From `model.geometry.distance_to_disk_m` and `distance_to_disk_gradient`. The distance to a
    convex set is convex, so d(q0) + g(q0) . (q - q0) <= d(q) everywhere: requiring the
    linearisation to be at least d_min is a conservative (inner) restriction of the constraint.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        (W,) distances [m] and (W, 3) gradients [1].
    """
    disk = scenario.eve_disk
    return disk.distance_m(positions_m), disk.distance_gradient(positions_m)


# --- propulsion -------------------------------------------------------------------------------
class PropulsionBound(NamedTuple):
    """Coefficients of the convex bound of `model.propulsion.propulsion_power_w`.

    P(v) = P_0 + blade_per_speed2 v^2 + induced_w y*(v) + parasite_per_speed3 v^3 (Zeng, Xu and
    Zhang 2019), restated because the trajectory block needs the convex terms as cvxpy
    expressions; y* = v_i / v_0 is bounded through the slack of `induced_slack_expansion`.
    """

    hover_blade_w: float  # P_0 [W]
    blade_per_speed2: float  # 3 P_0 / U_tip^2 [W s^2/m^2]
    induced_w: float  # P_i [W]
    parasite_per_speed3: float  # d_0 rho s A / 2 [W s^3/m^3]
    induced_speed_mps: float  # v_0 [m/s]

    @classmethod
    def of(cls, scenario) -> PropulsionBound:
        s = scenario
        return cls(
            hover_blade_w=s.blade_profile_power_w,
            blade_per_speed2=3.0 * s.blade_profile_power_w / s.rotor_tip_speed_mps**2,
            induced_w=s.induced_power_w,
            parasite_per_speed3=0.5
            * s.fuselage_drag_ratio
            * s.air_density_kgpm3
            * s.rotor_solidity
            * s.rotor_disc_area_m2,
            induced_speed_mps=s.hover_induced_speed_mps,
        )


def induced_slack_expansion(speed_mps, scenario):
    """The slack y0 of the induced power at the expansion speeds, from the model itself.

    The propulsion power of `model.propulsion.propulsion_power_w` is
    P(v) = blade(v) + P_i y*(v) + parasite(v), where y* = v_i / v_0 solves
    y^-2 = y^2 + v^2 / v_0^2 (Zeng, Xu and Zhang 2019). The trajectory block bounds P from
    above by blade(v) + P_i y + parasite(v) with the convex constraint

        y^-2 <= y0^2 + 2 y0 (y - y0) + (|u0|^2 + 2 u0 . (u - u0)) / (delta_t v_0)^2,

    u the displacement of the slot and u0 its expansion value: the right-hand side is the
    tangent (a lower bound) of the convex y^2 + |u|^2 / (delta_t v_0)^2, so every feasible y is
    at least y*(v) and the bound holds; it is tight at u0 with y = y0. The value y0 = y*(v0) is
    taken from the model's induced term: `model.propulsion.induced_power_w` / P_i.

    Returns
    -------
    numpy.ndarray
        y0, shape of `speed_mps`. [1]
    """
    speed = np.asarray(speed_mps, dtype=float)
    return induced_power_w(speed, scenario) / scenario.induced_power_w
