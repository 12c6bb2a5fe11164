"""Invariants of the learning and study logic, each a test that a plausible bug breaks.

The shaping term uses the agent's own discount, a time limit is never stored as a termination,
a study cell runs on the scenario its name says, a slot's rates are those at its start
position, and the safety layer's secrecy test holds exactly at R^sec_min with the model's
tolerance.
"""

import dataclasses

import numpy as np
import pytest
import torch
from numpy.testing import assert_array_equal

from drl.buffer import ReplayBatch
from drl.ddpg import DDPGAgent, DDPGConfig
from drl.env import POSITION_EXPANSION, UavMecEnv
from drl.runs import CHECKPOINT_FILE, environment_of, train
from model.scenario import Scenario, random_users, with_random_users
from model.transition import (
    FEASIBILITY_RTOL,
    gains_to_uav,
    initial_state,
    positions_of,
    secrecy_shortfall_bps,
    slot_rates,
)
from solvers.safety import local_tail_cost, secure_powers
from studies.grid import Cell

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _uniform_actions(env, seed):
    rng = np.random.default_rng(seed)
    while True:
        yield rng.uniform(size=env.action_space.shape).astype(np.float32)


# --- reward shaping: gamma Phi(s') - Phi(s) with the agent's gamma -----------------------------
@pytest.mark.parametrize("gamma", [0.9, 0.5])
def test_the_training_environment_shapes_with_the_agents_own_discount(scenario, gamma):
    config = DDPGConfig(gamma=gamma)
    assert config.reward_shaping  # on with the layer by default
    assert environment_of(config, scenario, "noma").config.shaping_discount == gamma
    off = dataclasses.replace(config, reward_shaping=False)
    assert environment_of(off, scenario, "noma").config.shaping_discount is None
    unshielded = DDPGConfig(gamma=gamma, shield="none")
    assert environment_of(unshielded, scenario, "noma").config.shaping_discount is None


def test_each_shaping_term_is_gamma_phi_next_minus_phi(small):
    # Phi(s) = -(the cost of finishing locally from s), 0 once the episode has terminated. A
    # discount of 0.5 tells gamma Phi(s') - Phi(s) from Phi(s') - Phi(s), from
    # Phi(s') - gamma Phi(s), and from a shaping that ignores the end of the episode.
    gamma = 0.5
    plain = UavMecEnv(small, "noma", max_slots=60)
    shaped = UavMecEnv(small, "noma", max_slots=60, shaping_discount=gamma)
    plain.reset(seed=0)
    shaped.reset(seed=0)
    terms = []
    for action in _uniform_actions(shaped, 3):
        before = shaped._state.remaining_bits.copy()
        _, reward_plain, *_ = plain.step(action)
        _, reward, terminated, truncated, info = shaped.step(action)
        phi = -float(local_tail_cost(small, before))
        phi_next = (
            0.0 if terminated else -float(local_tail_cost(small, shaped._state.remaining_bits))
        )
        assert info["shaping"] == pytest.approx(gamma * phi_next - phi, rel=1e-12, abs=1e-12)
        # The shaping is all that differs from the unshaped environment's reward.
        assert reward - reward_plain == pytest.approx(info["shaping"], rel=1e-9, abs=1e-12)
        terms.append((phi, phi_next))
        if terminated or truncated:
            break
    assert terminated and len(terms) > 2
    assert any(phi_next != 0.0 for _, phi_next in terms)  # gamma mattered on the way
    assert terms[-1][1] == 0.0 and terms[-1][0] < 0.0  # the last term credits Phi(end) = 0


# --- time limit: truncated, never terminated -----------------------------------------------
def test_the_unshielded_time_limit_truncates_and_never_terminates(scenario):
    env = UavMecEnv(scenario, max_slots=5, shield="none")
    env.reset(seed=1)
    flags = [env.step(a)[2:4] for a, _ in zip(_uniform_actions(env, 0), range(5), strict=False)]
    assert flags == [(False, False)] * 4 + [(False, True)]


