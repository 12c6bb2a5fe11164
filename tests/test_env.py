import dataclasses
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gymnasium_check_env
from numpy.testing import assert_allclose, assert_array_equal

import drl
from drl.env import (
    DEFAULT_MAX_SLOTS,
    ENERGY_EXPANSION,
    ENV_ID,
    POSITION_EXPANSION,
    SILENCE_THRESHOLD,
    ActionSlices,
    ObservationSlices,
    UavMecEnv,
    action_size,
    observation_size,
    peak_secrecy_rate_bps,
)
from model.evaluate import VIOLATION_KINDS, evaluate, violation_amount
from model.geometry import distance_to_disk_m, spherical_step_m


def action(env, speed=0.5, polar=0.5, azimuth=0.5, power=0.5, cpu=0.5):
    """An action of the environment's size with one value per kind of decision."""
    slices = env.action_slices
    a = np.empty(slices.size, dtype=np.float32)
    a[slices.motion] = speed, polar, azimuth
    a[slices.power] = power
    a[slices.cpu] = cpu
    return a


def play(env, actions, **reset):
    """Reset, then step through `actions` (or random ones) until the episode ends."""
    env.reset(**reset)
    infos = []
    for a in actions:
        _, _, terminated, truncated, info = env.step(a)
        infos.append(info)
        if terminated or truncated:
            break
    return infos


# --- registration and the checkers ----------------------------------------------------------
def test_importing_drl_registers_the_environment():
    assert "uavmec" in drl.ENV_ID
    env = gym.make(ENV_ID, scheme="tdma")
    assert isinstance(env.unwrapped, UavMecEnv) and env.unwrapped.scheme == "tdma"


@pytest.mark.parametrize(
    "kwargs", [{}, {"scheme": "tdma"}, {"random_layout": True}, {"max_slots": 3}]
)
def test_gymnasium_env_checker_passes(kwargs):
    gymnasium_check_env(gym.make(ENV_ID, **kwargs).unwrapped)


@pytest.mark.parametrize("scheme", ["noma", "tdma"])
def test_stable_baselines3_env_checker_passes(scheme):
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # The paper's actions live in [0, 1] (a sigmoid); SB3 only recommends [-1, 1].
        warnings.filterwarnings("ignore", message="We recommend you to use a symmetric")
        check_env(UavMecEnv(scheme=scheme), warn=True)


# --- spaces and the observation -------------------------------------------------------------
@pytest.mark.parametrize("k", [1, 3, 5])
def test_sizes_are_the_papers(k):
    assert observation_size(k) == 2 * k + 13  # the actor's input
    assert observation_size(k) + action_size(k) == 4 * k + 16  # the critic's input
    assert action_size(k) == 3 + 2 * k


@pytest.mark.parametrize("k", [1, 3, 5])
def test_slices_tile_the_observation_and_the_action(k):
    observation, action_ = ObservationSlices.of(k), ActionSlices.of(k)
    parts = [observation.position, observation.energy, observation.secrecy, observation.remaining]
    assert [len(range(observation.size)[part]) for part in parts] == [
        len(POSITION_EXPANSION),
        ENERGY_EXPANSION,
        k,
        k,
    ]
    moves = [action_.motion, action_.power, action_.cpu]
    assert [len(range(action_.size)[part]) for part in moves] == [3, k, k]
    for whole, slices in ((observation, parts), (action_, moves)):  # back to back, in order
        assert [part.start for part in slices[1:]] == [part.stop for part in slices[:-1]]
        assert slices[0].start == 0 and slices[-1].stop == whole.size
    assert ObservationSlices.num_users(observation.size) == k
    with pytest.raises(ValueError, match="no number of users"):
        ObservationSlices.num_users(observation.size + 1)


def test_spaces_are_float32_unit_boxes(scenario):
    env = UavMecEnv(scenario)
    for space, size in ((env.observation_space, 23), (env.action_space, 13)):
        assert space.shape == (size,) and space.dtype == np.float32
        assert_array_equal(space.low, 0.0)
        assert_array_equal(space.high, 1.0)


