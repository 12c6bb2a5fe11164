"""The safety layer: every slot it returns breaks no constraint, within the bounds, idempotent."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from model.constraints import SlotViolations
from model.geometry import distance_to_disk_m, segment_distance_to_disk_m, spherical_step_m
from model.rates import least_secure_power_w
from model.scenario import Scenario, with_random_users
from model.transition import (
    gains_to_uav,
    initial_state,
    positions_of,
    secrecy_shortfall_bps,
    slot_rates,
    slot_transition,
)
from solvers.safety import max_secrecy_passes, safe_next_position, shield_decision

SCHEMES = st.sampled_from(["noma", "tdma"])


def _decision(scenario, position, unit):
    """A decision from a uniformly random action in [0, 1]^(3 + 2K), scaled like the env's."""
    s = scenario
    k = s.num_users
    heading = spherical_step_m(
        position, unit[0] * s.max_speed_mps, unit[1] * np.pi, unit[2] * 2 * np.pi, s.slot_s
    )
    return heading, unit[3 : 3 + k] * s.max_tx_power_w, unit[3 + k :] * s.max_user_cpu_hz


def _broken(violations: SlotViolations) -> dict[str, float]:
    return {name: float(np.max(v)) for name, v in violations._asdict().items() if np.any(v > 0)}


@settings(max_examples=40)
@given(
    layout_seed=st.integers(0, 10_000),
    scheme=SCHEMES,
    action_seed=st.integers(0, 2**32 - 1),
    towards_disk=st.booleans(),
    slot_s=st.sampled_from([0.5, 6.0]),  # 6 s: steps of up to 120 m can cross the whole disk
)
def test_every_shielded_slot_of_a_random_walk_breaks_nothing(
    layout_seed, scheme, action_seed, towards_disk, slot_s
):
    s = with_random_users(Scenario(slot_s=slot_s), layout_seed)
    pos = positions_of(s)
    rng = np.random.default_rng(action_seed)
    state = initial_state(s)
    disk_point = np.array([*s.eve_centre, s.eve_altitude_m + 5.0])
    for _ in range(60):
        heading, power, cpu = _decision(s, state.position_m, rng.uniform(size=3 + 2 * s.num_users))
        if towards_disk:  # aim at E's disk so that collision avoidance has work to do
            heading = heading + 0.7 * (disk_point - heading)
        decision = shield_decision(
            s, pos, state.position_m, state.remaining_bits, heading, power, cpu, scheme=scheme
        )
        outcome = slot_transition(
            s, pos, state, decision.next_position_m, decision.tx_power_w, decision.cpu_hz,
            scheme=scheme,
        )  # fmt: skip
        assert _broken(outcome.flows.violations) == {}
        # Bounds: never above P_max, F_max, V_max; never a power raised from silence.
        assert (decision.tx_power_w <= s.max_tx_power_w).all()
        assert (decision.cpu_hz <= s.max_user_cpu_hz).all()
        assert outcome.flows.speed_mps <= s.max_speed_mps * (1 + 1e-9)
        assert not (decision.tx_power_w[power == 0.0] > 0.0).any()
        # Idempotent: the layer leaves its own output as it is.
        again = shield_decision(
            s, pos, state.position_m, state.remaining_bits, decision.next_position_m,
            decision.tx_power_w, decision.cpu_hz, scheme=scheme,
        )  # fmt: skip
        assert np.array_equal(again.next_position_m, decision.next_position_m)
        assert np.array_equal(again.tx_power_w, decision.tx_power_w)
        assert np.array_equal(again.cpu_hz, decision.cpu_hz)
        assert not again.moved and not again.raised.any() and not again.silenced.any()
        state = outcome.state
        if state.uav_energy_left_j <= 0.0 or not state.remaining_bits.any():
            break


