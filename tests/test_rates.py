import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from model.channel import ground_to_air_gain
from model.geometry import horizontal_distance_m
from model.rates import (
    eve_actual_sinr,
    eve_channels,
    eve_worst_case_sinr,
    rate_bps,
    secrecy_rate_bps,
    sic_decoded_after,
    uav_sinr,
    weaker_everywhere_in_disk,
)
from model.scenario import random_users


def test_noma_sinr_two_users_golden():
    # U1 is stronger: decoded first, interfered by U2; U2 decoded last, interference-free.
    gain = np.array([2e-9, 1e-9])
    sinr = uav_sinr(gain, np.array([0.1, 0.1]), 1e-13)
    assert_allclose(sinr, [2e-10 / (1e-10 + 1e-13), 1000.0])
    assert_allclose(rate_bps(sinr, 1e6), [1584001.3447622948, 9967226.258835994])


def test_tdma_sinr_has_no_interference_and_share_scales_rate():
    gain = np.array([2e-9, 1e-9])
    sinr = uav_sinr(gain, np.array([0.1, 0.1]), 1e-13, noma=False)
    assert_allclose(sinr, [2000.0, 1000.0])
    # eq. (tdmasc): B/K log2(1 + h p / sigma^2) for K = 2
    assert_allclose(rate_bps(sinr, 1e6, 0.5), 0.5e6 * np.log2(1.0 + np.array([2000.0, 1000.0])))


def test_sic_order_is_a_strict_total_order_with_ties():
    gain = np.array([3.0, 1.0, 3.0, 2.0])
    mask = sic_decoded_after(gain)
    # lambda_kl + lambda_lk = 1 off the diagonal, 0 on it
    assert not mask.diagonal().any()
    off = ~np.eye(4, dtype=bool)
    assert ((mask.astype(int) + mask.T.astype(int))[off] == 1).all()
    # the tie between U1 and U3 goes to the lower index: U3 is decoded after U1
    assert mask[0, 2] and not mask[2, 0]
    assert mask[0, 1] and mask[3, 1] and not mask[1, 3]


positive_powers = st.lists(st.floats(1e-4, 1.0), min_size=1, max_size=8)


@given(powers=positive_powers, seed=st.integers(0, 2**32 - 1))
def test_noma_sum_rate_equals_capacity(powers, seed):
    rng = np.random.default_rng(seed)
    power = np.array(powers)
    gain = rng.uniform(1e-12, 1e-8, size=power.size)
    # ties are possible in practice (symmetric layouts): force one where there are two users
    if power.size > 1:
        gain[1] = gain[0]
    noise = 1e-13
    rates = rate_bps(uav_sinr(gain, power, noise), 1e6)
    capacity = 1e6 * np.log2(1.0 + np.sum(gain * power) / noise)
    assert_allclose(rates.sum(), capacity, rtol=1e-9)


@given(
    rate_s=st.lists(st.floats(0.0, 1e8), min_size=1, max_size=6),
    seed=st.integers(0, 2**32 - 1),
)
def test_secrecy_rate_at_most_rate_at_uav(rate_s, seed):
    at_uav = np.array(rate_s)
    at_eve = np.random.default_rng(seed).uniform(0.0, 2e7, size=at_uav.size)
    secrecy = secrecy_rate_bps(at_uav, at_eve)
    assert (secrecy <= at_uav).all()
    assert (secrecy >= 0.0).all()
    assert_allclose(secrecy, np.maximum(at_uav - at_eve, 0.0))


def _into_disk(points, centre, radius):
    """Points pulled radially onto the disk where rounding left them just outside it."""
    offset = points - centre
    norm = np.hypot(offset[..., 0], offset[..., 1])
    scale = np.where(norm > radius, radius / np.where(norm > 0.0, norm, 1.0), 1.0)
    return centre + offset * scale[..., None]


