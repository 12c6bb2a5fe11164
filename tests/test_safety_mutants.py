"""solvers/safety.py beyond tests/test_safety.py: what mutation testing found unpinned
(docs/mutation.md)."""

import numpy as np
from numpy.testing import assert_allclose, assert_array_equal

from model.scenario import Scenario
from solvers.safety import (
    _allowed,
    _farther_out,
    _nearest_and_normal,
    local_tail_cost,
    max_secrecy_passes,
)


def test_the_pass_bound_is_k_raises_between_k_silencings_and_a_last_check():
    # K silencings, at most K raises before each and after the last, and one pass that finds
    # nothing to do: K (K + 1) + K + 1.
    assert [max_secrecy_passes(k) for k in (1, 2, 5)] == [4, 9, 36]


# --- step 2's checks and helpers, on the default scenario (E's disk: centre (290, 150), radius
# 25 m, at 100 m = the least altitude; d_min = 20 m; V_max delta_t = 20 m/s * 0.5 s = 10 m).

S = Scenario()


def test_the_box_includes_its_faces_and_is_checked_per_candidate():
    # The start (0, 250, 100) is on the face x = 0 and at the least altitude: allowed, and so
    # is staying on the opposite face x = 500. One candidate outside the box leaves the others
    # allowed.
    low = np.array([0.0, 250.0, 100.0])
    high = np.array([500.0, 250.0, 100.0])
    assert _allowed(S, low, low) and _allowed(S, high, high)
    assert _allowed(S, low, np.array([0.0, 245.0, 100.0]))
    batch_low = np.array([[5.0, 250.0, 100.0], [-1.0, 250.0, 100.0]])
    batch_high = np.array([[495.0, 250.0, 100.0], [501.0, 250.0, 100.0]])
    assert _allowed(S, low, batch_low).tolist() == [True, False]
    assert _allowed(S, high, batch_high).tolist() == [True, False]


def test_the_nearest_disk_point_of_a_point_over_the_disk_is_below_it():
    # Over the disk (5 m off the centre), the nearest point is straight below, the normal up.
    nearest, normal = _nearest_and_normal(S, np.array([295.0, 150.0, 110.0]))
    assert_array_equal(nearest, [295.0, 150.0, 100.0])
    assert_array_equal(normal, [0.0, 0.0, 1.0])


def test_a_point_on_the_disk_gets_the_upward_normal():
    # Norm 0: the normal is the unit vector up, exactly.
    nearest, normal = _nearest_and_normal(S, np.array([300.0, 160.0, 100.0]))
    assert_array_equal(nearest, [300.0, 160.0, 100.0])
    assert_array_equal(normal, [0.0, 0.0, 1.0])


def test_a_point_half_a_metre_beside_the_rim_gets_the_radial_normal():
    # Distances under 1 m are normalised like any other.
    nearest, normal = _nearest_and_normal(S, np.array([315.5, 150.0, 100.0]))
    assert_array_equal(nearest, [315.0, 150.0, 100.0])
    assert_array_equal(normal, [1.0, 0.0, 0.0])


# The ray of `_farther_out`: from the rim point (315, 150, 100), outwards and up (0.6, 0, 0.8);
# its point at r is r from the disk (0.6 r beyond the rim, 0.8 r above it).
RIM = np.array([315.0, 150.0, 100.0])
TILT = np.array([0.6, 0.0, 0.8])


def test_farther_out_takes_the_first_grid_point_past_out_m_within_reach():
    # From the ray's point at 25 m, the reach is 25 + 10 = 35 m; every point of (20, 35] is
    # allowed (the flight stays on the ray, at >= 20 m), so the first grid point is taken:
    # r = 20 + 15 / 256.
    here = RIM + 25.0 * TILT
    got = _farther_out(S, here, RIM, TILT, 20.0)
    assert_allclose(got, RIM + (20.0 + 15.0 / 256.0) * TILT, rtol=0, atol=1e-9)


def test_farther_out_starts_the_grid_at_out_m():
    # The same ray from 25 m with out_m = 30 m: the grid runs over (30, 35].
    here = RIM + 25.0 * TILT
    got = _farther_out(S, here, RIM, TILT, 30.0)
    assert_allclose(got, RIM + (30.0 + 5.0 / 256.0) * TILT, rtol=0, atol=1e-9)


def test_farther_out_finds_nothing_where_the_reach_only_touches_out_m():
    # From 10 m above the ray's point at 20 m (horizontal ray), the sphere of reach touches the
    # ray at r = 20 = out_m alone: nothing lies beyond out_m, though that point is allowed.
    here = np.array([335.0, 150.0, 110.0])
    radial = np.array([1.0, 0.0, 0.0])
    assert _allowed(S, here, RIM + 20.0 * radial)
    assert _farther_out(S, here, RIM, radial, 20.0) is None


def test_farther_out_skips_the_grid_points_out_of_reach():
    # From 100 m out on the horizontal ray, the reach is 110 m and the grid r = 20 + 90 i / 256;
    # the points within 10 m (r >= 90) are allowed, the first is i = 200.
    radial = np.array([1.0, 0.0, 0.0])
    got = _farther_out(S, RIM + 100.0 * radial, RIM, radial, 20.0)
    assert_allclose(got, RIM + (20.0 + 90.0 * 200 / 256) * radial, rtol=0, atol=1e-9)
    # From far away the sphere of reach misses the ray.
    assert _farther_out(S, np.array([100.0, 400.0, 150.0]), RIM, TILT, 20.0) is None


# --- local_tail_cost: n_k = floor((L_k - 1) / b) + 1 slots at F_max, b = 1e8 * 0.5 / 1000 =
# 50 000 bits; a slot costs (w1 * E + w2 * delta_t) / K with E = 0.5 * 1e-28 * 1e24 = 5e-5 J.


def _slots_cost(slots):
    energy = S.slot_s * S.user_capacitance * S.max_user_cpu_hz**3
    w1 = S.energy_weight
    return (w1 * energy + (1.0 - w1) * S.slot_s) * slots / S.num_users


def test_tail_cost_counts_no_slot_for_a_user_without_data_and_one_for_a_single_bit():
    bits = np.array([0.0, 1.0, 50_000.0, 50_001.0, 0.0])  # 0 + 1 + 1 + 2 + 0 slots
    assert_allclose(local_tail_cost(S, bits), _slots_cost(4), rtol=1e-12)
    assert_allclose(local_tail_cost(S, np.zeros(5)), 0.0, atol=0)


def test_tail_cost_sums_over_users_only_for_a_batch():
    bits = np.array([[1e8, 0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 0.0, 0.0, 0.0]])
    assert_allclose(local_tail_cost(S, bits), [_slots_cost(2000), _slots_cost(2)], rtol=1e-12)


def test_tail_cost_of_float32_bits_is_computed_in_float64():
    # 1e8 bits need 2000 slots; in float32, 1e8 - 1 rounds back to 1e8, which would make 2001.
    bits = np.array([1e8, 0.0, 0.0, 0.0, 0.0], dtype=np.float32)
    assert_allclose(local_tail_cost(S, bits), _slots_cost(2000), rtol=1e-12)
