"""Tests that kill mutants of model/transition.py (docs/mutation.md).

The rules of docs/model.md at their edges (exactly one bit left, a CPU of zero), the tolerance of
`FEASIBILITY_RTOL` from both sides, the eavesdropper's NOMA bound computed by hand, and the
model's arithmetic in double precision whatever precision the caller's arrays have.
"""

import dataclasses

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from model.rates import eve_channels, rate_bps
from model.scenario import random_users
from model.transition import (
    FEASIBILITY_RTOL,
    SlotState,
    _outside,
    excess_over,
    gains_to_uav,
    initial_state,
    positions_of,
    slot_flows,
    slot_transition,
)

HOVER = np.array([200.0, 250.0, 100.0])


def _state(scenario, remaining, position=HOVER):
    start = initial_state(scenario)
    return SlotState(np.array(position), np.asarray(remaining, float), start.uav_energy_left_j)


def test_one_bit_left_is_still_a_task(scenario, paper_positions):
    # Less than a bit is a residue (model.computing.FINISHED_BELOW_BITS); exactly one bit is data
    # the user still has to finish, so the user is active in the slot and computes it.
    remaining = [1.0, 0.0, 0.0, 0.0, 0.0]
    cpu = np.full(5, scenario.max_user_cpu_hz)
    outcome = slot_transition(
        scenario, paper_positions, _state(scenario, remaining), HOVER, np.zeros(5), cpu
    )
    flows = outcome.flows
    assert_array_equal(flows.active, [True, False, False, False, False])
    assert flows.local_bits[0] > 1.0 and flows.user_energy_j[0] > 0.0
    assert_array_equal(outcome.state.remaining_bits, 0.0)
    assert flows.cost > 0.0


def test_a_user_that_neither_computes_nor_sends_keeps_its_data_and_energy(
    scenario, paper_positions
):
    state = _state(scenario, np.full(5, scenario.task_bits))
    outcome = slot_transition(scenario, paper_positions, state, HOVER, np.zeros(5), np.zeros(5))
    assert_array_equal(outcome.flows.local_bits, 0.0)
    assert_array_equal(outcome.flows.user_energy_j, 0.0)
    assert_array_equal(outcome.state.remaining_bits, scenario.task_bits)


def test_slot_transition_is_noma_by_default(scenario, paper_positions):
    state = _state(scenario, np.full(5, scenario.task_bits))
    power = np.full(5, 0.05)
    args = (scenario, paper_positions, state, HOVER, power, np.zeros(5))
    default = slot_transition(*args).flows
    noma = slot_transition(*args, scheme="noma").flows
    assert_array_equal(default.rate_at_uav_bps, noma.rate_at_uav_bps)
    assert_array_equal(default.secrecy_rate_bps, noma.secrecy_rate_bps)


def test_the_next_state_holds_the_position_as_a_float_array(scenario, paper_positions):
    # SlotState.position_m is an array, also where the caller gave a list of ints.
    state = _state(scenario, np.full(5, scenario.task_bits))
    outcome = slot_transition(
        scenario, paper_positions, state, [201, 250, 100], np.zeros(5), np.zeros(5)
    )
    position = outcome.state.position_m
    assert isinstance(position, np.ndarray) and position.dtype == float
    assert_array_equal(position, [201.0, 250.0, 100.0])
    # and it steps on like any other state
    again = slot_transition(
        scenario, paper_positions, outcome.state, HOVER, np.zeros(5), np.zeros(5)
    )
    assert_allclose(again.flows.speed_mps, 1.0 / scenario.slot_s)


def test_positions_of_other_users_are_their_own(scenario, rng):
    users = random_users(scenario, rng)
    own = positions_of(scenario, users)
    assert_array_equal(own.users_xy_m, users)
    expected = eve_channels(scenario, users)
    for got, want in zip(own.eve, expected, strict=True):
        assert_array_equal(got, want)
    assert not np.allclose(own.eve.user_gain_ub, positions_of(scenario).eve.user_gain_ub, atol=0.0)


