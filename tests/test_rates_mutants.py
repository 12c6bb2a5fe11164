"""Tests that kill mutants of model/rates.py (docs/mutation.md).

Values are computed here from the paper's formulas directly (loops over users, no masks), or are
properties the model states: the eavesdropper's bound holds at every point of its disk, the
"weaker everywhere" mask depends on the geometry only, the least secure power reaches R_min^sec.
"""

import dataclasses
import math
import warnings

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from model.channel import ground_to_air_gain
from model.rates import (
    eve_actual_sinr,
    eve_channels,
    eve_worst_case_sinr,
    least_secure_power_w,
    rate_bps,
    secrecy_rate_bps,
    uav_sinr,
    weaker_everywhere_in_disk,
)
from model.scenario import random_users


def _weaker_everywhere_by_squares(users, centre, radius):
    """[k, z]: |q - w_k|^2 < |q - w_z|^2 for every q in the disk, from the squared distances.

    The difference is affine in q: 2 q.(w_z - w_k) + |w_k|^2 - |w_z|^2; its largest value over the
    disk is its value at the centre plus 2 r |w_k - w_z|.
    """
    k = len(users)
    mask = np.zeros((k, k), dtype=bool)
    for i in range(k):
        for j in range(k):
            gap = users[j] - users[i]
            at_centre = 2.0 * centre @ gap + users[i] @ users[i] - users[j] @ users[j]
            mask[i, j] = at_centre + 2.0 * radius * np.hypot(*gap) < 0.0
    return mask


@pytest.mark.parametrize("seed", range(5))
def test_weaker_everywhere_depends_on_the_geometry_only(scenario, seed):
    # The same layout drawn to any scale (a power of two, so exactly) gives the same mask; at
    # 2^-10 the users are well under a metre apart.
    rng = np.random.default_rng(seed)
    users = random_users(scenario, rng, 6)
    centre = np.asarray(scenario.eve_centre)
    radius = rng.uniform(1.0, 60.0)
    mask = weaker_everywhere_in_disk(users, centre, radius)
    assert_array_equal(mask, _weaker_everywhere_by_squares(users, centre, radius))
    assert mask.any()
    for scale in (2.0**-10, 2.0**-4, 2.0**6):
        assert (
            weaker_everywhere_in_disk(users * scale, centre * scale, radius * scale) == mask
        ).all()


def test_bound_holds_where_the_disk_touches_a_pair_bisector(scenario):
    # U_1 is nearer than U_0 everywhere in the disk except at one rim point T, on their
    # bisector, where the two tie: there E's SIC order puts U_0 first, so U_0 does not interfere
    # with U_1, and a bound that counted it would be below E's actual rate at T.
    quiet = dataclasses.replace(scenario, jammer_power_w=0.0)
    centre = np.asarray(quiet.eve_centre)
    radius = quiet.eve_radius_m
    touch = centre - [radius, 0.0]
    users = np.array([touch - [10.0, 0.0], touch + [10.0, 0.0]])
    mask = weaker_everywhere_in_disk(users, centre, radius)
    assert not mask.any()
    # off the tie the mask is right: moved a hair away from the disk, U_0 is weaker everywhere
    assert weaker_everywhere_in_disk(users - [1e-6, 0.0], centre, radius)[1, 0]
    power = np.full(2, quiet.max_tx_power_w)
    bound = rate_bps(
        eve_worst_case_sinr(eve_channels(quiet, users), power, 0.0, quiet.noise_at_eve_w), 1e6
    )
    angle = np.linspace(0.0, 2.0 * np.pi, 16, endpoint=False)
    rim = centre + radius * np.stack([np.cos(angle), np.sin(angle)], -1)
    for eve_xy in [touch, *rim]:
        actual = rate_bps(eve_actual_sinr(quiet, eve_xy, power, users), 1e6)
        assert (actual <= bound * (1 + 1e-12)).all()