def test_reset_observation_is_the_normalised_expanded_state(scenario):
    env = UavMecEnv(scenario)
    observation, info = env.reset(seed=0)
    x, y, z = scenario.uav_start / [500.0, 500.0, 150.0]
    expected = [x, y, z, x, y, z, x, y, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1]
    assert_allclose(observation, expected, rtol=1e-7)
    assert observation.dtype == np.float32 and info == {}


def test_observation_after_a_step(scenario):
    env = UavMecEnv(scenario)
    env.reset()
    observation, *_ = env.step(action(env, power=1.0, cpu=1.0))
    evaluation = env.episode_evaluation()
    flows = evaluation.trace.flows
    left = evaluation.trace.uav_energy_left_j[1] / scenario.uav_energy_budget_j
    slices = env.observation_slices
    assert (slices.energy, slices.secrecy, slices.remaining) == (
        slice(8, 13),
        slice(13, 18),
        slice(18, 23),
    )
    assert_allclose(observation[slices.energy], left, rtol=1e-6)
    rate_max = peak_secrecy_rate_bps(scenario, "noma")
    assert_allclose(observation[slices.secrecy], flows.secrecy_rate_bps[0] / rate_max, rtol=1e-6)
    remaining = evaluation.trace.remaining_bits[1] / scenario.task_bits
    assert_allclose(observation[slices.remaining], remaining, rtol=1e-6)
    assert np.all(flows.secrecy_rate_bps[0] <= rate_max)


def test_peak_secrecy_rate_of_tdma_is_the_time_share_of_nomas(scenario):
    noma, tdma = (peak_secrecy_rate_bps(scenario, scheme) for scheme in ("noma", "tdma"))
    assert tdma == pytest.approx(noma / scenario.num_users)
    # 1 MHz, 0.1 W straight below at 100 m: about 13 Mbit/s
    assert 12e6 < noma < 15e6


# --- the action -----------------------------------------------------------------------------
def test_action_is_scaled_as_the_paper(scenario):
    env = UavMecEnv(scenario, shield="none")
    env.reset()
    a = action(env, speed=0.25, polar=0.5, azimuth=0.125, power=0.3, cpu=0.8)
    env.step(a)
    plan = env.export_plan()
    expected = spherical_step_m(scenario.uav_start, 5.0, math.pi / 2, math.pi / 4, 0.5)
    assert_allclose(plan.positions_m[1], expected)
    assert_allclose(plan.tx_power_w[0], 0.3 * scenario.max_tx_power_w)
    assert_allclose(plan.cpu_hz[0], 0.8 * scenario.max_user_cpu_hz)


def test_a_small_power_action_is_silence(scenario):
    env = UavMecEnv(scenario, shield="none")
    env.reset()
    powers = np.array([0.0, 0.5 * SILENCE_THRESHOLD, SILENCE_THRESHOLD, 0.6, 1.0])
    env.step(action(env, power=powers))
    plan = env.export_plan()
    assert_array_equal(plan.tx_power_w[0, :2], 0.0)
    assert_allclose(plan.tx_power_w[0, 2:], powers[2:] * scenario.max_tx_power_w)
    transmitting = env.episode_evaluation().trace.flows.transmitting[0]
    assert_array_equal(transmitting, [False, False, True, True, True])


def test_an_action_outside_the_box_is_clipped(scenario):
    env = UavMecEnv(scenario)
    env.reset()
    env.step(action(env, speed=3.0, azimuth=0.0, power=-1.0, cpu=2.0))
    plan = env.export_plan()
    assert np.linalg.norm(plan.positions_m[1] - plan.positions_m[0]) == pytest.approx(10.0)
    assert_array_equal(plan.tx_power_w[0], 0.0)
    assert_array_equal(plan.cpu_hz[0], scenario.max_user_cpu_hz)


