"""drl/env.py beyond tests/test_env.py and tests/test_env_shield.py: what mutation testing found
unpinned (docs/mutation.md)."""

import dataclasses
import math
import re

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from drl.env import (
    EnvConfig,
    GeneralObservationSlices,
    ObservationSlices,
    UavMecEnv,
    observation_slices,
)
from solvers.safety import ShieldedDecision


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
    assert env.config.shaping_discount == 1.0 and env.config.silence_threshold == 0.0
    assert env.config.max_slots == 1


def _action(env, speed=0.5, polar=0.5, azimuth=0.5, power=0.5, cpu=0.5):
    slices = env.action_slices
    a = np.empty(slices.size, dtype=np.float32)
    a[slices.motion] = speed, polar, azimuth
    a[slices.power] = power
    a[slices.cpu] = cpu
    return a


@pytest.mark.parametrize(("size", "users"), [(15, 1), (23, 5), (213, 100)])
def test_an_observation_size_gives_its_number_of_users(size, users):
    assert ObservationSlices.num_users(size) == users


@pytest.mark.parametrize("size", [13, 11, 14, 24])
def test_a_size_no_number_of_users_gives_is_refused(size):
    with pytest.raises(ValueError, match=f"no number of users gives an observation of {size} "):
        ObservationSlices.num_users(size)


def test_the_uav_entries_come_before_the_users():
    assert ObservationSlices.UAV_ENTRIES == 13
    assert ObservationSlices.of(2).secrecy == slice(13, 15)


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
    executed = info["executed_action"][env.action_slices.power].astype(float)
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


# --- the second run (the general observation, the shifted power scaling, action_of) -----------
def _refused(error, message):
    # The whole message, anchored: a mangled message is a different message.
    return pytest.raises(error, match=f"^{re.escape(message)}$")


def test_refusals_name_the_setting_and_what_is_allowed(scenario):
    with _refused(ValueError, "observation = 'layout'; allowed: paper, general"):
        observation_slices(5, "layout")
    with _refused(ValueError, "EnvConfig.power_action = 'linear'; allowed: paper, shifted"):
        UavMecEnv(scenario, power_action="linear")
    with _refused(
        ValueError, "EnvConfig.shaping_discount: the shaping's potential needs shield='safe'"
    ):
        UavMecEnv(scenario, shield="none", shaping_discount=0.9)
    with _refused(ValueError, "EnvConfig.max_slots = 0; allowed: an integer >= 1"):
        EnvConfig(max_slots=0)
    with _refused(TypeError, "config = 'safe'; allowed: an EnvConfig or None"):
        UavMecEnv(scenario, "noma", "safe")
    with pytest.raises(TypeError, match=r"^unknown EnvConfig field\(s\): max_slot; allowed: "):
        UavMecEnv(scenario, max_slot=3)
    env = UavMecEnv(scenario)
    with _refused(RuntimeError, "call reset() before step()"):
        env.step(_action(env))
    with _refused(RuntimeError, "call reset() before action_of()"):
        env.action_of(np.zeros(3), np.zeros(5), np.zeros(5))
    # Before any reset as after a reset with no slot played.
    with _refused(RuntimeError, "no slot played since reset(): nothing to export"):
        env.export_plan()
    env.reset()
    with _refused(RuntimeError, "no slot played since reset(): nothing to export"):
        env.export_plan()
    bad = _action(env, speed=math.nan)
    with pytest.raises(ValueError, match=r"has non-finite entries; allowed: numbers in \[0, 1\]$"):
        env.step(bad)


def test_the_default_observation_is_the_papers(scenario):
    assert observation_slices(3) == ObservationSlices.of(3)
    # Until the first reset the episode is played on the scenario itself.
    env = UavMecEnv(scenario)
    assert env.episode_scenario is scenario


def test_the_general_observation_space_is_the_box_minus_one_one(scenario):
    space = UavMecEnv(scenario, observation="general").observation_space
    assert (space.low == -1.0).all() and (space.high == 1.0).all()


# A non-square area (X_max = 360 m, Y_max = 500 m) with the UAV above Z_min, 5 m from the area's
# +x edge: each entry's normaliser is told apart from the other axis's.
NARROW = {"area_m": (360.0, 500.0), "uav_start_m": (355.0, 250.0, 125.0)}