@pytest.mark.parametrize("shield", ["none", "safe"])
def test_an_episode_that_ends_in_its_last_allowed_slot_is_terminated_not_truncated(
    scenario, shield
):
    # Tasks of 1e4 bit are finished by local computing at F_max in the first slot.
    env = UavMecEnv(dataclasses.replace(scenario, task_bits=1e4), max_slots=1, shield=shield)
    env.reset()
    slices = env.action_slices
    action = np.zeros(slices.size, dtype=np.float32)
    action[slices.cpu] = 1.0
    assert env.step(action)[2:4] == (True, False)


@pytest.mark.parametrize("max_slots", [1, 7])
def test_the_shielded_episode_always_terminates_within_the_time_limit(scenario, max_slots):
    env = UavMecEnv(scenario, max_slots=max_slots)
    env.reset(seed=1)
    steps = 0
    for action in _uniform_actions(env, 4):
        _, _, terminated, truncated, info = env.step(action)
        steps += 1
        assert not truncated
        if terminated:
            break
    assert steps == max_slots and info["tail_slots"] > 0  # ends with the local tail


def _stored_terminations(out_dir):
    saved = torch.load(out_dir / CHECKPOINT_FILE, weights_only=True)
    return saved["replay_buffer"]["terminated"][:, 0].tolist(), saved["steps"]


def test_a_truncated_episode_is_stored_as_not_terminated(small, tmp_path):
    config = DDPGConfig(
        episodes=2, max_slots=4, shield="none", learning_starts=8, batch_size=4, seed=3
    )
    train(small, "noma", config, tmp_path / "run", progress=False)
    terminated, steps = _stored_terminations(tmp_path / "run")
    assert steps == 8 and terminated == [0.0] * 8  # both episodes hit the time limit


def test_a_terminated_episode_is_stored_as_terminated(small, tmp_path):
    # Tasks of 1e4 bit are finished by local computing at F_max in the first slot.
    done_at_once = dataclasses.replace(small, task_bits=1e4)
    config = DDPGConfig(episodes=3, max_slots=4, shield="none", learning_starts=2, batch_size=2)
    train(done_at_once, "noma", config, tmp_path / "run", progress=False)
    terminated, steps = _stored_terminations(tmp_path / "run")
    assert steps == 3 and terminated == [1.0] * 3


def _batch(terminated: float):
    torch.manual_seed(0)
    observations = torch.rand(6, 17)
    return ReplayBatch(
        observations=observations,
        actions=torch.rand(6, 7),
        rewards=torch.linspace(-1.0, 1.0, 6)[:, None],
        next_observations=torch.rand(6, 17),
        terminated=torch.full((6, 1), terminated),
    )


@pytest.mark.parametrize("terminated", [0.0, 1.0])
def test_the_critic_bootstraps_only_from_a_state_that_is_not_terminal(terminated):
    torch.manual_seed(1)
    agent = DDPGAgent(17, 7, DDPGConfig(gamma=0.7, hidden_sizes=(8, 8)))
    batch = _batch(terminated)
    with torch.no_grad():
        value = agent.critic(batch.observations, batch.actions)
        next_value = agent.critic_target(
            batch.next_observations, agent.actor_target(batch.next_observations)
        )
    target = batch.rewards + (0.7 * next_value if terminated == 0.0 else 0.0)
    critic_loss, _ = agent.update(batch)
    expected = torch.mean((value - target) ** 2)
    torch.testing.assert_close(critic_loss, expected, rtol=1e-5, atol=1e-7)
    assert not torch.allclose(next_value, torch.zeros_like(next_value))  # bootstrapping matters


# --- study cells: the scenario is the one the name says ------------------------------------
@pytest.mark.parametrize("seed", [0, 3, 41])
def test_a_random_cell_runs_on_the_layout_of_its_seed(scenario, seed):
    built = Cell("sca", "noma", f"random-{seed}").scenario(scenario)
    expected = random_users(scenario, np.random.default_rng(seed))
    assert_array_equal(built.users_xy, expected)
    assert built == with_random_users(scenario, seed)