def test_eve_channels_of_a_batch_of_layouts_have_the_documented_shapes(scenario, rng):
    users = np.stack([random_users(scenario, rng) for _ in range(4)])
    for batch in (users, users.reshape(2, 2, 5, 2)):
        eve = eve_channels(scenario, batch)
        lead = batch.shape[:-2]
        assert eve.user_gain_ub.shape == (*lead, 5)
        assert eve.user_gain_lb.shape == (*lead, 5)
        assert eve.jammer_gain_lb.shape == lead
        assert eve.weaker_everywhere.shape == (*lead, 5, 5)
        single = eve_channels(scenario, batch.reshape(-1, 5, 2)[-1])
        assert_allclose(eve.jammer_gain_lb.reshape(-1)[-1], single.jammer_gain_lb)


def _eve_sinr_by_hand(scenario, eve_xy, power, users, noma):
    """gamma_{k,E} at one position of E, Section II-A, with a loop over the interferers."""
    z_e = scenario.eve_altitude_m
    gain = np.array([ground_to_air_gain(np.hypot(*(w - eve_xy)), z_e, scenario) for w in users])
    jammer = ground_to_air_gain(np.hypot(*(np.asarray(scenario.jammer_xy) - eve_xy)), z_e, scenario)
    floor = jammer * scenario.jammer_power_w + scenario.noise_at_eve_w
    sinr = []
    for k in range(len(users)):
        weaker = [z for z in range(len(users)) if gain[z] < gain[k]] if noma else []
        sinr.append(gain[k] * power[k] / (floor + sum(gain[z] * power[z] for z in weaker)))
    return np.array(sinr)


@pytest.mark.parametrize("noma", [True, False])
def test_eve_actual_sinr_golden(scenario, noma):
    users = scenario.users_xy
    power = np.array([0.1, 0.05, 0.08, 0.02, 0.1])
    eve_xy = np.asarray(scenario.eve_centre) + [10.0, -5.0]
    expected = _eve_sinr_by_hand(scenario, eve_xy, power, users, noma)
    assert_allclose(eve_actual_sinr(scenario, eve_xy, power, noma=noma), expected, rtol=1e-12)


def test_eve_sinrs_are_noma_by_default(scenario):
    # Both eavesdropper SINRs default to NOMA, as `uav_sinr` does.
    power = np.array([0.1, 0.05, 0.08, 0.02, 0.1])
    eve_xy = np.asarray(scenario.eve_centre) + [10.0, -5.0]
    noma = eve_actual_sinr(scenario, eve_xy, power, noma=True)
    assert_allclose(eve_actual_sinr(scenario, eve_xy, power), noma, rtol=0)
    assert not np.allclose(noma, eve_actual_sinr(scenario, eve_xy, power, noma=False), atol=0.0)
    eve = eve_channels(scenario)
    args = (eve, power, scenario.jammer_power_w, scenario.noise_at_eve_w)
    assert eve.weaker_everywhere.any()
    assert_allclose(eve_worst_case_sinr(*args), eve_worst_case_sinr(*args, noma=True), rtol=0)
    assert not np.allclose(
        eve_worst_case_sinr(*args), eve_worst_case_sinr(*args, noma=False), atol=0.0
    )


@pytest.mark.parametrize("noma", [True, False])
def test_least_secure_power_reaches_the_secrecy_threshold(scenario, noma):
    # eq. (ratesec) solved for p_k: with the others' powers fixed, R^sec_k at the least secure
    # power is R_min^sec. NOMA's share of the slot is the default, 1; TDMA's is 1/K.
    s = scenario
    users = s.users_xy
    uav = np.array([250.0, 250.0, 100.0])
    gain = ground_to_air_gain(np.hypot(*(users - uav[:2]).T), uav[2], s)
    eve = eve_channels(s)
    power = np.array([0.01, 0.02, 0.005, 0.01, 0.02])
    share = 1.0 if noma else 1.0 / s.num_users

    def rates(p):
        at_uav = uav_sinr(gain, p, s.noise_at_uav_w, noma=noma)
        at_eve = eve_worst_case_sinr(eve, p, s.jammer_power_w, s.noise_at_eve_w, noma=noma)
        return at_uav, at_eve

    sinr_uav, sinr_eve = rates(power)
    extra = {} if noma else {"time_share": share}
    least = least_secure_power_w(
        sinr_uav, sinr_eve, power, s.min_secrecy_rate_bps, s.bandwidth_hz, **extra
    )
    reachable = np.isfinite(least)
    assert reachable.sum() >= 2
    for k in np.flatnonzero(reachable):
        trial = power.copy()
        trial[k] = least[k]
        at_uav, at_eve = rates(trial)
        secrecy = secrecy_rate_bps(
            rate_bps(at_uav, s.bandwidth_hz, share), rate_bps(at_eve, s.bandwidth_hz, share)
        )
        assert_allclose(secrecy[k], s.min_secrecy_rate_bps, rtol=1e-9)