def test_each_axis_is_normalised_by_its_own_extent(scenario):
    narrow = dataclasses.replace(scenario, **NARROW)
    general = UavMecEnv(narrow, observation="general").reset()[0]
    obs = GeneralObservationSlices.of(5)
    users = np.asarray(narrow.users_xy_m)
    assert_allclose(general[obs.users][0::2], (users[:, 0] - 355.0) / 360.0, rtol=1e-6)
    assert_allclose(general[obs.users][1::2], (users[:, 1] - 250.0) / 500.0, rtol=1e-6)
    # z - Z_min over Z_max - Z_min = 25 / 50; the disk's radius over X_max.
    assert_allclose(general[obs.uav], [355 / 360, 250 / 500, 0.5], rtol=1e-6)
    assert_allclose(general[obs.eavesdropper], [-65 / 360, -100 / 500, 25 / 360], rtol=1e-6)
    assert_allclose(general[obs.jammer], [-55 / 360, 0.0], rtol=1e-6, atol=1e-7)
    paper = UavMecEnv(narrow).reset()[0]
    assert_allclose(paper[:3], [355 / 360, 250 / 500, 125 / 150], rtol=1e-6)
    # The flight box ends at X_max = 360 m: a 10 m step in +x stops there.
    env = UavMecEnv(narrow, shield="none")
    env.reset()
    info = env.step(_action(env, speed=1.0, polar=0.5, azimuth=0.0, power=0.0))[4]
    assert info["clipped_area"] and env.uav_position_m[0] == 360.0


def test_the_general_observation_shares_the_papers_own_state_entries(scenario):
    # E_S / E_S^max, R^sec / R^sec_max and L_k / L_k(0) are the same numbers in both observations.
    observations = []
    for observation in ("paper", "general"):
        env = UavMecEnv(scenario, shield="none", observation=observation)
        env.reset()
        observations.append(env.step(_action(env, speed=0.0, power=1.0, cpu=0.5))[0])
    paper, general = observations
    obs, general_obs = ObservationSlices.of(5), GeneralObservationSlices.of(5)
    assert 0.0 < paper[obs.energy][0] < 1.0
    assert ((paper[obs.secrecy] > 0.0) & (paper[obs.secrecy] < 1.0)).any()
    assert ((paper[obs.remaining] > 0.0) & (paper[obs.remaining] < 1.0)).all()
    assert general[general_obs.energy][0] == paper[obs.energy][0]
    assert_array_equal(general[general_obs.secrecy], paper[obs.secrecy])
    assert_array_equal(general[general_obs.remaining], paper[obs.remaining])


@pytest.mark.parametrize(
    ("uav_start_m", "jammer_xy_m", "clipped"),
    # The jammer 530 m ahead of the UAV, or 520 m behind it: 1.06 or -1.04 area widths.
    [((0.0, 250.0, 100.0), (530.0, 250.0), 1.0), ((480.0, 250.0, 100.0), (-40.0, 250.0), -1.0)],
)
def test_a_general_entry_outside_minus_one_one_is_clipped(scenario, uav_start_m, jammer_xy_m,
                                                          clipped):  # fmt: skip
    far = dataclasses.replace(scenario, uav_start_m=uav_start_m, jammer_xy_m=jammer_xy_m)
    env = UavMecEnv(far, observation="general")
    observation = env.reset()[0]
    assert observation[GeneralObservationSlices.of(5).jammer][0] == clipped
    assert env.observation_space.contains(observation)


def test_a_power_action_at_the_threshold_is_not_silence(scenario):
    # docs/model.md rule 2: silence is below the threshold; 0.25 is exact in float32 and float64.
    env = UavMecEnv(scenario, shield="none", silence_threshold=0.25)
    env.reset()
    env.step(_action(env, power=0.25))
    assert_array_equal(env.export_plan().tx_power_w[0], 0.25 * scenario.max_tx_power_w)


def test_action_of_gives_exact_actions_where_they_exist(scenario):
    # 0.05 W / 0.1 W = 0.5 exactly: no rounding up. A silent user's action is 0 exactly in the
    # shifted scaling too (t would play float32(0.1) -> 1.7e-10 W, not silence).
    half, silent = np.full(5, 0.05), np.zeros(5)
    env = UavMecEnv(scenario, shield="none")
    env.reset()
    here = env.uav_position_m
    assert_array_equal(env.action_of(here, half, silent)[env.action_slices.power], 0.5)
    shifted = UavMecEnv(scenario, shield="none", power_action="shifted")
    shifted.reset()
    action = shifted.action_of(here, silent, silent)
    assert_array_equal(action, 0.0)  # no step: angles 0; silence; CPU 0
    shifted.step(action)
    assert_array_equal(shifted.export_plan().tx_power_w[0], 0.0)


