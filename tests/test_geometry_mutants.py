"""Tests that kill mutants of model/geometry.py (docs/mutation.md).

Each test states a property of the geometry that holds whatever the implementation: the gradient
of the distance to the disk is its finite difference, steps broadcast over a batch, rounding
never pushes a direction out of its range.
"""

import math
import warnings

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from model.geometry import (
    distance_to_disk_gradient,
    distance_to_disk_m,
    spherical_step_inverse,
    spherical_step_m,
)

CENTRE = (300.0, 250.0)
ALTITUDE = 100.0


def _finite_difference(position, radius, h=1e-6):
    """Central differences of `distance_to_disk_m` along x, y, z."""
    position = np.asarray(position, dtype=float)
    steps = np.eye(3) * h
    up = distance_to_disk_m(position + steps, CENTRE, radius, ALTITUDE)
    down = distance_to_disk_m(position - steps, CENTRE, radius, ALTITUDE)
    return (up - down) / (2 * h)


@pytest.mark.parametrize(
    ("radius", "offset"),
    [
        # well outside the disk, above it
        (20.0, (35.0, -12.0, 40.0)),
        # less than a metre from the disk: just above its surface, just beyond its rim
        (20.0, (3.0, 4.0, 0.5)),
        (20.0, (20.3, 0.0, 0.0)),
        # a disk of radius 0 (a point) with the UAV less than a metre from it
        (0.0, (0.6, 0.0, 0.0)),
        (0.0, (0.3, -0.4, 0.2)),
        (0.5, (0.6, 0.0, 0.0)),
    ],
)
def test_gradient_is_the_derivative_of_the_distance(radius, offset):
    position = np.array([CENTRE[0], CENTRE[1], ALTITUDE]) + offset
    gradient = distance_to_disk_gradient(position, CENTRE, radius, ALTITUDE)
    assert_allclose(gradient, _finite_difference(position, radius), atol=1e-6)
    # where the distance is positive the gradient is a unit vector
    assert_allclose(np.linalg.norm(gradient), 1.0, rtol=1e-12)


def test_gradient_of_integer_positions_is_that_of_the_same_floats():
    # Positions are array_like in metres: a list of ints is a position like any other.
    position = [355, 250, 140]
    expected = distance_to_disk_gradient(np.array(position, dtype=float), CENTRE, 25.0, ALTITUDE)
    assert_allclose(expected, [0.6, 0.0, 0.8], rtol=1e-12)  # 30 m out, 40 m up: 3-4-5
    got = distance_to_disk_gradient(position, CENTRE, 25.0, ALTITUDE)
    assert got.dtype == float
    assert_allclose(got, expected, rtol=1e-12)


@pytest.mark.parametrize("count", [4, 100])
def test_gradient_on_the_disk_is_zero_whatever_memory_held(count):
    # On the disk (distance 0) the gradient is the zero subgradient, and computing it divides by
    # nothing: no warning, and no value from memory the result did not initialise. Arrays of NaN
    # freed just before the call make stale memory visible.
    rng = np.random.default_rng(3)
    r = 20.0 * np.sqrt(rng.uniform(size=count))
    angle = rng.uniform(0.0, 2.0 * np.pi, size=count)
    points = np.stack(
        [CENTRE[0] + r * np.cos(angle), CENTRE[1] + r * np.sin(angle), np.full(count, ALTITUDE)],
        axis=-1,
    )
    points[0] = [CENTRE[0], CENTRE[1], ALTITUDE]  # the centre: horizontal offset 0 as well
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for _ in range(10):
            junk = [np.full(count, np.nan) for _ in range(30)]
            del junk
            gradient = distance_to_disk_gradient(points, CENTRE, 20.0, ALTITUDE)
            assert (gradient == 0.0).all()


def test_a_batch_of_spherical_steps_is_each_step_alone():
    rng = np.random.default_rng(11)
    for batch in (3, 5):  # 3 is the number of coordinates: a wrong stacking axis still fits
        start = rng.uniform(0.0, 300.0, size=(batch, 3))
        speed = rng.uniform(0.0, 20.0, size=batch)
        polar = rng.uniform(0.0, np.pi, size=batch)
        azimuth = rng.uniform(0.0, 2.0 * np.pi, size=batch)
        together = spherical_step_m(start, speed, polar, azimuth, 0.5)
        assert together.shape == (batch, 3)
        for b in range(batch):
            alone = spherical_step_m(start[b], speed[b], polar[b], azimuth[b], 0.5)
            assert_allclose(together[b], alone, rtol=1e-15)


def test_inverse_of_a_one_metre_step():
    # A step of length exactly 1 m is a step like any other: it has a direction.
    here = np.array([10.0, 20.0, 100.0])
    speed, polar, azimuth = spherical_step_inverse(here, here + [1.0, 0.0, 0.0], 0.5)
    assert speed == 2.0
    assert_allclose((polar, azimuth), (np.pi / 2, 0.0), atol=1e-15)
    speed, polar, _ = spherical_step_inverse(here, here + [0.0, 0.0, -1.0], 0.5)
    assert (speed, polar) == (2.0, math.pi)


@pytest.mark.parametrize("length_m", [1e-160, 3e-161, 1e-3, 1.0, 1e3])
def test_vertical_steps_point_straight_up_or_down_at_any_length(length_m):
    # |z| / ||step|| can round above 1 where ||step||^2 underflows into the subnormals; the
    # polar angle is still 0 going up and pi going down.
    here = np.zeros(3)  # at the origin, so that here + step is exact
    _, polar_up, _ = spherical_step_inverse(here, here + [0.0, 0.0, length_m], 0.5)
    _, polar_down, _ = spherical_step_inverse(here, here - [0.0, 0.0, length_m], 0.5)
    assert polar_up == 0.0
    assert polar_down == math.pi


def test_float32_inputs_are_computed_in_double_precision():
    # float32 positions and speeds give the float64 result of the same values: the functions
    # convert before any arithmetic (a float32 array minus a Python float stays float32).
    position = np.array([[331.7, 244.9, 123.4], [280.1, 260.3, 99.9]], dtype=np.float32)
    assert_array_equal(
        distance_to_disk_m(position, CENTRE, 20.0, 100.3),
        distance_to_disk_m(position.astype(float), CENTRE, 20.0, 100.3),
    )
    speed = np.array([7.3, 19.9], dtype=np.float32)
    polar = np.array([1.1, 2.9])
    azimuth = np.array([0.3, 4.4])
    assert_array_equal(
        spherical_step_m(position, speed, polar, azimuth, 0.3),
        spherical_step_m(position.astype(float), speed.astype(float), polar, azimuth, 0.3),
    )
