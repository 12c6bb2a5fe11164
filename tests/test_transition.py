import dataclasses

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from model.scenario import random_users
from model.transition import (
    SlotState,
    initial_state,
    positions_of,
    slot_flows,
    slot_transition,
    stack_positions,
)


def step(scenario, state, next_position, power, cpu, serving=True, scheme="noma", pos=None):
    pos = positions_of(scenario) if pos is None else pos
    return slot_transition(scenario, pos, state, next_position, power, cpu, serving, scheme=scheme)


def hover_state(scenario, position=(200.0, 250.0, 100.0), remaining=None):
    state = initial_state(scenario)
    remaining = state.remaining_bits if remaining is None else np.asarray(remaining, float)
    return SlotState(np.array(position), remaining, state.uav_energy_left_j)


def test_idle_user_neither_transmits_nor_computes_nor_interferes(scenario):
    full = np.full(5, 0.1)
    cpu = np.full(5, 1e8)
    state = hover_state(scenario, remaining=[1e8, 0.0, 1e8, 1e8, 1e8])
    told = step(scenario, state, state.position_m, full, cpu).flows
    silent_power = full.copy()
    silent_power[1] = 0.0
    silent = step(scenario, state, state.position_m, silent_power, cpu).flows
    assert not told.active[1] and not told.transmitting[1]
    assert told.user_energy_j[1] == 0.0 and told.local_bits[1] == 0.0
    assert_array_equal(told.rate_at_uav_bps, silent.rate_at_uav_bps)
    assert_array_equal(told.rate_at_eve_bps, silent.rate_at_eve_bps)
    assert told.violations.secrecy[1] == 0.0


def test_insecure_transmission_costs_interferes_and_is_not_credited(scenario):
    # Above the users' centroid with everyone at full power, U4 and U5 fall below R_min.
    state = hover_state(scenario, position=(*scenario.users_xy.mean(axis=0), 100.0))
    full = np.full(5, 0.1)
    cpu = np.zeros(5)
    flows = step(scenario, state, state.position_m, full, cpu).flows
    insecure = flows.secrecy_rate_bps < scenario.min_secrecy_rate_bps
    assert insecure[3] and insecure[4]
    assert_array_equal(flows.offloaded_bits[insecure], 0.0)
    assert_allclose(
        flows.violations.secrecy[insecure],
        scenario.min_secrecy_rate_bps - flows.secrecy_rate_bps[insecure],
    )
    assert_allclose(flows.user_energy_j, 0.1 * scenario.slot_s)  # charged all the same
    # U4's insecure signal still interferes with the users the UAV decodes before it
    quieter = full.copy()
    quieter[3] = 0.0
    without = step(scenario, state, state.position_m, quieter, cpu).flows
    changed = ~np.isclose(without.rate_at_uav_bps, flows.rate_at_uav_bps, rtol=1e-9)
    changed[3] = False
    assert changed.any()
    secure = ~insecure
    assert_allclose(flows.offloaded_bits[secure], flows.secrecy_rate_bps[secure] * 0.5)


def test_slot_golden_values(scenario):
    state = hover_state(scenario)
    power = np.array([0.1, 0.0, 0.0, 0.0, 0.0])
    cpu = np.full(5, 1e8)
    outcome = step(scenario, state, state.position_m + [5.0, 0.0, 0.0], power, cpu)
    flows = outcome.flows
    assert_allclose(flows.speed_mps, 10.0)
    assert_allclose(flows.flight_energy_j, 126.0336867737212 * 0.5)
    assert_allclose(flows.local_bits, 5e4)
    assert_allclose(flows.user_energy_j, [5e-5 + 0.05] + [5e-5] * 4)
    uav_hz = flows.offloaded_bits[0] * 1000 / 0.5
    assert_allclose(flows.uav_computing_energy_j, 0.5 * 1e-28 * uav_hz**3)
    # U_c(n) = (0.5 * E + 0.5 * 5 users * 0.5 s) / 5
    assert_allclose(flows.cost, (0.5 * (0.05 + 5 * 5e-5) + 0.5 * 2.5) / 5)
    assert_allclose(outcome.state.remaining_bits, 1e8 - 5e4 - flows.offloaded_bits)
    assert_allclose(
        outcome.state.uav_energy_left_j,
        20000 - flows.flight_energy_j - flows.uav_computing_energy_j,
    )


def test_tdma_shares_the_slot(scenario):
    state = hover_state(scenario)
    power = np.full(5, 0.1)
    noma = step(scenario, state, state.position_m, power, np.zeros(5)).flows
    tdma = step(scenario, state, state.position_m, power, np.zeros(5), scheme="tdma").flows
    assert_allclose(tdma.user_energy_j, 0.1 * 0.5 / 5)
    alone = []
    for k in range(5):
        only = np.zeros(5)
        only[k] = 0.1
        alone.append(step(scenario, state, state.position_m, only, np.zeros(5)).flows)
    # a TDMA user sees no interference: its rate is B/K times the lone NOMA rate
    assert_allclose(tdma.rate_at_uav_bps, [a.rate_at_uav_bps[k] / 5 for k, a in enumerate(alone)])
    assert_allclose(tdma.rate_at_eve_bps, [a.rate_at_eve_bps[k] / 5 for k, a in enumerate(alone)])
    assert noma.rate_at_uav_bps.sum() > tdma.rate_at_uav_bps.sum()


def test_unknown_scheme(scenario):
    state = hover_state(scenario)
    with pytest.raises(ValueError, match="scheme = 'fdma' is not allowed; allowed: noma, tdma"):
        step(scenario, state, state.position_m, np.zeros(5), np.zeros(5), scheme="fdma")


