"""The optimiser's surrogates against the model functions they stand for."""

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.optimize import brentq

from model.channel import ground_to_air_gain
from model.geometry import distance_to_disk_gradient, distance_to_disk_m, horizontal_distance_m
from model.propulsion import blade_power_w, parasite_power_w, propulsion_power_w
from model.rates import eve_worst_case_sinr, rate_bps, secrecy_rate_bps, uav_sinr
from model.scenario import Scenario, random_users
from model.transition import positions_of, slot_flows
from solvers.sca.context import Context
from solvers.sca.settings import SCASettings
from solvers.sca.surrogates import (
    TERM_ORDER,
    PropulsionBound,
    collision_linearization,
    induced_slack_expansion,
    log_term_value,
    normalized_terms,
    secrecy_dc_form,
    secrecy_rate_bounds,
    secrecy_rate_position_model,
)

SCENARIO = Scenario()


def random_case(seed: int, slots: int):
    """A random layout, UAV positions and powers: what the model's secrecy rate depends on."""
    rng = np.random.default_rng(seed)
    users = random_users(SCENARIO, rng)
    pos = positions_of(SCENARIO, users)
    xy = rng.uniform(0.0, 500.0, (slots, 2))
    altitude = rng.uniform(SCENARIO.min_altitude_m, SCENARIO.max_altitude_m, (slots, 1))
    positions = np.hstack([xy, altitude])
    gain = ground_to_air_gain(
        horizontal_distance_m(users, positions[:, None, :]), positions[:, None, 2], SCENARIO
    )
    return rng, pos, gain, positions


def model_rate_difference_bps(pos, gain, power_w, noma: bool):
    """R_{k,S} - R^ub_{k,E} straight from model.rates: the secrecy rate before its [.]^+."""
    s = SCENARIO
    share = 1.0 if noma else 1.0 / s.num_users
    at_uav = rate_bps(uav_sinr(gain, power_w, s.noise_at_uav_w, noma=noma), s.bandwidth_hz, share)
    at_eve = rate_bps(
        eve_worst_case_sinr(pos.eve, power_w, s.jammer_power_w, s.noise_at_eve_w, noma=noma),
        s.bandwidth_hz,
        share,
    )
    return at_uav - at_eve


def model_secrecy_bps(pos, gain, power_w, noma: bool):
    """R^sec_k = [R_{k,S} - R^ub_{k,E}]^+, eq. (ratesec), with `model.rates.secrecy_rate_bps`."""
    difference = model_rate_difference_bps(pos, gain, power_w, noma)
    return secrecy_rate_bps(difference, 0.0)


@pytest.mark.parametrize("noma", [True, False])
def test_dc_form_is_the_model_secrecy_rate(noma):
    rng, pos, gain, _ = random_case(1, 40)
    power = rng.uniform(0.0, SCENARIO.max_tx_power_w, gain.shape) * (rng.random(gain.shape) < 0.7)
    form = secrecy_dc_form(SCENARIO, pos, gain, noma=noma)
    log_of = {name: np.log(log_term_value(getattr(form, name), power)) for name in TERM_ORDER}
    nats = (
        log_of["uav_total"]
        - log_of["uav_interference"]
        - log_of["eve_total"]
        + log_of["eve_interference"]
    )
    share = 1.0 if noma else 1.0 / SCENARIO.num_users
    rate = np.maximum(nats, 0.0) * SCENARIO.bandwidth_hz * share / np.log(2.0)
    assert_allclose(rate, model_secrecy_bps(pos, gain, power, noma), rtol=1e-9, atol=1e-6)


def surrogate_at(pos, gain, expansion_w, point_w, schedule, noma):
    """The cvxpy bounds expanded at `expansion_w`, evaluated at `point_w`. [bit/s]"""
    s = SCENARIO
    context = Context.build(s, "noma" if noma else "tdma", SCASettings())
    units = context.units
    form = secrecy_dc_form(s, pos, gain, noma=noma)
    offsets, weights = normalized_terms(form, expansion_w, units.power_w, schedule)
    shape = gain.shape
    power = cp.Variable(shape)
    offset_params = [cp.Parameter(shape, value=offsets[t]) for t in range(4)]
    weight_params = [
        [cp.Parameter(shape, value=weights[t, user]) for user in range(shape[1])] for t in range(4)
    ]
    at_expansion = model_rate_difference_bps(pos, gain, expansion_w, noma) * schedule
    at_expansion = at_expansion / units.rate_bps
    lower, upper = secrecy_rate_bounds(
        power, offset_params, weight_params, cp.Parameter(shape, value=at_expansion)
    )
    power.value = point_w / units.power_w
    return lower.value * units.rate_bps, upper.value * units.rate_bps