def _disk_points(scenario, users, rng, count):
    """Positions of E in its disk where the bound is most likely to break.

    Uniform samples, the rim in 64 directions and the centre; each user's nearest point of the
    disk (its nearest rim point, or the user itself inside the disk), where h^ub_{k,E} is
    attained; and each pair's perpendicular bisector inside the disk, on it and just off it to
    either side, where E's SIC order between the two users flips.
    """
    centre = scenario.eve_centre
    radius = scenario.eve_radius_m
    r = radius * np.sqrt(rng.uniform(size=count))
    angle = rng.uniform(0.0, 2 * np.pi, size=count)
    rim = np.linspace(0.0, 2 * np.pi, 64, endpoint=False)
    r = np.concatenate([r, np.full(64, radius), [0.0]])
    angle = np.concatenate([angle, rim, [0.0]])
    points = [centre + np.stack([r * np.cos(angle), r * np.sin(angle)], -1)]
    offset = users - centre
    norm = np.hypot(offset[:, 0], offset[:, 1])
    toward = offset / np.where(norm > 0.0, norm, 1.0)[:, None]
    points.append(centre + toward * np.minimum(norm, radius)[:, None])
    points.append(users[norm <= radius])
    along = np.linspace(-1.0, 1.0, 11)
    nudge = np.array([-1.0, 0.0, 1.0]) * 1e-6 * max(radius, 1.0)
    for k in range(len(users)):
        for z in range(k + 1, len(users)):
            gap = users[k] - users[z]
            separation = np.hypot(*gap)
            if separation == 0.0:
                continue
            normal = gap / separation
            foot_distance = np.dot(centre - 0.5 * (users[k] + users[z]), normal)
            half_chord = np.sqrt(max(radius**2 - foot_distance**2, 0.0))
            if abs(foot_distance) > radius:
                continue
            foot = centre - foot_distance * normal
            chord = foot + np.outer(along * half_chord, [-normal[1], normal[0]])
            points.append((chord[:, None, :] + nudge[None, :, None] * normal).reshape(-1, 2))
    return _into_disk(np.concatenate(points), centre, radius)


def _near_tangent_pair(scenario, rng, depth):
    """Two users whose perpendicular bisector cuts the disk at `depth` r_E from its centre.

    The centre lies on U_k's side: U_z is weaker than U_k at E everywhere in the disk except a
    thin cap past the bisector, which a rule that compares the bisector's distance with less
    than r_E wrongly ignores.
    """
    angle = rng.uniform(0.0, 2 * np.pi)
    normal = np.array([np.cos(angle), np.sin(angle)])
    tangent = np.array([-normal[1], normal[0]])
    radius = scenario.eve_radius_m
    midpoint = scenario.eve_centre + depth * radius * normal
    midpoint = midpoint + rng.uniform(-2.0, 2.0) * radius * tangent
    half = rng.uniform(0.5, 3.0) * radius
    return np.stack([midpoint - half * normal, midpoint + half * normal])


@settings(max_examples=200)
@given(
    seed=st.integers(0, 2**32 - 1),
    num_users=st.integers(1, 8),
    point_disk=st.booleans(),
    jammer_off=st.booleans(),
    inside=st.integers(0, 3),
    tangent_pair=st.booleans(),
    noma=st.booleans(),
)
def test_worst_case_eve_rate_bounds_every_position_in_the_disk(
    scenario, seed, num_users, point_disk, jammer_off, inside, tangent_pair, noma
):
    # R^ub_{k,E} >= R_{k,E} wherever E is in its disk. Hypothesis picks the kind of case: a disk
    # of radius 0 or not, the jammer off (its floor hides SIC-order errors) or on, up to 3 users
    # inside the disk (the clip at zero), a pair whose bisector just cuts the disk; the seed
    # draws the values, E's altitude, the jammer's position and the noise among them.
    rng = np.random.default_rng(seed)
    radius = 0.0 if point_disk else rng.uniform(1.0, 120.0)
    varied = dataclasses.replace(
        scenario,
        eve_radius_m=radius,
        jammer_power_w=0.0 if jammer_off else rng.uniform(0.0, 0.5),
        jammer_xy_m=tuple(rng.uniform(0.0, 500.0, size=2)),
        eve_altitude_m=rng.uniform(10.0, 300.0),
        noise_at_eve_w=10.0 ** rng.uniform(-16.0, -10.0),
    )
    users = random_users(varied, rng, num_users)
    moved = min(inside, num_users)
    r = radius * np.sqrt(rng.uniform(size=moved))
    angle = rng.uniform(0.0, 2 * np.pi, size=moved)
    users[:moved] = varied.eve_centre + np.stack([r * np.cos(angle), r * np.sin(angle)], -1)
    # With a disk of radius 0 the pair is equally far from E (to rounding): the tie case.
    tangent_pair = tangent_pair and num_users >= 2
    if tangent_pair:
        depth = 1.0 - 10.0 ** rng.uniform(-4.0, 0.0)
        users[-2:] = _near_tangent_pair(varied, rng, depth)
    power = rng.uniform(0.0, varied.max_tx_power_w, size=num_users)
    power[rng.uniform(size=num_users) < 0.2] = 0.0
    if tangent_pair:
        power[-2:] = rng.uniform(0.5, 1.0, size=2) * varied.max_tx_power_w
    bound = eve_worst_case_sinr(
        eve_channels(varied, users), power, varied.jammer_power_w, varied.noise_at_eve_w, noma=noma
    )
    eve_xy = _disk_points(varied, users, rng, 400)
    actual = eve_actual_sinr(varied, eve_xy, power, users, noma=noma)
    assert actual.shape == (eve_xy.shape[0], num_users)
    assert (rate_bps(actual, 1e6) <= rate_bps(bound, 1e6) * (1 + 1e-12) + 1e-9).all()