def test_constraint_terms(scenario):
    state = hover_state(scenario, position=(240.0, 150.0, 150.0))
    cpu = np.full(5, 1e8)
    # 30 m in one slot is 60 m/s; and down to 95 m, 5 m straight below the disk's rim point
    # (265, 150, 100). The flight passes that rim point closer than its end: in the plane y = 150
    # the line from (240, 150) to (265, 95) is 125 / |(25, -55)| m from (265, 100).
    bad = step(scenario, state, [265.0, 150.0, 95.0], np.full(5, 0.1), cpu).flows.violations
    assert bad.speed > 0 and bad.altitude == pytest.approx(5.0)
    assert bad.collision == pytest.approx(20.0 - 125.0 / np.hypot(25.0, 55.0))
    over = step(scenario, state, state.position_m, np.full(5, 0.12), np.full(5, 1.1e8))
    assert_allclose(over.flows.violations.power, 0.02)
    assert_allclose(over.flows.violations.frequency, 1e7)
    negative = step(scenario, state, state.position_m, np.full(5, -0.01), np.full(5, -1.0))
    assert_allclose(negative.flows.violations.power, 0.01)
    assert_allclose(negative.flows.violations.frequency, 1.0)
    # v delta_t written as a norm again is 20 m/s give or take a rounding: not a violation
    edge = state.position_m + 10.0 * np.array([np.cos(0.3), np.sin(0.3), 0.0])
    assert step(scenario, state, edge, np.zeros(5), cpu).flows.violations.speed == 0.0


def test_uav_cpu_capacity(scenario):
    tight = dataclasses.replace(scenario, max_uav_cpu_hz=1e9)
    state = hover_state(tight, position=(*tight.users_xy[0], 100.0))
    power = np.array([0.1, 0, 0, 0, 0])
    flows = step(tight, state, state.position_m, power, np.zeros(5)).flows
    assert flows.violations.uav_cpu == pytest.approx(flows.offloaded_bits[0] * 1000 / 0.5 - 1e9)


def test_after_the_uav_leaves_nothing_is_received_or_charged(scenario):
    state = hover_state(scenario)
    power = np.array([0.1, 0, 0, 0, 0])
    far = state.position_m + [400.0, 0.0, 300.0]  # no speed or altitude limit once it has left
    outcome = step(scenario, state, far, power, np.full(5, 1e8), serving=False)
    flows = outcome.flows
    assert flows.rate_at_uav_bps[0] == 0.0 and flows.offloaded_bits[0] == 0.0
    assert flows.flight_energy_j == 0.0 and flows.uav_computing_energy_j == 0.0
    assert flows.violations.speed == 0 and flows.violations.altitude == 0
    assert flows.violations.secrecy[0] == scenario.min_secrecy_rate_bps  # sent to nobody
    assert outcome.state.uav_energy_left_j == scenario.uav_energy_budget_j


def test_energy_overrun(scenario):
    state = initial_state(scenario)._replace(uav_energy_left_j=np.float64(10.0))
    outcome = step(scenario, state, state.position_m, np.zeros(5), np.zeros(5))
    assert outcome.uav_energy_overrun_j == pytest.approx(168.49 * 0.5 - 10.0)


@pytest.mark.parametrize("scheme", ["noma", "tdma"])
def test_a_batch_steps_like_its_members(scenario, rng, scheme):
    batch = 6
    users = [random_users(scenario, rng) for _ in range(batch)]
    per_row = [positions_of(scenario, u) for u in users]
    position = np.column_stack([rng.uniform(0, 500, (batch, 2)), rng.uniform(100, 150, batch)])
    remaining = rng.uniform(0, 1e8, (batch, 5)) * (rng.uniform(size=(batch, 5)) < 0.8)
    energy = rng.uniform(0, 2e4, batch)
    state = SlotState(position, remaining, energy)
    nxt = position + rng.uniform(-8, 8, (batch, 3))
    power = rng.uniform(0, 0.1, (batch, 5))
    cpu = rng.uniform(0, 1e8, (batch, 5))
    serving = rng.uniform(size=batch) < 0.8
    together = slot_transition(
        scenario, stack_positions(per_row), state, nxt, power, cpu, serving, scheme=scheme
    )
    for b in range(batch):
        alone = slot_transition(
            scenario,
            per_row[b],
            SlotState(position[b], remaining[b], energy[b]),
            nxt[b],
            power[b],
            cpu[b],
            bool(serving[b]),
            scheme=scheme,
        )
        for name in (
            "rate_at_uav_bps",
            "rate_at_eve_bps",
            "secrecy_rate_bps",
            "offloaded_bits",
            "user_energy_j",
            "flight_energy_j",
            "cost",
        ):
            assert_allclose(
                getattr(together.flows, name)[b],
                getattr(alone.flows, name),
                rtol=1e-13,
                err_msg=name,
            )
        assert_allclose(together.state.remaining_bits[b], alone.state.remaining_bits, rtol=1e-13)
        for kind in together.flows.violations._fields:
            assert_allclose(
                getattr(together.flows.violations, kind)[b],
                getattr(alone.flows.violations, kind),
                rtol=1e-12,
                atol=0,
            )


def test_slot_flows_broadcasts_over_slots(scenario, paper_positions):
    positions = np.tile([200.0, 250.0, 120.0], (4, 1))
    flows = slot_flows(
        scenario,
        paper_positions,
        positions,
        positions,
        np.full((4, 5), 0.05),
        np.zeros((4, 5)),
        np.ones(4, bool),
        np.ones((4, 5), bool),
    )
    assert flows.rate_at_uav_bps.shape == (4, 5) and flows.cost.shape == (4,)