def test_altitude_and_area_are_kept_by_projection_and_counted(scenario):
    env = UavMecEnv(scenario)
    # Straight up at full speed: 10 m a slot from 100 m reaches Z_max = 150 m in 5 slots.
    infos = play(env, [action(env, speed=1.0, polar=0.0)] * 8)
    plan = env.export_plan()
    assert_allclose(plan.positions_m[5:, 2], 150.0)
    assert [info["clipped_altitude"] for info in infos] == [False] * 5 + [True] * 3
    # Straight west from x = 0 (azimuth pi): the area's edge holds the UAV.
    infos = play(env, [action(env, speed=1.0, polar=0.5, azimuth=0.5)] * 3)
    assert_allclose(env.export_plan().positions_m[:, 0], 0.0, atol=1e-12)
    assert all(info["clipped_area"] and not info["clipped_altitude"] for info in infos)
    # Straight down: Z_min holds it, and evaluate finds no altitude or speed violation.
    play(env, [action(env, speed=1.0, polar=1.0)] * 3)
    result = evaluate(scenario, env.export_plan())
    assert_allclose(env.export_plan().positions_m[:, 2], 100.0)
    assert result.violations["altitude"].slots == 0 and result.violations["speed"].slots == 0


# --- the reward -----------------------------------------------------------------------------
def breakable_scenario(scenario):
    """A start 21 m from the disk, a 6 GHz server and a 2 kJ budget: an unshielded episode can
    break d_min, the server's CPU and the energy budget (each in some slots only)."""
    edge_x = scenario.eve_centre[0] - scenario.eve_radius_m - 21.0
    return dataclasses.replace(
        scenario,
        uav_start_m=(edge_x, scenario.eve_centre[1], 100.0),
        max_uav_cpu_hz=6e9,
        uav_energy_budget_j=2000.0,
    )


def test_reward_is_the_papers_reward_of_what_evaluate_says_happened(scenario):
    """r(n) = r_off(n) + r_p(n) - U_c(n), rebuilt from `evaluate` of the exported plan (not from
    the environment's own info) with Table IV's kappa_f = 2.5e-7, kappa_ac = 1, kappa_rc = 10,
    zeta = 1e-7. The start 21 m from the disk, a 6 GHz server and a 2 kJ budget make every term
    nonzero in some slot: a collision, the server's CPU exceeded, and the energy spent with data
    left (kappa_er at the last slot)."""
    breakable = breakable_scenario(scenario)
    env = UavMecEnv(breakable, scheme="tdma", shield="none")
    env.reset(seed=5)
    rng = np.random.default_rng(5)
    rewards = [env.step(action(env, speed=0.25, polar=0.5, azimuth=0.0, power=1.0))[1]]
    terminated = truncated = False
    while not (terminated or truncated):
        _, reward, terminated, truncated, _ = env.step(rng.uniform(size=13).astype(np.float32))
        rewards.append(reward)
    assert terminated and not truncated
    trace = evaluate(breakable, env.export_plan(), "tdma").trace
    flows, violations = trace.flows, trace.flows.violations
    assert trace.uav_energy_left_j[-1] <= 0.0 and trace.remaining_bits[-1].sum() > 0.0

    offload = 2.5e-7 * flows.offloaded_bits.sum(axis=1)  # delta_t R^sec_k of the credited users

    def broken(kind):  # lambda_ac(n), lambda_rc(n): the slot breaks the constraint
        amount = violation_amount(kind, violations, trace.uav_energy_overrun_j)
        return amount.reshape(len(rewards), -1).max(axis=1) > 0.0

    collided, over_cpu = broken("collision"), broken("uav_cpu")
    unfinished = np.zeros(len(rewards))
    unfinished[-1] = 1e-7 * trace.remaining_bits[-1].sum()
    expected = offload - 1.0 * collided - 10.0 * over_cpu - unfinished - flows.cost
    assert collided.any() and over_cpu.any() and not over_cpu.all() and offload.any()
    assert_allclose(rewards, expected, rtol=1e-12, atol=1e-12)


# Kinds the environment's action scaling rules out: the action is clipped to the unit box and
# scaled to at most V_max, P_max and F_max (never below 0), and the end of each step is projected
# onto the altitude band and the area (a projection onto a convex set holding the start cannot
# lengthen the step), so speed, altitude, power and frequency hold in every slot.
UNBREAKABLE_KINDS = ("speed", "altitude", "power", "frequency")