def test_worst_case_eve_bound_is_attained_for_a_lone_user_at_the_nearest_point(scenario):
    # One user transmitting, no interference: the bound is the rate at the disk point nearest the
    # user only if the jammer is farthest there too; with no jammer it is exact.
    quiet = dataclasses.replace(scenario, jammer_power_w=0.0)
    users = quiet.users_xy
    power = np.zeros(5)
    power[3] = 0.1
    bound = eve_worst_case_sinr(eve_channels(quiet), power, 0.0, quiet.noise_at_eve_w)
    toward = users[3] - quiet.eve_centre
    nearest = quiet.eve_centre + toward / np.linalg.norm(toward) * quiet.eve_radius_m
    actual = eve_actual_sinr(quiet, nearest, power)
    assert_allclose(actual[3], bound[3], rtol=1e-12)


def test_weaker_everywhere_uses_the_whole_disk():
    centre = np.array([0.0, 0.0])
    users = np.array([[10.0, 0.0], [100.0, 0.0], [-12.0, 0.0], [10.0, 0.0]])
    mask = weaker_everywhere_in_disk(users, centre, 5.0)
    assert mask[0, 1]  # U2 is farther than U1 from every point of the disk
    assert not mask[1, 0]
    assert not mask[0, 2] and not mask[2, 0]  # nearer to each other than the disk's width
    assert not mask[0, 3] and not mask[3, 0]  # co-located users never count against each other
    assert not mask.diagonal().any()


def test_eve_channels_use_the_distance_bounds(scenario):
    eve = eve_channels(scenario)
    centre_distance = horizontal_distance_m(scenario.users_xy, scenario.eve_centre)
    assert_allclose(
        eve.user_gain_ub,
        ground_to_air_gain(centre_distance - scenario.eve_radius_m, 100.0, scenario),
    )
    assert_allclose(
        eve.user_gain_lb,
        ground_to_air_gain(centre_distance + scenario.eve_radius_m, 100.0, scenario),
    )
    jammer = horizontal_distance_m(scenario.jammer_xy, scenario.eve_centre)
    assert_allclose(
        eve.jammer_gain_lb, ground_to_air_gain(jammer + scenario.eve_radius_m, 100.0, scenario)
    )


@pytest.mark.parametrize("noma", [True, False])
def test_eve_sinr_broadcasts_over_a_batch_of_layouts(scenario, rng, noma):
    users = np.stack([random_users(scenario, rng) for _ in range(3)])
    power = rng.uniform(0, 0.1, size=(3, 5))
    batch = eve_worst_case_sinr(eve_channels(scenario, users), power, 0.2, 1e-13, noma=noma)
    for b in range(3):
        single = eve_worst_case_sinr(
            eve_channels(scenario, users[b]), power[b], 0.2, 1e-13, noma=noma
        )
        assert_allclose(batch[b], single, rtol=1e-14)
