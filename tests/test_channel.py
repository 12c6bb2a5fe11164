import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from model.channel import (
    channel_gain,
    distance_m,
    elevation_deg,
    free_space_path_loss_db,
    ground_to_air_gain,
    los_probability,
    mean_path_loss_db,
)


def test_distance_and_elevation():
    assert_allclose(distance_m(30.0, 40.0), 50.0)
    assert_allclose(elevation_deg(100.0, 100.0), 45.0)
    assert_allclose(elevation_deg(0.0, 100.0), 90.0)


@pytest.mark.parametrize(
    ("elevation", "expected"),
    [
        # 1 / (1 + 12.08 exp(-0.11 (45 - 12.08)))
        (45.0, 0.7557740819386458),
        # at theta = eta_a the exponential is 1: 1 / (1 + 12.08)
        (12.08, 1.0 / 13.08),
    ],
)
def test_los_probability_golden(elevation, expected):
    assert_allclose(los_probability(elevation, 12.08, 0.11), expected, rtol=1e-12)


def test_free_space_path_loss_golden():
    # 20 log10(141.42 m) + 20 log10(4 pi 2 GHz / c)
    assert_allclose(free_space_path_loss_db(np.hypot(100.0, 100.0), 2e9), 81.47868309180281)


def test_mean_path_loss_and_gain_golden(scenario):
    # h = 100 m, z = 100 m: P_LoS = 0.75577, L = P (L_FS + 1.6) + (1 - P)(L_FS + 23)
    loss = mean_path_loss_db(np.hypot(100.0, 100.0), 45.0, 2e9, 1.6, 23.0, 12.08, 0.11)
    assert_allclose(loss, 88.30511773831579, rtol=1e-12)
    assert_allclose(channel_gain(loss), 1.4773664292748238e-09, rtol=1e-12)
    assert_allclose(ground_to_air_gain(100.0, 100.0, scenario), 1.4773664292748238e-09, rtol=1e-12)


def test_channel_gain_is_ten_to_minus_tenth():
    assert_allclose(channel_gain(np.array([0.0, 10.0, 30.0])), [1.0, 0.1, 1e-3])


@given(
    near=st.floats(0.0, 2000.0),
    extra=st.floats(1e-3, 2000.0),
    altitude=st.floats(1.0, 500.0),
)
def test_gain_falls_with_distance_at_fixed_altitude(scenario, near, extra, altitude):
    near_gain = ground_to_air_gain(near, altitude, scenario)
    far_gain = ground_to_air_gain(near + extra, altitude, scenario)
    assert far_gain < near_gain


def test_gain_broadcasts_over_slots_users_and_batches(scenario):
    horizontal = np.random.default_rng(0).uniform(0, 400, size=(4, 7, 5))
    altitude = np.full((4, 7, 1), 120.0)
    gains = ground_to_air_gain(horizontal, altitude, scenario)
    assert gains.shape == (4, 7, 5)
    assert_allclose(gains[2, 3, 1], ground_to_air_gain(horizontal[2, 3, 1], 120.0, scenario))