def test_no_power_is_secure_where_the_eavesdropper_gains_as_fast(scenario):
    # a = c b exactly (the UAV's SINR per watt is c times E's): R^sec_k(p) = B log2((1 + c b p) /
    # (1 + b p)) stays below B log2(c) = R_min^sec for every p, so no power is secure (inf),
    # and saying so divides by nothing.
    s = scenario
    c = math.exp(s.min_secrecy_rate_bps * math.log(2.0) / s.bandwidth_hz)
    sinr_at_eve = np.array([0.5, 2.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        least = least_secure_power_w(
            c * sinr_at_eve, sinr_at_eve, np.ones(2), s.min_secrecy_rate_bps, s.bandwidth_hz
        )
    assert_array_equal(least, np.inf)


def test_float32_users_near_a_tie_give_the_double_precision_mask():
    # A disk whose rim passes within 1e-9 (relative) of the pair's bisector: float32 arithmetic
    # on the positions would move the bisector by more than that; the model converts first.
    users = np.array([[123.456, 78.9], [401.23, 333.3]], dtype=np.float32)
    wide = users.astype(float)
    centre = np.array([150.0, 120.0])
    direction = wide[0] - wide[1]
    tie = (centre - 0.5 * (wide[0] + wide[1])) @ direction / np.hypot(*direction)
    for radius in (tie * (1.0 - 1e-9), tie * (1.0 + 1e-9)):
        expected = weaker_everywhere_in_disk(wide, centre, radius)
        assert_array_equal(weaker_everywhere_in_disk(users, centre, radius), expected)
    assert weaker_everywhere_in_disk(wide, centre, tie * (1.0 - 1e-9))[0, 1]
    assert not weaker_everywhere_in_disk(wide, centre, tie * (1.0 + 1e-9))[0, 1]


def test_an_equidistant_pair_does_not_count_against_each_other_at_a_point_disk(scenario):
    # E at a known point (radius 0) and two users equally far from it, mirrored about it:
    # which one E decodes first is rounding's choice, so neither may count as the other's
    # interference and the bound must hold either way. Both orders, the users swapped.
    point = dataclasses.replace(scenario, eve_radius_m=0.0, jammer_power_w=0.0)
    centre = np.asarray(point.eve_centre)
    offset = np.array([173.2050807568877, 100.0]) / 3.0
    for users in (
        np.stack([centre - offset, centre + offset]),
        np.stack([centre + offset, centre - offset]),
    ):
        mask = weaker_everywhere_in_disk(users, centre, 0.0)
        assert not mask.any()
        power = np.array([0.1, 0.08])
        bound = eve_worst_case_sinr(eve_channels(point, users), power, 0.0, point.noise_at_eve_w)
        actual = eve_actual_sinr(point, centre, power, users)
        assert (rate_bps(actual, 1e6) <= rate_bps(bound, 1e6) * (1 + 1e-12)).all()


def test_with_no_secrecy_floor_every_power_is_secure():
    # R_min^sec = 0: R^sec = [.]^+ >= 0 always, so the least power is 0 even where E hears the
    # user better than S does (where a positive floor has no secure power: inf).
    at_uav, at_eve, power = np.array([0.01, 0.05]), np.array([0.02, 0.01]), np.array([0.01, 0.01])
    assert_array_equal(least_secure_power_w(at_uav, at_eve, power, 0.0, 1e6), [0.0, 0.0])
    assert least_secure_power_w(at_uav, at_eve, power, 1.0, 1e6)[0] == np.inf
    assert 0.0 < least_secure_power_w(at_uav, at_eve, power, 1.0, 1e6)[1] < np.inf