@settings(max_examples=60)
@given(
    seed=st.integers(0, 2**32 - 1),
    noma=st.booleans(),
    spread=st.floats(0.0, 1.0),
)
def test_secrecy_surrogate_bounds_the_model_and_is_tight_at_the_expansion(seed, noma, spread):
    """lower <= the model's secrecy rate <= max(upper, 0) at random powers; equal at the
    expansion (to R_{k,S} - R^ub_{k,E}, which is the secrecy rate wherever it is positive)."""
    rng, pos, gain, _ = random_case(seed, 6)
    p_max = SCENARIO.max_tx_power_w
    schedule = rng.random(gain.shape) < 0.7
    expansion = rng.uniform(0.01, 1.0, gain.shape) * p_max * schedule
    # A random point, from the expansion itself (spread 0) to anywhere in [0, P_max] (spread 1).
    anywhere = rng.uniform(0.0, p_max, gain.shape)
    point = ((1.0 - spread) * expansion + spread * anywhere) * schedule
    difference = model_rate_difference_bps(pos, gain, point, noma)
    model = model_secrecy_bps(pos, gain, point, noma)
    lower, upper = surrogate_at(pos, gain, expansion, point, schedule, noma)
    tolerance = 1e-9 * SCENARIO.min_secrecy_rate_bps
    sending = schedule
    assert (lower[sending] <= difference[sending] + tolerance).all()
    assert (lower <= model + tolerance).all()
    assert (upper[sending] >= difference[sending] - tolerance).all()
    assert (np.maximum(upper, 0.0) >= model - tolerance).all()
    lower0, upper0 = surrogate_at(pos, gain, expansion, expansion, schedule, noma)
    difference0 = model_rate_difference_bps(pos, gain, expansion, noma)
    assert_allclose(lower0[sending], difference0[sending], rtol=1e-9, atol=1e-6)
    assert_allclose(upper0[sending], difference0[sending], rtol=1e-9, atol=1e-6)
    # A silent pair's surrogate is the constant 0: the model's secrecy rate of a silent user.
    assert_allclose(lower[~schedule], 0.0, atol=1e-9)
    assert_allclose(upper[~schedule], 0.0, atol=1e-9)


@settings(max_examples=40)
@given(seed=st.integers(0, 2**32 - 1), noma=st.booleans())
def test_secrecy_surrogates_touch_the_model_to_first_order(seed, noma):
    """Their value at the expansion is R0 by construction (every argument is 1 there); what
    makes SCA converge to a stationary point of the real problem is that they are tangent to
    the model there. One-sided changes from p0 to p0 + eps d and to p0 - eps d along a random
    direction (each side on its own, so a kink cannot hide as it would in a central difference):
    the surrogates' and the model's agree to O(eps^2), for every scheduled user."""
    rng, pos, gain, _ = random_case(seed, 6)
    p_max = SCENARIO.max_tx_power_w
    schedule = rng.random(gain.shape) < 0.7
    expansion = rng.uniform(0.05, 1.0, gain.shape) * p_max * schedule
    direction = rng.uniform(-1.0, 1.0, gain.shape) * schedule
    step = 1e-5 * p_max

    def surrogates(p):
        return surrogate_at(pos, gain, expansion, p, schedule, noma)

    base_model = model_rate_difference_bps(pos, gain, expansion, noma)
    base_lower, base_upper = surrogates(expansion)
    for side in (1.0, -1.0):
        point = expansion + side * step * direction
        model = model_rate_difference_bps(pos, gain, point, noma) - base_model
        lower, upper = surrogates(point)
        scale = np.abs(model).max() + 1e-3  # bit/s over the step
        for bound in (lower - base_lower, upper - base_upper):
            assert_allclose(bound[schedule], model[schedule], rtol=1e-3, atol=1e-3 * scale)