def test_the_least_secure_power_is_secure_and_anything_less_is_not(scenario, paper_positions, rng):
    for scheme, share in (("noma", 1.0), ("tdma", 1.0 / scenario.num_users)):
        for _ in range(300):
            position = np.array([*rng.uniform(0, 500, 2), rng.uniform(100, 150)])
            gain = gains_to_uav(scenario, paper_positions, position)
            power = rng.uniform(0.001, 0.1, 5) * (rng.uniform(size=5) < 0.7)
            rates = slot_rates(scenario, paper_positions, gain, power, scheme=scheme)
            least = least_secure_power_w(
                rates.sinr_at_uav, rates.sinr_at_eve, power, scenario.min_secrecy_rate_bps,
                scenario.bandwidth_hz, share,
            )  # fmt: skip
            assert np.isnan(least[power == 0.0]).all()
            for user in np.flatnonzero(power > 0.0):
                trial = power.copy()
                trial[user] = least[user] if np.isfinite(least[user]) else 1e3
                secrecy = slot_rates(scenario, paper_positions, gain, trial, scheme=scheme)
                shortfall = secrecy_shortfall_bps(secrecy.secrecy_bps, scenario)[user]
                if np.isfinite(least[user]):
                    assert shortfall == 0.0
                    trial[user] = least[user] * (1 - 1e-6)
                    below = slot_rates(scenario, paper_positions, gain, trial, scheme=scheme)
                    assert below.secrecy_bps[user] < scenario.min_secrecy_rate_bps
                else:  # no power is secure: not even 1 kW
                    assert shortfall > 0.0


def test_a_step_into_the_disk_is_pushed_out_to_d_min(scenario):
    s = scenario
    # 19 m outside the rim and 10 m above the disk (21.5 m away), then 9 m towards it: 10 m
    # outside and 10 m above, 14.1 m from the disk.
    here = np.array([s.eve_centre[0] - s.eve_radius_m - 19.0, s.eve_centre[1], 110.0])
    into = here + np.array([9.0, 0.0, 0.0])
    end, moved = safe_next_position(s, here, into)
    gap = distance_to_disk_m(end, s.eve_centre, s.eve_radius_m, s.eve_altitude_m)
    assert moved and gap == pytest.approx(s.min_eve_distance_m)
    assert np.linalg.norm(end - here) <= s.max_speed_mps * s.slot_s
    # The nearest allowed point: pushed along the normal by exactly what was missing.
    assert np.linalg.norm(end - into) == pytest.approx(s.min_eve_distance_m - np.hypot(10, 10))


def test_a_step_whose_push_would_leave_the_box_is_shortened():
    # E's disk at 140 m, Z_max 150 m: at the ceiling, 20.5 m outside the rim, a 10 m step towards
    # the disk ends 10.5 m outside and 10 m above it (14.5 m away); the push along the normal
    # would climb to 153.8 m, out of the box, so the step is cut where the distance is d_min:
    # 10 m above, sqrt(20^2 - 10^2) = 17.32 m outside the rim.
    s = Scenario(eve_altitude_m=140.0)
    here = np.array([s.eve_centre[0] - s.eve_radius_m - 20.5, s.eve_centre[1], 150.0])
    end, moved = safe_next_position(s, here, here + np.array([10.0, 0.0, 0.0]))
    outside = s.eve_centre[0] - s.eve_radius_m - end[0]
    gap = distance_to_disk_m(end, s.eve_centre, s.eve_radius_m, s.eve_altitude_m)
    assert moved and end[2] == 150.0 and end[1] == here[1]
    assert gap >= s.min_eve_distance_m * (1 - 1e-9)
    assert np.sqrt(20.0**2 - 10.0**2) <= outside <= np.sqrt(20.0**2 - 10.0**2) + 10.0 / 256


def _flight_gap(s, here, end):
    return segment_distance_to_disk_m(here, end, s.eve_centre, s.eve_radius_m, s.eve_altitude_m)