def test_info_flags_every_kind_of_violation_as_evaluate_counts_it(scenario):
    """Unshielded, from a start 21 m from the disk, with a server of 6 GHz and 2 kJ: the first
    step breaks d_min, random actions break secrecy and the server's CPU in some slots but not
    all, and the last slot overruns the energy budget."""
    breakable = breakable_scenario(scenario)
    env = UavMecEnv(breakable, scheme="tdma", shield="none")
    env.reset(seed=5)
    rng = np.random.default_rng(5)
    scripted = [
        action(env, speed=0.25, polar=0.5, azimuth=0.0, power=0.0),  # 2.5 m towards the disk
        action(env, speed=1.0, polar=0.5, azimuth=0.5, power=1.0),  # away, every user at P_max
    ]
    infos = []
    for step in range(60):
        a = scripted[step] if step < len(scripted) else rng.uniform(size=13).astype(np.float32)
        *_, terminated, truncated, info = env.step(a)
        infos.append(info)
        if terminated or truncated:
            break
    assert terminated and not truncated
    trace = env.episode_evaluation().trace
    for kind in VIOLATION_KINDS:
        amount = violation_amount(kind, trace.flows.violations, trace.uav_energy_overrun_j)
        per_slot = amount.reshape(len(infos), -1).max(axis=1) > 0.0
        flags = [info[f"violates_{kind}"] for info in infos]
        assert flags == per_slot.tolist(), kind
        if kind in UNBREAKABLE_KINDS:
            assert not any(flags), kind
        else:  # broken in some slot and kept in another: neither list is all one value
            assert 0 < sum(flags) < len(flags), (kind, flags)
    assert infos[0]["violates_collision"] and infos[-1]["violates_uav_energy"]


def test_collision_costs_kappa_ac(scenario):
    # A start 21 m from the disk; 2.5 m towards it breaks d_min = 20 m.
    edge_x = scenario.eve_centre[0] - scenario.eve_radius_m - 21.0
    near = dataclasses.replace(scenario, uav_start_m=(edge_x, scenario.eve_centre[1], 100.0))
    env = UavMecEnv(near, shield="none")
    env.reset()
    _, _, _, _, info = env.step(action(env, speed=0.25, polar=0.5, azimuth=0.0, power=0.0))
    end = env.export_plan().positions_m[1]
    assert distance_to_disk_m(end, near.eve_centre, near.eve_radius_m, 100.0) < 20.0
    assert info["violates_collision"] and info["penalty_collision"] == 1.0


def test_exceeding_the_uav_cpu_costs_kappa_rc(scenario):
    weak_server = dataclasses.replace(scenario, max_uav_cpu_hz=1e6)
    env = UavMecEnv(weak_server, shield="none")
    env.reset()
    _, _, _, _, info = env.step(action(env, power=1.0))
    assert info["violates_uav_cpu"] and info["penalty_uav_cpu"] == 10.0


# --- episode end ----------------------------------------------------------------------------
def test_terminates_when_all_data_is_done(scenario):
    small = dataclasses.replace(scenario, task_bits=1e4)  # local computing at F_max: 5e4 bit
    env = UavMecEnv(small, shield="none")
    env.reset()
    _, _, terminated, truncated, info = env.step(action(env, power=0.0, cpu=1.0))
    assert terminated and not truncated and info["penalty_unfinished"] == 0.0
    assert env.episode_evaluation().unfinished_bits == 0.0


def test_terminates_when_the_energy_is_spent_with_the_unfinished_penalty(scenario):
    short = dataclasses.replace(scenario, uav_energy_budget_j=300.0)  # ~3.5 slots of hover
    env = UavMecEnv(short, shield="none")
    infos = play(env, [action(env, speed=0.0, power=0.0, cpu=1.0)] * 10)
    assert len(infos) == 4
    result = env.episode_evaluation()
    assert infos[-1]["penalty_unfinished"] == pytest.approx(1e-7 * result.unfinished_bits)
    assert all(info["penalty_unfinished"] == 0.0 for info in infos[:-1])
    assert infos[-1]["violates_uav_energy"] and result.violations["uav_energy"].slots == 1