def test_action_of_clips_a_decision_outside_the_ranges(scenario):
    env = UavMecEnv(scenario, shield="none")
    env.reset()
    big = np.full(5, 3.0)
    slices = env.action_slices
    action = env.action_of(env.uav_position_m, big * scenario.max_tx_power_w,
                           -big * scenario.max_user_cpu_hz)  # fmt: skip
    assert_array_equal(action[slices.power], 1.0)
    assert_array_equal(action[slices.cpu], 0.0)
    action = env.action_of(env.uav_position_m, -big, big * scenario.max_user_cpu_hz)
    assert_array_equal(action[slices.power], 0.0)
    assert_array_equal(action[slices.cpu], 1.0)


def test_an_action_outside_the_box_is_clipped_before_scaling_without_the_layer(scenario):
    # Without the layer nothing else bounds the step: speed 2 flies V_max delta_t = 10 m east, and
    # a negative speed pointed west does not fly backwards (east from x = 0, into the area, where
    # the flight box would not stop it); a negative CPU action computes nothing.
    for speed, azimuth, length in ((2.0, 0.0, 10.0), (-1.0, 0.5, 0.0)):
        env = UavMecEnv(scenario, shield="none")
        env.reset()
        env.step(_action(env, speed=speed, polar=0.5, azimuth=azimuth, cpu=-1.0))
        plan = env.export_plan()
        step = np.diff(plan.positions_m, axis=0)[0]
        # 1e-9 m: the step's sines and cosines of pi / 2 round at about 1e-15 of its 10 m.
        assert np.linalg.norm(step) == pytest.approx(length, abs=1e-9)
        assert_array_equal(plan.cpu_hz[0], 0.0)


def test_the_episode_evaluation_reports_the_episode_as_played(scenario):
    env = UavMecEnv(scenario, "tdma")
    env.reset()
    for _ in range(3):
        env.step(_action(env))
    evaluation = env.episode_evaluation()
    assert evaluation.scheme == "tdma"
    # The slots were played in turn: one pass, and the trace's plan is the exported plan.
    assert evaluation.trace.passes == 1
    assert_array_equal(evaluation.trace.plan.positions_m, env.export_plan().positions_m)
    assert_array_equal(evaluation.trace.plan.tx_power_w, env.export_plan().tx_power_w)


def test_the_local_tail_finishes_every_task_and_its_cost_is_reported(scenario):
    # A 2-slot limit with data left: the users finish locally (1999 slots at the defaults).
    env = UavMecEnv(scenario, max_slots=2)
    env.reset(seed=0)
    infos = []
    for _ in range(2):
        observation, _, terminated, _, info = env.step(_action(env))
        infos.append(info)
    assert terminated and info["tail_slots"] > 2
    assert_array_equal(observation[ObservationSlices.of(5).remaining], 0.0)
    total = math.fsum(i["cost"] for i in infos) + info["tail_cost"]
    assert info["tail_cost"] > 0.0
    assert env.episode_evaluation().cost == pytest.approx(total, rel=1e-9)


def test_a_moved_step_counts_as_one_intervention(scenario):
    # 25 m from the eavesdropper's disk at its altitude, flying 10 m at it: d_min = 20 m moves
    # the step; everyone is silent, so the move is the only change.
    near = dataclasses.replace(scenario, uav_start_m=(290.0, 200.0, 100.0))
    env = UavMecEnv(near, "tdma", intervention_penalty=2.5)
    env.reset()
    info = env.step(_action(env, speed=1.0, polar=0.5, azimuth=0.75, power=0.0))[4]
    assert info["shield_moved"] and info["shield_raised"] == info["shield_silenced"] == 0
    assert info["penalty_intervention"] == 2.5


def _hover_energy_j(scenario):
    # The flight energy of one hover slot with everyone silent (no UAV computing), exactly as
    # the model adds it up: a budget of it leaves exactly 0 J after the slot.
    env = UavMecEnv(scenario, shield="none")
    env.reset()
    env.step(_action(env, speed=0.0, power=0.0))
    evaluation = env.episode_evaluation()
    assert evaluation.uav_computing_energy_j == 0.0
    return evaluation.uav_flight_energy_j