def test_a_step_across_the_disk_is_cut_before_it():
    # The case: slot_s = 6, a 106 m step through the disk at E's altitude, both ends
    # 28 m from the disk. The end is kept 20 m before the rim, on the line, where the flight
    # meets d_min: the nearest end of the half-space in front of q_S(n).
    s = Scenario(slot_s=6.0)
    here = np.array([290.0 - 25.0 - 28.0, 150.0, 100.0])
    end, moved = safe_next_position(s, here, np.array([290.0 + 25.0 + 28.0, 150.0, 100.0]))
    assert moved and _flight_gap(s, here, end) >= s.min_eve_distance_m * (1 - 1e-9)
    assert_allclose(end, [290.0 - 25.0 - 20.0, 150.0, 100.0])


@pytest.mark.parametrize("altitude", [100.0, 112.0])
def test_a_uav_on_the_keep_out_boundary_slides_along_it(scenario, altitude):
    # At d_min from the rim, a policy asking each slot for the point 10 m further round the
    # boundary asks for a chord that dips below d_min; the layer moves the UAV across the
    # tangent instead, so it keeps going round (it does not stop on the boundary).
    s = scenario
    centre = s.eve_centre
    lift = altitude - s.eve_altitude_m
    rim = s.eve_radius_m + np.sqrt(s.min_eve_distance_m**2 - lift**2)  # boundary's radius here

    def round_the_boundary(angle):
        return np.array([*(centre + rim * np.array([np.cos(angle), np.sin(angle)])), altitude])

    here = round_the_boundary(1.0)
    travelled = 0.0
    for _ in range(12):
        angle = np.arctan2(here[1] - centre[1], here[0] - centre[0])
        ask = round_the_boundary(angle - 10.0 / rim)
        assert _flight_gap(s, here, ask) < s.min_eve_distance_m * (1 - 1e-6)  # the chord dips
        end, moved = safe_next_position(s, here, ask)
        assert moved and _flight_gap(s, here, end) >= s.min_eve_distance_m * (1 - 1e-9)
        assert np.linalg.norm(end - ask) < 1.5  # near what was asked
        travelled += np.linalg.norm(end - here)
        here = end
    assert travelled > 12 * 9.5


def test_an_allowed_step_is_left_alone(scenario):
    here = scenario.uav_start
    end, moved = safe_next_position(scenario, here, here + np.array([5.0, 3.0, 1.0]))
    assert not moved and np.array_equal(end, here + np.array([5.0, 3.0, 1.0]))


def test_a_too_long_step_is_cut_to_v_max(scenario):
    here = scenario.uav_start + np.array([0.0, 0.0, 20.0])
    end, moved = safe_next_position(scenario, here, here + np.array([30.0, 0.0, 0.0]))
    assert moved and np.linalg.norm(end - here) == pytest.approx(10.0)


def test_insecure_users_are_raised_or_silenced_and_secure_ones_kept(scenario, paper_positions):
    s = scenario
    state = initial_state(s)
    power = np.full(s.num_users, 0.02)
    decision = shield_decision(
        s, paper_positions, state.position_m, state.remaining_bits, state.position_m, power,
        np.full(s.num_users, 1e8), scheme="noma",
    )  # fmt: skip
    before = slot_rates(
        s, paper_positions, gains_to_uav(s, paper_positions, state.position_m), power, scheme="noma"
    )
    insecure = secrecy_shortfall_bps(before.secrecy_bps, s) > 0.0
    changed = decision.raised | decision.silenced
    assert insecure.any() and changed.any()
    # Nothing but insecure users (and those an insecure user's fix exposed) is touched.
    assert not (decision.raised & decision.silenced).any()
    assert (decision.tx_power_w[decision.raised] > power[decision.raised]).all()
    assert (decision.tx_power_w[decision.silenced] == 0.0).all()