def test_position_gradient_is_the_first_order_change_of_the_model_rate():
    context = Context.build(SCENARIO, "noma", SCASettings())
    rng = np.random.default_rng(3)
    positions = np.column_stack(
        [rng.uniform(50, 450, 20), rng.uniform(50, 450, 20), rng.uniform(100, 150, 20)]
    )
    power = np.full((20, 5), 0.05)
    active = np.ones((20, 5), dtype=bool)
    model = secrecy_rate_position_model(context, positions, power, active)
    rate, gradient = model.rate_bps, model.gradient
    direction = rng.normal(size=(20, 3))

    def first_order_error(step_m):
        moved = positions + step_m * direction
        exact = slot_flows(
            SCENARIO, context.positions, moved, moved, power, 0 * power, True, active
        ).secrecy_rate_bps
        return np.abs(exact - rate - step_m * np.einsum("nkc,nc->nk", gradient, direction))

    # The remainder of a first-order model is second order: a quarter of the step, about a
    # sixteenth of the error (at most an eighth, allowing for higher orders). Steps stay short
    # of the metres at which a SIC order at S flips and the rates jump.
    coarse, fine = first_order_error(1.0), first_order_error(0.25)
    assert fine.max() <= coarse.max() / 8
    assert fine.max() < 1e-3 * SCENARIO.min_secrecy_rate_bps


def test_distance_to_disk_gradient_matches_finite_differences():
    rng = np.random.default_rng(7)
    s = SCENARIO
    args = (s.eve_centre, s.eve_radius_m, s.eve_altitude_m)
    points = np.column_stack(
        [rng.uniform(0, 500, 50), rng.uniform(0, 500, 50), rng.uniform(100, 150, 50)]
    )
    gradient = distance_to_disk_gradient(points, *args)
    h = 1e-6
    numeric = np.stack(
        [
            (distance_to_disk_m(points + h * e, *args) - distance_to_disk_m(points - h * e, *args))
            / (2 * h)
            for e in np.eye(3)
        ],
        axis=-1,
    )
    assert_allclose(gradient, numeric, atol=1e-6)
    # Straight above the disk the nearest point is straight below.
    assert_allclose(distance_to_disk_gradient([290.0, 150.0, 140.0], *args), [0.0, 0.0, 1.0])
    assert_allclose(distance_to_disk_gradient([290.0, 150.0, 100.0], *args), 0.0)


@settings(max_examples=100)
@given(
    expansion=st.tuples(*[st.floats(0.0, 500.0)] * 2, st.floats(100.0, 150.0)),
    point=st.tuples(*[st.floats(0.0, 500.0)] * 2, st.floats(100.0, 150.0)),
)
def test_collision_linearisation_is_a_lower_bound(expansion, point):
    """d(q0) + g(q0) . (q - q0) <= d(q): the linearised constraint is conservative."""
    distance0, gradient0 = collision_linearization(SCENARIO, np.array([expansion]))
    s = SCENARIO
    exact = distance_to_disk_m(np.array(point), s.eve_centre, s.eve_radius_m, s.eve_altitude_m)
    linear = distance0[0] + gradient0[0] @ (np.array(point) - np.array(expansion))
    assert linear <= exact + 1e-9


def least_induced_slack(y0, step0_m, step_m, scenario):
    """The smallest y with y^-2 <= y0^2 + 2 y0 (y - y0) + (|u0|^2 + 2 u0 . (u - u0)) / c^2."""
    c2 = (scenario.slot_s * scenario.hover_induced_speed_mps) ** 2
    tangent_constant = -(y0**2) + (2 * step0_m @ step_m - step0_m @ step0_m) / c2

    def gap(y):  # decreasing in y: negative once y is feasible
        return y**-2 - (tangent_constant + 2 * y0 * y)

    high = 1.0
    while gap(high) > 0.0:  # far from its expansion the bound is loose: y may be large
        high *= 2.0
    return brentq(gap, 1e-6, high)


@settings(max_examples=100)
@given(speed0=st.floats(0.0, 20.0), speed=st.floats(0.0, 20.0), angle=st.floats(0.0, 2 * np.pi))
def test_propulsion_bound_is_above_the_model_and_tight_at_the_expansion(speed0, speed, angle):
    """blade + P_i y + parasite >= model.propulsion.propulsion_power_w, equal at the expansion."""
    s = SCENARIO
    bound = PropulsionBound.of(s)
    y0 = float(induced_slack_expansion(speed0, s))
    step0 = speed0 * s.slot_s * np.array([1.0, 0.0])
    step = speed * s.slot_s * np.array([np.cos(angle), np.sin(angle)])
    y = least_induced_slack(y0, step0, step, s)
    surrogate = blade_power_w(speed, s) + parasite_power_w(speed, s) + bound.induced_w * y
    assert surrogate >= float(propulsion_power_w(speed, s)) * (1.0 - 1e-9)
    y_at_expansion = least_induced_slack(y0, step0, step0, s)
    assert_allclose(
        blade_power_w(speed0, s) + parasite_power_w(speed0, s) + bound.induced_w * y_at_expansion,
        propulsion_power_w(speed0, s),
        rtol=1e-9,
    )