def test_truncates_at_the_time_limit(scenario):
    env = UavMecEnv(scenario, max_slots=3, shield="none")
    env.reset()
    ends = [env.step(action(env))[2:4] for _ in range(3)]
    assert ends == [(False, False), (False, False), (False, True)]
    assert DEFAULT_MAX_SLOTS == 400


def test_step_before_reset_and_bad_settings_are_rejected(scenario):
    with pytest.raises(RuntimeError, match="reset"):
        UavMecEnv(scenario).step(np.zeros(13, dtype=np.float32))
    with pytest.raises(ValueError, match="scheme"):
        UavMecEnv(scenario, "fdma")
    with pytest.raises(ValueError, match="max_slots"):
        UavMecEnv(scenario, max_slots=0)
    with pytest.raises(ValueError, match="render"):
        UavMecEnv(scenario, render_mode="human")
    with pytest.raises(RuntimeError, match="nothing to export"):
        env = UavMecEnv(scenario)
        env.reset()
        env.export_plan()


# --- layouts --------------------------------------------------------------------------------
def test_random_layouts_are_seeded_and_new_every_episode(scenario):
    first, second = UavMecEnv(scenario, random_layout=True), UavMecEnv(scenario, random_layout=True)
    first.reset(seed=7)
    second.reset(seed=7)
    layout_a = first.episode_scenario.users_xy
    assert_array_equal(layout_a, second.episode_scenario.users_xy)
    first.reset()
    assert not np.array_equal(layout_a, first.episode_scenario.users_xy)
    distance = np.hypot(*(first.episode_scenario.users_xy - scenario.eve_centre).T)
    assert np.all(distance > scenario.eve_radius_m)
    assert first.scenario == scenario  # the base scenario stays as given


def test_a_layout_can_be_given_for_an_episode(scenario):
    env = UavMecEnv(scenario)
    users = np.array([[10.0, 10.0], [20.0, 30.0], [400.0, 50.0], [60.0, 490.0], [250.0, 250.0]])
    env.reset(options={"users_xy_m": users})
    assert_array_equal(env.episode_scenario.users_xy, users)
    env.reset()
    assert_array_equal(env.episode_scenario.users_xy, scenario.users_xy)


# --- export: evaluate reproduces the episode ------------------------------------------------
@pytest.mark.parametrize("shield", ["none", "safe"])
@pytest.mark.parametrize(
    ("scheme", "random_layout", "task_bits"),
    [("noma", False, 3e6), ("tdma", False, 3e6), ("noma", True, 5e6), ("noma", False, 1e8)],
)
def test_export_then_evaluate_equals_the_episodes_figures(
    scenario, scheme, random_layout, task_bits, shield
):
    # Small tasks make users finish at different slots; unshielded, random actions break
    # constraints; shielded, the local tail of 1e8-bit tasks is part of the plan.
    system = dataclasses.replace(scenario, task_bits=task_bits)
    env = UavMecEnv(system, scheme, random_layout=random_layout, max_slots=150, shield=shield)
    env.action_space.seed(11)
    play(env, (env.action_space.sample() for _ in range(150)), seed=5)
    episode = env.episode_evaluation()
    judged = evaluate(env.episode_scenario, env.export_plan(), scheme)
    assert judged.cost == episode.cost
    assert judged.energy_j == episode.energy_j
    assert judged.delay_s == episode.delay_s
    assert judged.unfinished_bits == episode.unfinished_bits
    assert judged.uav_energy_j == episode.uav_energy_j
    assert judged.num_slots == episode.num_slots
    for kind in VIOLATION_KINDS:
        assert judged.violations[kind] == episode.violations[kind], kind
    broken = sum(report.slots for report in episode.violations.values())
    assert broken > 0 if shield == "none" else broken == 0 and judged.feasible


def test_the_episodes_cost_is_the_sum_of_the_slot_costs(scenario):
    env = UavMecEnv(scenario)
    infos = play(env, [action(env)] * 30)
    assert env.episode_evaluation().cost == pytest.approx(math.fsum(i["cost"] for i in infos))