def _hover_slots(scenario, budget_j, shield, slots):
    env = UavMecEnv(dataclasses.replace(scenario, uav_energy_budget_j=budget_j), shield=shield)
    env.reset()
    return [env.step(_action(env, speed=0.0, power=0.0))[2:] for _ in range(slots)]


@pytest.mark.parametrize("shield", ["none", "safe"])
def test_the_energy_is_spent_at_exactly_zero_and_not_before(scenario, shield):
    hover = _hover_energy_j(scenario)
    # Exactly 0 J left: spent (eq. (ESN) holds with equality), the episode ends.
    [(terminated, _, info)] = _hover_slots(scenario, hover, shield, 1)
    assert terminated
    if shield == "none":
        assert info["penalty_unfinished"] > 0.0
    # 0.5 J left: not spent yet.
    [(terminated, _, _)] = _hover_slots(scenario, hover + 0.5, shield, 1)
    assert not terminated


def test_a_slot_overspending_by_half_a_joule_is_not_flown_and_reports_nothing(scenario):
    hover = _hover_energy_j(scenario)
    [(terminated, _, info)] = _hover_slots(scenario, hover - 0.5, "safe", 1)
    assert terminated and info["uav_serving"] == 0 and info["tail_slots"] > 0
    assert info["reward_offload"] == 0.0 and info["cost"] == 0.0
    assert all(info[key] is False for key in info if key.startswith("violates_"))
    # The slot after a served one with 0.5 J left: the same.
    (first, _, _), (terminated, _, info) = _hover_slots(scenario, hover + 0.5, "safe", 2)
    assert not first and terminated and info["uav_serving"] == 0
    assert info["reward_offload"] == 0.0 and info["cost"] == 0.0
    assert all(info[key] is False for key in info if key.startswith("violates_"))


# --- the third run (float32 decisions in action_of, the shielded step's flags) -----------------
def test_action_of_computes_float32_decisions_in_double_precision(scenario):
    # A float32 plan's powers and frequencies give the actions of the same values in float64:
    # action_of converts them before any arithmetic (a float32 array divided by a Python float
    # stays float32). P_max = 0.1 W and F_max = 123456789 Hz (27 significant bits) are not float32
    # numbers, so a float32 division would round some actions differently.
    odd = dataclasses.replace(scenario, max_user_cpu_hz=123456789.0)
    powers = np.linspace(0.001, odd.max_tx_power_w, 500, dtype=np.float32).reshape(100, 5)
    cpus = np.linspace(1e6, odd.max_user_cpu_hz, 500, dtype=np.float32).reshape(100, 5)
    for power_action in ("paper", "shifted"):
        env = UavMecEnv(odd, shield="none", power_action=power_action)
        env.reset()
        here = env.uav_position_m
        for power, cpu in zip(powers, cpus, strict=True):
            single = env.action_of(here, power, cpu)
            assert_array_equal(single, env.action_of(here, power.astype(float), cpu.astype(float)))


def _pass_through(scenario, positions, position_m, remaining_bits, next_position_m, tx_power_w,
                  cpu_hz, *, scheme):  # fmt: skip
    """A stand-in safety layer that changes nothing."""
    unchanged = np.zeros(len(tx_power_w), dtype=bool)
    return ShieldedDecision(np.asarray(next_position_m, dtype=float),
                            np.asarray(tx_power_w, dtype=float), np.asarray(cpu_hz, dtype=float),
                            unchanged, unchanged, False)  # fmt: skip


def test_the_shielded_step_flags_what_the_model_finds_in_the_slot_played(scenario, monkeypatch):
    # The flags are the model's checks of the slot played, not the layer's promise (the property
    # test of tests/test_env_shield.py reads them to check the layer): with a stand-in layer that
    # lets everything through, 2.5 m towards the disk from 21 m breaks d_min = 20 m, and the
    # shielded step flags the slot exactly as the unshielded one does.
    monkeypatch.setattr("drl.env.shield_decision", _pass_through)
    edge_x = scenario.eve_centre[0] - scenario.eve_radius_m - 21.0
    near = dataclasses.replace(scenario, uav_start_m=(edge_x, scenario.eve_centre[1], 100.0))
    flags = []
    for shield in ("safe", "none"):
        env = UavMecEnv(near, shield=shield)
        env.reset()
        info = env.step(_action(env, speed=0.25, polar=0.5, azimuth=0.0, power=0.0))[4]
        flags.append({key: value for key, value in info.items() if key.startswith("violates_")})
    shielded, unshielded = flags
    assert shielded == unshielded and shielded["violates_collision"]
