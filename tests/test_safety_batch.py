"""The safety layer batched over decisions gives each row exactly what a call of its own gives."""

import numpy as np
import pytest

from model.geometry import spherical_step_m
from model.scenario import Scenario, with_random_users
from model.transition import initial_state, positions_of, stack_positions
from solvers.safety import safe_next_position, shield_decision

BATCH = 48


def _rows(scenario, rng):
    """Allowed UAV positions (a shielded random walk per row) and proposals from there, some
    aimed at the eavesdropper's disk and some far beyond V_max delta_t, for random layouts."""
    s = scenario
    k = s.num_users
    scenarios = [with_random_users(s, int(seed)) for seed in rng.integers(0, 10_000, BATCH)]
    per_row = [positions_of(one) for one in scenarios]
    disk_point = np.array([*s.eve_centre, s.eve_altitude_m + 5.0])
    positions, remaining = [], []
    for one, pos in zip(scenarios, per_row, strict=True):
        state = initial_state(one)
        here = state.position_m
        for _ in range(int(rng.integers(0, 25))):
            unit = rng.uniform(size=3 + 2 * k)
            heading = spherical_step_m(
                here, unit[0] * s.max_speed_mps, unit[1] * np.pi, unit[2] * 2 * np.pi, s.slot_s
            )
            heading = heading + 0.6 * (disk_point - heading)
            here = shield_decision(
                one, pos, here, state.remaining_bits, heading, unit[3 : 3 + k],
                unit[3 + k :], scheme="noma",
            ).next_position_m  # fmt: skip
        positions.append(here)
        left = state.remaining_bits * (rng.uniform(size=k) < 0.8)
        remaining.append(left)
    here = np.array(positions)
    unit = rng.uniform(size=(BATCH, 3 + 2 * k))
    reach = np.where(rng.uniform(size=BATCH) < 0.2, 3.0, 1.0)  # some steps far too long
    proposed = spherical_step_m(
        here, reach * unit[:, 0] * s.max_speed_mps, unit[:, 1] * np.pi, unit[:, 2] * 2 * np.pi,
        s.slot_s,
    )  # fmt: skip
    towards = rng.uniform(size=BATCH) < 0.5
    proposed[towards] += 0.7 * (disk_point - proposed[towards])
    power = unit[:, 3 : 3 + k] * s.max_tx_power_w
    cpu = unit[:, 3 + k :] * s.max_user_cpu_hz
    return per_row, here, np.array(remaining), proposed, power, cpu


@pytest.mark.parametrize("scheme", ["noma", "tdma"])
@pytest.mark.parametrize(
    "scenario",
    [Scenario(), Scenario(max_uav_cpu_hz=2.0e9), Scenario(slot_s=6.0)],
    ids=["paper", "uav-cpu-bound", "long-slots"],
)
def test_a_batch_of_decisions_is_shielded_row_for_row_exactly(scenario, scheme):
    rng = np.random.default_rng(7)
    per_row, here, remaining, proposed, power, cpu = _rows(scenario, rng)
    batched = shield_decision(
        scenario, stack_positions(per_row), here, remaining, proposed, power, cpu, scheme=scheme
    )
    changed = 0
    for row, pos in enumerate(per_row):
        alone = shield_decision(
            scenario, pos, here[row], remaining[row], proposed[row], power[row], cpu[row],
            scheme=scheme,
        )  # fmt: skip
        for name, value in alone._asdict().items():
            np.testing.assert_array_equal(getattr(batched, name)[row], value, err_msg=name)
        changed += bool(alone.moved) + int(alone.raised.sum() + alone.silenced.sum())
    assert changed > 0  # the layer had work to do in these rows


def test_batched_steps_end_where_steps_one_by_one_end():
    s = Scenario(slot_s=6.0)
    rng = np.random.default_rng(3)
    _, here, _, proposed, _, _ = _rows(s, rng)
    ends, moved = safe_next_position(s, here, proposed)
    for row in range(BATCH):
        end, was_moved = safe_next_position(s, here[row], proposed[row])
        np.testing.assert_array_equal(ends[row], end)
        assert moved[row] == was_moved
    assert moved.any() and not moved.all()


def test_unstacked_positions_are_shared_by_every_row():
    scenario = Scenario()
    rng = np.random.default_rng(11)
    _, here, remaining, proposed, power, cpu = _rows(scenario, rng)
    pos = positions_of(scenario)
    batched = shield_decision(scenario, pos, here, remaining, proposed, power, cpu, scheme="noma")
    for row in range(BATCH):
        alone = shield_decision(
            scenario, pos, here[row], remaining[row], proposed[row], power[row], cpu[row],
            scheme="noma",
        )  # fmt: skip
        np.testing.assert_array_equal(batched.tx_power_w[row], alone.tx_power_w)


def test_a_batch_of_positions_must_match_the_decisions():
    s = Scenario()
    per_row = stack_positions([positions_of(with_random_users(s, seed)) for seed in range(3)])
    state = initial_state(s, (2,))
    with pytest.raises(ValueError, match="a batch of 3 user positions for 2 decisions"):
        shield_decision(
            s, per_row, state.position_m, state.remaining_bits, state.position_m,
            np.zeros((2, s.num_users)), np.zeros((2, s.num_users)), scheme="noma",
        )  # fmt: skip