def test_the_layout_depends_on_the_layout_name_only(scenario):
    # Neither the method, the scheme nor the method's seed moves the users: paired comparisons
    # on a layout compare methods on the same users.
    cells = [
        Cell("sca", "noma", "random-5", 0),
        Cell("ddpg", "tdma", "random-5", 3),
        Cell("local", "none", "random-5", 9),
    ]
    scenarios = [cell.scenario(scenario) for cell in cells]
    assert all(s == scenarios[0] for s in scenarios)
    assert scenarios[0] == Cell("sca", "noma", "random-5").scenario(scenario)  # and again


def test_different_random_layouts_differ(scenario):
    layouts = [Cell("m", "noma", f"random-{seed}").scenario(scenario) for seed in range(8)]
    for i, first in enumerate(layouts):
        area = np.asarray(scenario.area_m)
        assert ((first.users_xy >= 0.0) & (first.users_xy <= area)).all()
        assert (np.hypot(*(first.users_xy - scenario.eve_centre).T) > scenario.eve_radius_m).all()
        for second in layouts[i + 1 :]:
            assert not np.any(first.users_xy == second.users_xy)


def test_the_paper_cell_runs_on_the_papers_scenario(scenario):
    for cell in (Cell("sca", "noma"), Cell("ddpg", "tdma", "paper", 4)):
        assert cell.scenario(scenario) is scenario
    assert_array_equal(Cell("m", "noma").scenario(scenario).users_xy, Scenario().users_xy)
    changed = Cell("m", "noma", "paper", 0, (("task_bits", 5e7),)).scenario(scenario)
    assert changed == dataclasses.replace(scenario, task_bits=5e7)
    assert_array_equal(changed.users_xy, scenario.users_xy)


# --- a slot's rates are taken at its start position q_S(n) ---------------------------------
@pytest.mark.parametrize("shield", ["none", "safe"])
def test_the_observed_secrecy_rates_are_those_at_the_slots_start(scenario, shield):
    # Full speed away from the start: the rates at q_S(n+1) differ from those at q_S(n) by far
    # more than the observation's float32 rounding.
    secure = dataclasses.replace(scenario, min_secrecy_rate_bps=0.0)
    env = UavMecEnv(secure, shield=shield)
    env.reset()
    start = env._state.position_m.copy()
    slices = env.action_slices
    action = np.full(slices.size, 0.9, dtype=np.float32)
    action[slices.motion] = 1.0, 0.5, 0.0  # V_max along +x, level
    observation, *_ = env.step(action)
    end = env.export_plan().positions_m[1]
    assert np.linalg.norm(end - start) > 0.9 * scenario.max_speed_mps * scenario.slot_s
    power = env.export_plan().tx_power_w[0]
    assert (power > 0.0).all()

    def observed(position):
        rates = slot_rates(
            secure, positions_of(secure), gains_to_uav(secure, positions_of(secure), position),
            power, scheme="noma",
        )  # fmt: skip
        return np.clip(rates.secrecy_bps / env._secrecy_scale, 0.0, 1.0)

    seen = observation[env.observation_slices.secrecy]
    np.testing.assert_allclose(seen, observed(start), rtol=1e-6)
    assert np.abs(observed(end) - observed(start)).max() > 1e-3


# --- the safety layer's secrecy test at R^sec_min ------------------------------------------
def _lone_transmitter(scenario, user, power_w):
    """The rates of `user` alone at `power_w` at the start position, and the layer's inputs."""
    positions = positions_of(scenario)
    gain = gains_to_uav(scenario, positions, initial_state(scenario).position_m)
    power = np.zeros(scenario.num_users)
    power[user] = power_w
    rates = slot_rates(scenario, positions, gain, power, scheme="noma")
    return positions, gain, power, float(rates.secrecy_bps[user])