def test_noma_eve_rate_counts_the_users_weaker_everywhere(scenario, paper_positions):
    # R^ub_{k,E} of Section II-A by hand: h^ub_k p_k over the jammer at h^lb_J, the noise, and
    # every U_z weaker than U_k wherever E is, at h^lb_z.
    eve = paper_positions.eve
    assert eve.weaker_everywhere.any()
    power = np.array([0.1, 0.05, 0.08, 0.02, 0.1])
    flows = slot_flows(
        scenario, paper_positions, HOVER, HOVER, power, np.zeros(5), True, np.ones(5, bool)
    )
    floor = eve.jammer_gain_lb * scenario.jammer_power_w + scenario.noise_at_eve_w
    for k in range(5):
        weaker = [z for z in range(5) if eve.weaker_everywhere[k, z]]
        interference = sum(eve.user_gain_lb[z] * power[z] for z in weaker)
        sinr = eve.user_gain_ub[k] * power[k] / (floor + interference)
        assert_allclose(flows.rate_at_eve_bps[k], rate_bps(sinr, scenario.bandwidth_hz), rtol=1e-12)


def _violations(scenario, next_position, power=None, cpu=None):
    power = np.zeros(5) if power is None else power
    cpu = np.zeros(5) if cpu is None else cpu
    pos = positions_of(scenario)
    return slot_flows(
        scenario, pos, next_position, next_position, power, cpu, True, np.ones(5, bool)
    ).violations


@pytest.mark.parametrize("fraction", [0.5, 2.0])
def test_violations_below_the_relative_tolerance_are_noise(scenario, fraction):
    # FEASIBILITY_RTOL: a bound broken by less than that fraction of itself is no violation;
    # by more, it is one, of its full amount. Altitude and CPU frequency have bounds well above 1.
    s = scenario
    over = fraction * FEASIBILITY_RTOL
    high = np.array([*HOVER[:2], s.max_altitude_m * (1.0 + over)])
    cpu = np.full(5, s.max_user_cpu_hz * (1.0 + over))
    violations = _violations(s, high, cpu=cpu)
    if fraction < 1.0:
        assert violations.altitude == 0.0
        assert_array_equal(violations.frequency, 0.0)
    else:
        assert_allclose(violations.altitude, high[2] - s.max_altitude_m, rtol=1e-6)
        assert_allclose(violations.frequency, cpu - s.max_user_cpu_hz, rtol=1e-6)


@pytest.mark.parametrize("scheme", ["noma", "tdma"])
def test_float32_inputs_are_computed_in_double_precision(scenario, rng, scheme):
    # A caller's float32 arrays (the environment's actions are float32) give exactly the numbers
    # of the same values in float64: the model converts them before any arithmetic. Bounds that
    # float32 cannot hold make a float32 computation show.
    s = dataclasses.replace(scenario, min_altitude_m=99.7, max_altitude_m=149.7)
    pos = positions_of(s)
    position = np.array([210.3, 247.1, 123.4], dtype=np.float32)
    next_position = np.array([219.9, 251.7, 150.9], dtype=np.float32)
    power = rng.uniform(0.0, 0.12, size=5).astype(np.float32)
    cpu = rng.uniform(0.0, 1.1 * s.max_user_cpu_hz, size=5).astype(np.float32)
    active = np.ones(5, bool)
    single = slot_flows(s, pos, position, next_position, power, cpu, True, active, scheme=scheme)
    double = slot_flows(
        s, pos, *(a.astype(float) for a in (position, next_position, power, cpu)), True, active,
        scheme=scheme,
    )  # fmt: skip
    for name, value in single._asdict().items():
        if name == "violations":
            for kind, amount in value._asdict().items():
                assert_array_equal(amount, getattr(double.violations, kind), err_msg=kind)
        else:
            assert_array_equal(value, getattr(double, name), err_msg=name)
    assert double.violations.altitude > 0.0 and (double.violations.power > 0.0).any()
    assert_array_equal(gains_to_uav(s, pos, position), gains_to_uav(s, pos, position.astype(float)))


def test_the_feasibility_tolerance_is_inclusive():
    # A bound broken by exactly FEASIBILITY_RTOL times itself is noise (the comment's "at most");
    # the next float above is a violation. A 1 GHz bound and its 1 Hz tolerance add exactly.
    limit = 1e9
    tolerance = FEASIBILITY_RTOL * limit
    at_tolerance = limit + tolerance
    assert at_tolerance - limit == tolerance  # the case is exact, not rounded
    beyond = np.nextafter(at_tolerance, np.inf)
    assert excess_over(at_tolerance, limit) == 0.0 and excess_over(beyond, limit) > 0.0
    assert _outside(at_tolerance, 0.0, limit) == 0.0 and _outside(beyond, 0.0, limit) > 0.0
    assert _outside(-tolerance, 0.0, limit) == 0.0  # below the range, by the same 1 Hz
    assert _outside(np.nextafter(-tolerance, -np.inf), 0.0, limit) > 0.0
