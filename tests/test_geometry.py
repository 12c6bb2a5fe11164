import numpy as np
from numpy.testing import assert_allclose

from model.geometry import (
    disk_distance_bounds_m,
    distance_to_disk_m,
    horizontal_distance_m,
    speed_mps,
    spherical_step_m,
)


def test_horizontal_distance_ignores_altitude():
    assert_allclose(horizontal_distance_m([3.0, 4.0, 100.0], [0.0, 0.0]), 5.0)


def test_disk_distance_bounds_and_inside_point_clipped():
    lower, upper = disk_distance_bounds_m(np.array([[50.0, 0.0], [5.0, 0.0]]), [0.0, 0.0], 10.0)
    assert_allclose(lower, [40.0, 0.0])  # inside the disk the nearest point is at distance 0
    assert_allclose(upper, [60.0, 15.0])


def test_distance_to_disk():
    centre = [290.0, 150.0]
    # straight above the disk, 50 m higher
    assert_allclose(distance_to_disk_m([290.0, 150.0, 150.0], centre, 25.0, 100.0), 50.0)
    # 30 m outside the rim horizontally, 40 m above: 3-4-5
    assert_allclose(distance_to_disk_m([345.0, 150.0, 140.0], centre, 25.0, 100.0), 50.0)


def test_spherical_step_golden():
    start = np.array([0.0, 250.0, 100.0])
    # v = 20 m/s for 0.5 s, polar pi/2 (horizontal), azimuth 0 (+x): 10 m east
    assert_allclose(
        spherical_step_m(start, 20.0, np.pi / 2, 0.0, 0.5), [10.0, 250.0, 100.0], atol=1e-12
    )
    # polar 0: straight up
    assert_allclose(spherical_step_m(start, 20.0, 0.0, 1.0, 0.5), [0.0, 250.0, 110.0])
    # polar pi/3, azimuth pi/2: x + 0, y + 10 sin(60), z + 10 cos(60)
    assert_allclose(
        spherical_step_m(start, 20.0, np.pi / 3, np.pi / 2, 0.5),
        [0.0, 250.0 + 10 * np.sin(np.pi / 3), 105.0],
        atol=1e-12,
    )


def test_speed_of_a_step_matches_its_length():
    start = np.array([[0.0, 0.0, 100.0], [1.0, 2.0, 120.0]])
    end = start + np.array([[3.0, 4.0, 0.0], [0.0, 0.0, -5.0]])
    assert_allclose(speed_mps(start, end, 0.5), [10.0, 10.0])


def test_the_inverse_spherical_step_recovers_speed_and_angles():
    from model.geometry import spherical_step_inverse, spherical_step_m

    rng = np.random.default_rng(7)
    here = np.array([100.0, 200.0, 120.0])
    for _ in range(200):
        speed, polar, azimuth = rng.uniform(0.1, 20), rng.uniform(0.01, 3.13), rng.uniform(0, 6.28)
        there = spherical_step_m(here, speed, polar, azimuth, 0.5)
        assert np.allclose(spherical_step_inverse(here, there, 0.5), (speed, polar, azimuth))
    assert spherical_step_inverse(here, here, 0.5)[0] == 0.0