@pytest.mark.parametrize("scheme", ["noma", "tdma"])
def test_a_transmission_at_or_within_tolerance_of_the_floor_is_left_alone(scenario, scheme):
    user, power_w = 2, 0.3 * scenario.max_tx_power_w
    positions, gain, power, _ = _lone_transmitter(scenario, user, power_w)
    rate = float(slot_rates(scenario, positions, gain, power, scheme=scheme).secrecy_bps[user])
    assert rate > 0.0
    # At the floor, a hair above it, and below it by less than the model's tolerance.
    for floor in (rate, rate * (1.0 - 1e-12), rate * (1.0 + 0.5 * FEASIBILITY_RTOL)):
        at_floor = dataclasses.replace(scenario, min_secrecy_rate_bps=floor)
        assert secrecy_shortfall_bps(np.array([rate]), at_floor)[0] == 0.0
        kept, rates = secure_powers(at_floor, positions, gain, power, scheme=scheme)
        assert_array_equal(kept, power)
        assert rates.secrecy_bps[user] == rate


@pytest.mark.parametrize("scheme", ["noma", "tdma"])
def test_a_transmission_below_the_floor_beyond_tolerance_is_raised_to_it(scenario, scheme):
    user, power_w = 2, 0.3 * scenario.max_tx_power_w
    positions, gain, power, _ = _lone_transmitter(scenario, user, power_w)
    rate = float(slot_rates(scenario, positions, gain, power, scheme=scheme).secrecy_bps[user])
    floor = rate * (1.0 + 4.0 * FEASIBILITY_RTOL)
    above = dataclasses.replace(scenario, min_secrecy_rate_bps=floor)
    assert secrecy_shortfall_bps(np.array([rate]), above)[0] > 0.0
    raised, rates = secure_powers(above, positions, gain, power, scheme=scheme)
    assert raised[user] > power[user] and raised[user] <= scenario.max_tx_power_w
    assert secrecy_shortfall_bps(rates.secrecy_bps[user : user + 1], above)[0] == 0.0
    # The least secure power, not more: just below it the transmission is short again.
    lower = power.copy()
    lower[user] = raised[user] * (1.0 - 1e-6)
    short = slot_rates(above, positions, gain, lower, scheme=scheme).secrecy_bps[user]
    assert secrecy_shortfall_bps(np.array([short]), above)[0] > 0.0
    assert_array_equal(np.delete(raised, user), np.delete(power, user))  # nobody else moved


# --- reset, episode length and seeds -------------------------------------------------------
def test_a_reset_after_an_episode_starts_the_mission_afresh(scenario):
    env = UavMecEnv(scenario, max_slots=6)
    first, _ = env.reset(seed=2)
    for action, _ in zip(_uniform_actions(env, 1), range(6), strict=False):
        if env.step(action)[2]:
            break
    again, _ = env.reset()
    assert_array_equal(again, first)
    start = initial_state(scenario).position_m / np.array(
        [*scenario.area_m, scenario.max_altitude_m]
    )
    np.testing.assert_allclose(
        first[env.observation_slices.position], start[list(POSITION_EXPANSION)], rtol=1e-7
    )
    assert (first[env.observation_slices.energy] == 1.0).all()
    assert (first[env.observation_slices.secrecy] == 0.0).all()
    assert (first[env.observation_slices.remaining] == 1.0).all()
    with pytest.raises(RuntimeError, match="nothing to export"):
        env.export_plan()  # the last episode's slots are gone


def test_the_exported_plan_has_one_slot_per_step_plus_the_tail(scenario):
    env = UavMecEnv(scenario, max_slots=9)
    env.reset(seed=0)
    steps = tail = 0
    for action in _uniform_actions(env, 8):
        _, _, terminated, _, info = env.step(action)
        steps += 1
        tail += info["tail_slots"]
        if terminated:
            break
    plan = env.export_plan()
    served = int(plan.uav_serving.sum())
    assert plan.tx_power_w.shape[0] == served + tail and served <= steps
    assert plan.positions_m.shape[0] == plan.tx_power_w.shape[0] + 1
