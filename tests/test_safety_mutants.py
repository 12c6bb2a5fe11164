"""solvers/safety.py beyond tests/test_safety.py: what mutation testing found unpinned
(docs/mutation.md)."""

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from model.geometry import distance_to_disk_m
from model.rates import least_secure_power_w
from model.scenario import Scenario
from model.transition import (
    gains_to_uav,
    initial_state,
    positions_of,
    secrecy_shortfall_bps,
    slot_rates,
)
from solvers.safety import (
    _across_tangent,
    _allowed,
    _farther_out,
    _nearest_and_normal,
    local_tail,
    local_tail_cost,
    max_secrecy_passes,
    safe_next_position,
    safe_powers,
    secure_powers,
    shield_decision,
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


# --- step 2 in `safe_next_position` (the default scenario above unless said otherwise).


def test_a_step_barely_over_v_max_is_cut_to_it():
    # 10.5 m asked, V_max delta_t = 10 m: half a metre over is no rounding noise.
    here = np.array([0.0, 250.0, 120.0])
    end, moved = safe_next_position(S, here, here + np.array([10.5, 0.0, 0.0]))
    assert moved
    assert_allclose(end, [10.0, 250.0, 120.0], rtol=0, atol=1e-12)


def test_an_end_outside_the_box_is_put_on_its_faces():
    # y = -3 goes to the face y = 0; on a 600 m x 400 m area, x = 603 to the face x = 600 (not
    # the 400 m of the other side).
    end, moved = safe_next_position(S, np.array([5.0, 0.5, 120.0]), np.array([5.0, -3.0, 120.0]))
    assert moved
    assert_array_equal(end, [5.0, 0.0, 120.0])
    wide = Scenario(area_m=(600.0, 400.0))
    end, moved = safe_next_position(
        wide, np.array([595.0, 200.0, 120.0]), np.array([603.0, 200.0, 120.0])
    )
    assert moved
    assert_array_equal(end, [600.0, 200.0, 120.0])


def test_of_the_two_allowed_ends_the_one_nearer_the_asked_end_is_kept():
    # From (258, 178, 110), 20.17 m from the disk, the asked end (264, 185, 108) is 20.25 m from
    # it but its flight dips to 19.96 m. Both ends are found: the first clear point beyond
    # 20.25 m on the end's normal (0.09 m from the asked end) and the end across the tangent
    # plane at q_S(n)'s nearest disk point (0.74 m): the first is kept.
    here = np.array([258.0, 178.0, 110.0])
    ask = np.array([264.0, 185.0, 108.0])
    out_m = float(distance_to_disk_m(ask, S.eve_centre, S.eve_radius_m, S.eve_altitude_m))
    assert out_m > S.min_eve_distance_m
    nearest, normal = _nearest_and_normal(S, ask)
    farther = _farther_out(S, here, nearest, normal, out_m)
    across = _across_tangent(S, here, ask)
    assert np.linalg.norm(farther - ask) < 0.1 < 0.7 < np.linalg.norm(across - ask)
    end, moved = safe_next_position(S, here, ask)
    assert moved
    assert_array_equal(end, farther)


def test_a_uav_already_too_close_stays_where_it_is():
    # Outside the layer's precondition (q_S(n) allowed): 10 m from the rim, every flight starts
    # below d_min, no point of the step is allowed, and the UAV is kept at q_S(n).
    here = np.array([255.0, 150.0, 100.0])
    end, moved = safe_next_position(S, here, here + np.array([5.0, 0.0, 0.0]))
    assert moved
    assert_array_equal(end, here)


def test_farther_out_takes_the_one_point_where_the_reach_touches_the_ray_beyond_out_m():
    # From (345, 150, 110), 30 m out on the horizontal ray and 10 m above it, the sphere of reach
    # (10 m) touches the ray at r = 30 alone (b^2 = c = 900 exactly): that point, straight
    # below, is allowed (at V_max exactly) and is the answer.
    radial = np.array([1.0, 0.0, 0.0])
    got = _farther_out(S, np.array([345.0, 150.0, 110.0]), RIM, radial, 20.0)
    assert_array_equal(got, [345.0, 150.0, 100.0])


# --- step 3, `secure_powers`, on the default scenario (P_max = 0.1 W, R_min^sec = 0.9 Mbit/s).

# TDMA at (415, 188, 120): nobody interferes with anybody, so each user is settled alone. At
# these powers U2 and U5 are secure; U1 (least secure power 0.211 W > P_max) and U4 (none) are
# not and are silenced; U3 (0.0792 W) is raised to its least secure power.
TDMA_AT = np.array([415.0, 188.0, 120.0])
TDMA_POWER = np.array([0.04, 0.06, 0.03, 0.03, 0.04])


def _least(s, pos, gain, power, scheme):
    rates = slot_rates(s, pos, gain, power, scheme=scheme)
    share = 1.0 if scheme == "noma" else 1.0 / s.num_users
    least = least_secure_power_w(
        rates.sinr_at_uav, rates.sinr_at_eve, power, s.min_secrecy_rate_bps, s.bandwidth_hz, share
    )
    return secrecy_shortfall_bps(rates.secrecy_bps, s), least


def test_with_tdma_each_insecure_user_is_raised_within_p_max_or_silenced():
    pos = positions_of(S)
    gain = gains_to_uav(S, pos, TDMA_AT)
    shortfall, least = _least(S, pos, gain, TDMA_POWER, "tdma")
    assert (shortfall > 0).tolist() == [True, False, True, True, False]
    assert least[0] > S.max_tx_power_w and np.isposinf(least[3])
    assert TDMA_POWER[2] < least[2] <= S.max_tx_power_w
    power, _ = secure_powers(S, pos, gain, TDMA_POWER, scheme="tdma")
    assert_allclose(power, [0.0, 0.06, least[2], 0.0, 0.04], rtol=1e-12, atol=0)


def test_a_least_secure_power_of_exactly_p_max_is_within_the_bound():
    # The same slot with P_max set to U3's least secure power: U3 is raised to P_max exactly.
    pos = positions_of(S)
    gain = gains_to_uav(S, pos, TDMA_AT)
    least = _least(S, pos, gain, TDMA_POWER, "tdma")[1][2]
    s = Scenario(max_tx_power_w=float(least))
    power, _ = secure_powers(s, positions_of(s), gain, TDMA_POWER, scheme="tdma")
    assert power[2] == least == s.max_tx_power_w


def test_float32_powers_are_raised_in_double_precision():
    # float32 proposals give the float64 proposals' result, in float64 (a raise stored in a
    # float32 copy would round the least secure power).
    pos = positions_of(S)
    gain = gains_to_uav(S, pos, TDMA_AT)
    single = TDMA_POWER.astype(np.float32)
    power, _ = secure_powers(S, pos, gain, single, scheme="tdma")
    expected, _ = secure_powers(S, pos, gain, single.astype(float), scheme="tdma")
    assert power.dtype == np.float64
    assert_array_equal(power, expected)


def test_a_raise_that_costs_a_secure_user_its_security_is_refused():
    # NOMA at (110, 432, 150), U2 at 0.04 W (secure) and U4 at 0.05 W (insecure, least secure
    # power 0.076 W <= P_max). U4 is decoded after U2 at S, so its raise would leave U2 short of
    # R_min^sec: U4 is silenced instead, and U2 (secure alone) is kept.
    pos = positions_of(S)
    gain = gains_to_uav(S, pos, np.array([110.0, 432.0, 150.0]))
    proposal = np.array([0.0, 0.04, 0.0, 0.05, 0.0])
    shortfall, least = _least(S, pos, gain, proposal, "noma")
    assert shortfall[1] == 0.0 < shortfall[3] and least[3] <= S.max_tx_power_w
    raised = proposal.copy()
    raised[3] = least[3]
    assert _least(S, pos, gain, raised, "noma")[0][1] > 0.0
    power, _ = secure_powers(S, pos, gain, proposal, scheme="noma")
    assert_array_equal(power, [0.0, 0.04, 0.0, 0.0, 0.0])


def test_a_user_insecure_at_its_own_least_power_is_silenced_not_raised_again():
    # With R_min^sec = 1e-3 bit/s the least secure power is 3.6e-14 W, where the secrecy rate (a
    # difference of two rates near 0) misses R_min^sec by rounding; its least power read there
    # is itself. NOMA at (125, 473, 100), U1 alone.
    s = Scenario(min_secrecy_rate_bps=1e-3)
    pos = positions_of(s)
    gain = gains_to_uav(s, pos, np.array([125.0, 473.0, 100.0]))
    proposal = np.array([0.05, 0.0, 0.0, 0.0, 0.0])
    proposal[0] = _least(s, pos, gain, proposal, "noma")[1][0]
    shortfall, least = _least(s, pos, gain, proposal, "noma")
    assert shortfall[0] > 0.0 and least[0] == proposal[0]
    power, _ = secure_powers(s, pos, gain, proposal, scheme="noma")
    assert_array_equal(power, np.zeros(5))


# --- step 4, `safe_powers`.


def test_the_uav_cpu_bound_silences_the_smallest_contributor_first():
    # NOMA at (367, 57, 100), everyone at P_max: U1, U3, U4 stay, crediting 2.85, 1.15 and
    # 1.05 GHz of the UAV's CPU (5.05 GHz). With F_S^max = 4.5 GHz one must go: U4, the
    # smallest, not U1, the first.
    here = np.array([367.0, 57.0, 100.0])
    everyone = np.full(5, S.max_tx_power_w)
    free = safe_powers(S, positions_of(S), here, everyone, scheme="noma")
    assert_array_equal(free, [0.1, 0.0, 0.1, 0.1, 0.0])
    s = Scenario(max_uav_cpu_hz=4.5e9)
    bound = safe_powers(s, positions_of(s), here, everyone, scheme="noma")
    assert_array_equal(bound, [0.1, 0.0, 0.1, 0.0, 0.0])


def test_a_uav_cpu_of_one_hertz_silences_all_five_transmitters():
    # TDMA at (219, 216, 100): all five are secure at P_max; F_S^max = 1 Hz takes none, so all
    # five silencings are made.
    here = np.array([219.0, 216.0, 100.0])
    everyone = np.full(5, S.max_tx_power_w)
    assert_array_equal(safe_powers(S, positions_of(S), here, everyone, scheme="tdma"), everyone)
    s = Scenario(max_uav_cpu_hz=1.0)
    assert_array_equal(safe_powers(s, positions_of(s), here, everyone, scheme="tdma"), np.zeros(5))


# --- step 1 and the refusals, `shield_decision`.


def test_non_finite_positions_and_frequencies_are_refused_by_name():
    state = initial_state(S)
    here = state.position_m
    args = (S, positions_of(S), here, state.remaining_bits)
    with pytest.raises(ValueError, match=r"^shield_decision: next_position_m = "):
        shield_decision(*args, here + np.nan, np.zeros(5), np.zeros(5), scheme="noma")
    with pytest.raises(ValueError, match=r"^shield_decision: cpu_hz = "):
        shield_decision(*args, here, np.zeros(5), np.full(5, np.inf), scheme="noma")


def test_frequencies_are_clipped_into_zero_to_f_max_and_a_one_bit_user_is_active():
    # U1 holds one bit (still data, so still active), U2 none (idle).
    state = initial_state(S)
    here = state.position_m
    bits = np.array([1.0, 0.0, 2.0, 5.0, 5.0])
    cpu = np.array([5e7, 5e7, 0.0, -3.0, 2e8])
    decision = shield_decision(
        S, positions_of(S), here, bits, here, np.zeros(5), cpu, scheme="noma"
    )
    assert_array_equal(decision.cpu_hz, [5e7, 0.0, 0.0, 0.0, 1e8])


def test_float32_proposals_are_clipped_in_double_precision():
    # float32 1 W and 200 MHz are clipped to P_max = 0.1 W and F_max = 123456789 Hz exactly,
    # neither of which a float32 holds (0.1 would become 0.10000000149, above P_max). TDMA at
    # (219, 216, 100), where everyone is secure at P_max.
    s = Scenario(max_user_cpu_hz=123456789.0)
    state = initial_state(s)
    here = np.array([219.0, 216.0, 100.0])
    decision = shield_decision(
        s, positions_of(s), here, state.remaining_bits, here, np.ones(5, np.float32),
        np.full(5, 2e8, np.float32), scheme="tdma",
    )  # fmt: skip
    assert_array_equal(decision.tx_power_w, np.full(5, 0.1))
    assert_array_equal(decision.cpu_hz, np.full(5, 123456789.0))
    assert decision.cpu_hz.dtype == np.float64


# --- `local_tail` and `local_tail_cost`: b = 50 000 bits a slot at F_max.


def test_the_tail_gives_one_bit_a_slot_at_f_max_and_an_idle_user_nothing():
    # U1 holds 1 bit (one slot), U3 50 001 (two: 1 bit is left after the first), the rest none.
    state = initial_state(S)._replace(remaining_bits=np.array([1.0, 0.0, 50_001.0, 0.0, 0.0]))
    tail = local_tail(S, positions_of(S), state, scheme="tdma")
    assert tail.num_slots == 2
    assert_array_equal(tail.cpu_hz, [[1e8, 0, 1e8, 0, 0], [0, 0, 1e8, 0, 0]])
    assert_array_equal(tail.remaining_bits, [[0, 0, 1, 0, 0], [0, 0, 0, 0, 0]])
    # The UAV has left: it flies (hovers) no more, so it spends no flight energy.
    assert_array_equal(tail.flows.flight_energy_j, [0.0, 0.0])


def test_the_tail_of_float32_bits_is_float64_even_with_no_slots():
    state = initial_state(S)._replace(remaining_bits=np.zeros(5, np.float32))
    tail = local_tail(S, positions_of(S), state, scheme="noma")
    assert tail.num_slots == 0 and tail.remaining_bits.dtype == np.float64


def test_tail_cost_counts_no_slot_for_an_idle_user_where_a_slot_is_under_a_bit():
    # F_max = 1 kHz: b = 1e3 * 0.5 / 1000 = 0.5 bit a slot. One bit takes one slot (0.5 bit left
    # is finished); an idle user none, not floor(-1 / 0.5) + 1 = -1.
    s = Scenario(task_bits=1e4, max_user_cpu_hz=1e3)
    energy = s.slot_s * s.user_capacitance * s.max_user_cpu_hz**3
    one_slot = (s.energy_weight * energy + (1.0 - s.energy_weight) * s.slot_s) / s.num_users
    assert_allclose(local_tail_cost(s, np.array([0.0, 1.0, 0.0, 0.0, 0.0])), one_slot, rtol=1e-12)
