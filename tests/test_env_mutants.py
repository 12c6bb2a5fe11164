"""drl/env.py beyond tests/test_env.py and tests/test_env_shield.py: what mutation testing found
unpinned (docs/mutation.md)."""

import math

import numpy as np
import pytest

from drl.env import ObservationLayout, UavMecEnv


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"intervention_penalty": math.nan}, r"intervention_penalty = nan; allowed: a number >= 0"),
        ({"intervention_penalty": math.inf}, r"intervention_penalty = inf"),
        ({"shaping_discount": 0.0}, r"shaping_discount = 0.0; allowed: None or \(0, 1\]"),
        ({"shaping_discount": 1.5}, r"shaping_discount = 1.5"),
        ({"silence_threshold": 1.0}, r"silence_threshold = 1.0; allowed: \[0, 1\)"),
        ({"silence_threshold": -0.1}, r"silence_threshold = -0.1"),
        ({"max_slots": 0}, r"max_slots = 0; allowed: an integer >= 1"),
    ],
)
def test_bad_settings_are_refused_naming_value_and_range(scenario, kwargs, message):
    with pytest.raises(ValueError, match=message):
        UavMecEnv(scenario, **kwargs)


def test_the_edges_of_the_allowed_settings_are_allowed(scenario):
    env = UavMecEnv(scenario, shaping_discount=1.0, silence_threshold=0.0, max_slots=1)
    assert env.shaping_discount == 1.0 and env.silence_threshold == 0.0 and env.max_slots == 1


def _action(env, speed=0.5, polar=0.5, azimuth=0.5, power=0.5, cpu=0.5):
    slices = env.action_layout
    a = np.empty(slices.size, dtype=np.float32)
    a[slices.motion] = speed, polar, azimuth
    a[slices.power] = power
    a[slices.cpu] = cpu
    return a


@pytest.mark.parametrize(("size", "users"), [(15, 1), (23, 5), (213, 100)])
def test_an_observation_size_gives_its_number_of_users(size, users):
    assert ObservationLayout.num_users(size) == users


@pytest.mark.parametrize("size", [13, 11, 14, 24])
def test_a_size_no_number_of_users_gives_is_refused(size):
    with pytest.raises(ValueError, match=f"no number of users gives an observation of {size} "):
        ObservationLayout.num_users(size)


def test_the_uav_entries_come_before_the_users():
    assert ObservationLayout.UAV_ENTRIES == 13
    assert ObservationLayout.of(2).secrecy == slice(13, 15)


def test_a_step_of_length_zero_keeps_the_proposed_angles(scenario):
    env = UavMecEnv(scenario)
    env.reset()
    proposed = _action(env, speed=0.0, polar=0.3, azimuth=0.7, power=0.0)
    info = env.step(proposed)[4]
    executed = info["executed_action"]
    assert executed.dtype == np.float32
    assert executed[0] == 0.0 and executed[1] == np.float32(0.3) and executed[2] == np.float32(0.7)
    assert not info["shield_moved"]


def test_the_executed_action_plays_at_least_the_layers_power(scenario):
    env = UavMecEnv(scenario, "tdma")
    env.reset(seed=0)
    info = env.step(_action(env, speed=0.0, power=1.0, cpu=1.0))[4]
    executed = info["executed_action"][env.action_layout.power].astype(float)
    played = env.export_plan().tx_power_w[0]
    assert (executed * scenario.max_tx_power_w >= played).all()
    assert np.allclose(executed * scenario.max_tx_power_w, played, rtol=1e-6)
    assert info["shield_raised"] + info["shield_silenced"] > 0


def test_the_intervention_penalty_is_charged_per_change(scenario):
    envs = UavMecEnv(scenario, "tdma"), UavMecEnv(scenario, "tdma", intervention_penalty=2.5)
    a = _action(envs[0], speed=1.0, power=1.0, cpu=1.0)
    (_, plain, *_, unpenalised), (_, reward, *_, info) = (
        (env.reset(seed=0), env.step(a))[1] for env in envs
    )
    changes = info["shield_raised"] + info["shield_silenced"] + int(info["shield_moved"])
    assert changes > 0 and info["penalty_intervention"] == 2.5 * changes
    assert unpenalised["penalty_intervention"] == 0.0
    assert plain - reward == pytest.approx(2.5 * changes, rel=1e-12)


def test_the_slot_counter_in_info_counts_from_zero(scenario):
    for shield in ("none", "safe"):
        env = UavMecEnv(scenario, shield=shield)
        env.reset()
        assert [env.step(_action(env))[4]["slot"] for _ in range(3)] == [0, 1, 2]