def test_the_uav_cpu_bound_silences_the_smallest_contributors(paper_positions):
    # A UAV CPU that takes barely one user's secure rate: the layer keeps the CPU within it.
    s = Scenario(max_uav_cpu_hz=2.0e9)
    pos = positions_of(s)
    state = initial_state(s)
    here = np.array([150.0, 250.0, 100.0])
    decision = shield_decision(
        s, pos, here, state.remaining_bits, here, np.full(s.num_users, 0.1),
        np.full(s.num_users, 1e8), scheme="tdma",
    )  # fmt: skip
    outcome = slot_transition(
        s, pos, state._replace(position_m=here), here, decision.tx_power_w, decision.cpu_hz,
        scheme="tdma",
    )  # fmt: skip
    assert outcome.flows.violations.uav_cpu == 0.0
    assert decision.silenced.any()


def test_idle_users_are_zeroed(scenario, paper_positions):
    state = initial_state(scenario)
    remaining = state.remaining_bits.copy()
    remaining[2] = 0.0
    decision = shield_decision(
        scenario, paper_positions, state.position_m, remaining, state.position_m,
        np.full(5, 0.05), np.full(5, 1e8), scheme="noma",
    )  # fmt: skip
    assert decision.tx_power_w[2] == 0.0 and decision.cpu_hz[2] == 0.0


def test_the_pass_bound_covers_every_raise_and_silencing():
    # K silencings, at most K raises between two of them, one final pass.
    assert max_secrecy_passes(5) == 5 * 6 + 5 + 1


def test_non_finite_proposals_are_refused(scenario, paper_positions):
    state = initial_state(scenario)
    with pytest.raises(ValueError, match=r"tx_power_w .* non-finite"):
        shield_decision(
            scenario, paper_positions, state.position_m, state.remaining_bits, state.position_m,
            np.full(5, np.nan), np.full(5, 1e8), scheme="noma",
        )  # fmt: skip


@pytest.mark.parametrize("scheme", ["noma", "tdma"])
@pytest.mark.parametrize("floor_bps", [0.0, 0.9e6])
def test_a_user_the_eavesdropper_can_sit_on_is_silenced(scheme, floor_bps):
    # z_E = 0 and U4 at the disk's centre: its worst-case gain at E is infinite, so no power is
    # secure (and with R_min^sec = 0 its secrecy rate is 0 at any power): the layer silences it
    # and keeps the others' security, with no NaN on the way (once an AssertionError).
    users = list(Scenario().users_xy_m)
    users[3] = Scenario().eve_centre_xy_m
    s = Scenario(eve_altitude_m=0.0, users_xy_m=users, min_secrecy_rate_bps=floor_bps)
    pos = positions_of(s)
    assert np.isposinf(pos.eve.user_gain_ub[3]) and np.isfinite(pos.eve.user_gain_ub[[0, 4]]).all()
    state = initial_state(s)
    everyone = np.full(s.num_users, s.max_tx_power_w)
    decision = shield_decision(
        s, pos, state.position_m, state.remaining_bits, state.position_m, everyone,
        np.zeros(s.num_users), scheme=scheme,
    )  # fmt: skip
    assert decision.tx_power_w[3] == 0.0 and decision.silenced[3]
    rates = slot_rates(
        s, pos, gains_to_uav(s, pos, state.position_m), decision.tx_power_w, scheme=scheme
    )
    assert not np.isnan(rates.secrecy_bps).any()
    assert not (secrecy_shortfall_bps(rates.secrecy_bps, s) * (decision.tx_power_w > 0)).any()
    # Sending, its worst case is unbounded and its secrecy rate 0; its least power is inf.
    loud = slot_rates(s, pos, gains_to_uav(s, pos, state.position_m), everyone, scheme=scheme)
    assert np.isposinf(loud.at_eve_bps[3]) and loud.secrecy_bps[3] == 0.0
    least = least_secure_power_w(
        loud.sinr_at_uav, loud.sinr_at_eve, everyone, 0.9e6, s.bandwidth_hz, 1.0
    )
    assert np.isposinf(least[3])
