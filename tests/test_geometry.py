import numpy as np
import pytest
from numpy.testing import assert_allclose

from model.geometry import (
    EveDisk,
    disk_distance_bounds_m,
    distance_to_disk_gradient,
    distance_to_disk_m,
    horizontal_distance_m,
    segment_closest_point_m,
    segment_distance_to_disk_m,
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


# --- collision along a segment ------------------------------------------------------------------
DISK = ((290.0, 150.0), 25.0, 100.0)  # centre, radius r_E, altitude z_E of the paper's disk


def _least_distance_by_golden_section(start, end, centre, radius, altitude, iterations=200):
    """An independent reference: golden-section search of the (convex) distance along the
    segment, 200 shrinkings by 0.618 (far below rounding), and the ends."""
    ratio = (np.sqrt(5.0) - 1.0) / 2.0
    low, high = np.zeros(start.shape[0]), np.ones(start.shape[0])

    def at(t):
        return distance_to_disk_m(start + t[:, None] * (end - start), centre, radius, altitude)

    for _ in range(iterations):
        left, right = high - ratio * (high - low), low + ratio * (high - low)
        keep_left = at(left) <= at(right)
        low, high = np.where(keep_left, low, left), np.where(keep_left, right, high)
    ends = np.minimum(
        distance_to_disk_m(start, centre, radius, altitude),
        distance_to_disk_m(end, centre, radius, altitude),
    )
    return np.minimum(at(0.5 * (low + high)), ends)


def _segments(rng, count):
    """Random segments around the disk: general ones, horizontal, vertical, in the disk's plane,
    and through the disk."""
    start = rng.uniform([200.0, 60.0, 85.0], [380.0, 240.0, 150.0], (count, 3))
    end = start + rng.normal(0.0, 40.0, (count, 3))
    quarter = count // 5
    end[:quarter, 2] = start[:quarter, 2]
    end[quarter : 2 * quarter, :2] = start[quarter : 2 * quarter, :2]
    start[2 * quarter : 3 * quarter, 2] = end[2 * quarter : 3 * quarter, 2] = 100.0
    # Through the disk: from above to below one of its points.
    through = slice(3 * quarter, 4 * quarter)
    point = np.array([290.0, 150.0]) + rng.uniform(-17.0, 17.0, (quarter, 2))
    start[through, :2], end[through, :2] = point - 10.0, point + 10.0
    start[through, 2], end[through, 2] = 130.0, 70.0
    return start, end


@pytest.mark.parametrize("radius", [25.0, 0.0])
def test_segment_distance_is_the_least_distance_along_the_segment(radius):
    rng = np.random.default_rng(3)
    start, end = _segments(rng, 2000)
    centre, _, altitude = DISK
    got = segment_distance_to_disk_m(start, end, centre, radius, altitude)
    assert_allclose(
        got, _least_distance_by_golden_section(start, end, centre, radius, altitude), atol=1e-9
    )
    # And never above any point of a dense sampling of the segment.
    t = np.linspace(0.0, 1.0, 4001)[:, None, None]
    dense = distance_to_disk_m(start + t * (end - start), centre, radius, altitude).min(axis=0)
    assert (got <= dense + 1e-12).all()
    if radius > 0.0:  # the segments through the disk touch it (their middles are 24 m or
        # less from its centre, at its altitude)
        assert (got[3 * 400 : 4 * 400] < 1e-9).all()


def test_segment_distance_is_exact_at_the_ends():
    rng = np.random.default_rng(4)
    start, end = _segments(rng, 500)
    # A segment of length 0 is its point, bit for bit.
    assert np.array_equal(
        segment_distance_to_disk_m(start, start, *DISK), distance_to_disk_m(start, *DISK)
    )
    # Where an end is nearest, the nearest point is that end itself.
    nearest = segment_closest_point_m(start, end, *DISK)
    at_an_end = (nearest == start).all(axis=1) | (nearest == end).all(axis=1)
    ends = np.minimum(distance_to_disk_m(start, *DISK), distance_to_disk_m(end, *DISK))
    got = segment_distance_to_disk_m(start, end, *DISK)
    assert at_an_end.any() and (~at_an_end).any()
    assert np.array_equal(got[at_an_end], ends[at_an_end])
    assert (got[~at_an_end] <= ends[~at_an_end]).all()
    # Broadcasting: one start against many ends, as the safety layer asks.
    assert_allclose(
        segment_distance_to_disk_m(start[0], end, *DISK),
        segment_distance_to_disk_m(np.broadcast_to(start[0], end.shape), end, *DISK),
    )


def test_a_straight_flight_through_the_disk_between_two_far_ends_touches_it():
    # The case: with slot_s = 6 a step of up to 120 m crosses the disk at the
    # eavesdropper's altitude while both ends are 28 m from it.
    start = np.array([290.0 - 25.0 - 28.0, 150.0, 100.0])
    end = np.array([290.0 + 25.0 + 28.0, 150.0, 100.0])
    assert_allclose(distance_to_disk_m(np.stack([start, end]), *DISK), 28.0)
    assert segment_distance_to_disk_m(start, end, *DISK) == 0.0
    # Passing the rim 30 m to its side instead: the least distance is 30 m, at the middle.
    beside = np.array([0.0, 25.0 + 30.0, 0.0])
    assert_allclose(segment_distance_to_disk_m(start + beside, end + beside, *DISK), 30.0)
    assert_allclose(
        segment_closest_point_m(start + beside, end + beside, *DISK), [290.0, 205.0, 100.0]
    )


def test_a_threshold_keeps_the_distance_exact_below_it_and_a_bound_above():
    rng = np.random.default_rng(5)
    start, end = _segments(rng, 1000)
    exact = segment_distance_to_disk_m(start, end, *DISK)
    cut = segment_distance_to_disk_m(start, end, *DISK, exact_below_m=20.0)
    below = exact < 20.0
    assert below.any() and (~below).any()
    assert np.array_equal(cut[below], exact[below])
    assert (cut[~below] >= 20.0).all() and (cut[~below] <= exact[~below] + 1e-12).all()
    # Whatever the threshold, a check against it gives the same answer as the exact distance.
    for threshold in (5.0, 20.0, 60.0):
        judged = segment_distance_to_disk_m(start, end, *DISK, exact_below_m=threshold)
        assert np.array_equal(judged < threshold, exact < threshold)


def test_the_scenarios_disk_passed_whole_is_the_disk_of_its_three_fields():
    from model.scenario import Scenario

    s = Scenario()
    disk = s.eve_disk
    assert isinstance(disk, EveDisk)
    trio = (s.eve_centre, s.eve_radius_m, s.eve_altitude_m)
    assert (tuple(disk.centre_xy_m), disk.radius_m, disk.altitude_m) == DISK
    rng = np.random.default_rng(3)
    start = rng.uniform([200.0, 100.0, 80.0], [380.0, 200.0, 120.0], (50, 3))
    end = rng.uniform([200.0, 100.0, 80.0], [380.0, 200.0, 120.0], (50, 3))
    # bit for bit the functions of the loose fields
    assert np.array_equal(disk.distance_m(start), distance_to_disk_m(start, *trio))
    assert np.array_equal(disk.distance_gradient(start), distance_to_disk_gradient(start, *trio))
    for got, want in zip(
        disk.horizontal_bounds_m(start[:, :2]),
        disk_distance_bounds_m(start[:, :2], s.eve_centre, s.eve_radius_m),
        strict=True,
    ):
        assert np.array_equal(got, want)
    assert np.array_equal(
        disk.segment_closest_point_m(start, end), segment_closest_point_m(start, end, *trio)
    )
    assert np.array_equal(
        disk.segment_distance_m(start, end, exact_below_m=20.0),
        segment_distance_to_disk_m(start, end, *trio, exact_below_m=20.0),
    )
