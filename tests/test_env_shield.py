"""The shielded environment: every plan it exports is feasible; unshielded it is the paper's."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drl.env import UavMecEnv
from model.evaluate import evaluate
from model.scenario import Scenario, with_random_users
from solvers.baselines import local_plan

TRACE = Path(__file__).parent / "data" / "unshielded_trace.npz"


def _play(env, rng, steps=10_000):
    infos = []
    for _ in range(steps):
        action = rng.uniform(size=env.action_space.shape).astype(np.float32)
        _, _, terminated, truncated, info = env.step(action)
        infos.append(info)
        if terminated or truncated:
            return infos, terminated
    raise AssertionError("the episode did not end")


@settings(max_examples=12)
@given(
    layout_seed=st.integers(0, 10_000),
    scheme=st.sampled_from(["noma", "tdma"]),
    action_seed=st.integers(0, 2**32 - 1),
    max_slots=st.sampled_from([40, 400]),
)
def test_a_random_policy_exports_a_feasible_plan(layout_seed, scheme, action_seed, max_slots):
    scenario = with_random_users(Scenario(), layout_seed)
    env = UavMecEnv(scenario, scheme, max_slots=max_slots)
    env.reset(seed=layout_seed)
    infos, terminated = _play(env, np.random.default_rng(action_seed))
    assert terminated  # a shielded episode ends by finishing, never by a time limit
    # Every slot played breaks no constraint ...
    for info in infos:
        assert not any(value for key, value in info.items() if key.startswith("violates_"))
    # ... and the exported plan, local tail included, is feasible under `evaluate` and is
    # judged exactly as the episode reported it.
    plan = env.export_plan()
    judged = evaluate(env.episode_scenario, plan, scheme)
    assert judged.feasible, {k: r.slots for k, r in judged.violations.items() if r.slots}
    assert judged.unfinished_bits == 0.0
    episode = env.episode_evaluation()
    assert judged.cost == episode.cost and judged.num_slots == episode.num_slots
    assert np.array_equal(judged.user_delay_s, episode.user_delay_s)
    tail = infos[-1]["tail_slots"]
    assert plan.uav_serving.sum() == plan.num_slots - tail
    if max_slots == 40:
        assert tail > 0  # 40 slots never finish every task: the tail is what finishes them


def test_the_return_charges_the_whole_cost_of_the_plan(scenario):
    # Reward = offload reward - U_c per played slot - the tail's cost at the end, so the
    # return plus the cost of the exported plan is exactly the offload reward earned.
    env = UavMecEnv(scenario, "noma", max_slots=60)
    env.reset(seed=0)
    rng = np.random.default_rng(3)
    total, offload = 0.0, 0.0
    while True:
        _, reward, terminated, _, info = env.step(rng.uniform(size=13).astype(np.float32))
        total += reward
        offload += info["reward_offload"]
        if terminated:
            break
    cost = evaluate(env.episode_scenario, env.export_plan(), "noma").trace.flows.cost.sum()
    assert info["tail_slots"] > 0
    assert total == pytest.approx(offload - cost, rel=1e-12)


def test_an_overspending_slot_ends_the_mission_before_it():
    # A budget of a few hover slots: the first slot that would overspend is not flown.
    small = Scenario(uav_energy_budget_j=400.0)
    env = UavMecEnv(small, "noma")
    env.reset(seed=0)
    hover = np.zeros(13, dtype=np.float32)
    hover[8:] = 1.0  # everyone silent, computing at F_max
    infos = []
    while True:
        _, _, terminated, _, info = env.step(hover)
        infos.append(info)
        if terminated:
            break
    judged = evaluate(small, env.export_plan(), "noma")
    assert judged.feasible and 0.0 < judged.uav_energy_j <= 400.0
    # 400 J last 4 hover slots (84.2 J each); the fifth would overspend and is not flown.
    assert [info["uav_serving"] for info in infos] == [1, 1, 1, 1, 0]
    assert infos[-1]["tail_slots"] > 0 and env.export_plan().uav_serving.sum() == 4


def test_info_reports_what_the_layer_changed(scenario):
    env = UavMecEnv(scenario, "tdma")
    env.reset(seed=0)
    loud = np.full(13, 1.0, dtype=np.float32)  # everyone at P_max: some are insecure at q_S(0)
    loud[:3] = 0.0
    _, _, _, _, info = env.step(loud)
    assert info["shield_silenced"] + info["shield_raised"] > 0
    executed = info["executed_action"]
    assert executed.shape == (13,) and (executed >= 0.0).all() and (executed <= 1.0).all()
    assert (executed[3:8] <= loud[3:8]).all()


def test_replaying_the_executed_action_plays_the_same_slot(scenario):
    # The executed action, fed back from the same state, plays the layer's decision again (to
    # float32 rounding of the action) and the layer silences nobody.
    first = UavMecEnv(scenario, "noma")
    second = UavMecEnv(scenario, "noma")
    first.reset(seed=0)
    second.reset(seed=0)
    rng = np.random.default_rng(11)
    for _ in range(40):
        action = rng.uniform(size=13).astype(np.float32)
        _, _, done, _, info = first.step(action)
        if done:
            break
        second.step(info["executed_action"])
        assert second._episode.uav_serving[-1]
        np.testing.assert_allclose(
            second._episode.positions_m[-1], first._episode.positions_m[-1], atol=1e-4
        )
        np.testing.assert_allclose(
            second._episode.tx_power_w[-1], first._episode.tx_power_w[-1], rtol=1e-6
        )
        np.testing.assert_allclose(second._episode.cpu_hz[-1], first._episode.cpu_hz[-1], rtol=1e-6)
        second._state = first._state  # carry on from exactly the same state


# The trace was recorded on another machine, and numpy's and libm's exp, log and pow round the
# last bit differently from one CPU's kernels to another's (AVX-512, AVX2 with FMA, SSE2): the
# replay meets it to a tolerance, and two replays on one machine meet each other to the bit. The
# environment is float64 physics that does not amplify over an episode: across three kernel sets
# the worst drift from the trace was 4.4e-15 relative on an info term and 5.5e-14 on a reward (a
# sum of terms that partly cancel), so 1e-12 leaves a margin of 20 or more.
PHYSICS_RTOL = 1e-12
# Observations are float32 in [0, 1]: a float64 drift of 1e-14 moves one only where it rounds to
# the neighbouring float32, by one unit in the last place, at most float32's eps at the top.
OBSERVATION_ATOL = float(np.finfo(np.float32).eps)
# Counts and flags (the slot, clipped_*, violates_*) are decisions, compared exactly: a drift of
# 1e-14 changes one only on a threshold, and none changed in the three kernel sets.
COUNT_KEYS = ("slot", "clipped_", "violates_")
REPLAYED = ("observations", "rewards", "info_keys", "infos", "ended")


def _replay(case):
    """The unshielded environment replaying the trace's actions of `case`, as the trace's arrays:
    observations, rewards, info keys, infos (one row per step, one column per key) and how the
    episode ended."""
    trace = np.load(TRACE)
    scheme, layout_seed = case.split("_")
    layout_seed = int(layout_seed)
    scenario = Scenario() if layout_seed == 0 else with_random_users(Scenario(), layout_seed)
    env = UavMecEnv(scenario, scheme, max_slots=300, shield="none")
    observation, _ = env.reset(seed=layout_seed)
    observations, rewards, infos, keys = [observation], [], [], None
    for action in trace[f"{case}_actions"]:
        observation, reward, terminated, truncated, info = env.step(action)
        keys = sorted(info) if keys is None else keys
        assert sorted(info) == keys
        observations.append(observation)
        rewards.append(reward)
        infos.append([float(info[key]) for key in keys])
    ended = "terminated" if terminated else "truncated" if truncated else "running"
    return {
        "observations": np.array(observations),
        "rewards": np.array(rewards),
        "info_keys": np.array(keys),
        "infos": np.array(infos),
        "ended": np.array(ended),
    }


@pytest.mark.reference
@pytest.mark.parametrize("case", ["noma_0", "tdma_0", "noma_3", "tdma_5"])
def test_unshielded_is_the_environment_before_the_layer(case):
    # The trace was recorded by tests/data/record_unshielded_trace.py from the environment as it
    # was before the safety layer existed (commit 5090d05).
    recorded = np.load(TRACE)
    trace = {name: recorded[f"{case}_{name}"] for name in REPLAYED}
    replayed, again = _replay(case), _replay(case)
    for name in REPLAYED:  # the same machine: to the bit
        assert np.array_equal(again[name], replayed[name]), name
    assert str(replayed["ended"]) == str(trace["ended"])
    keys = list(trace["info_keys"])
    assert list(replayed["info_keys"]) == keys
    assert replayed["rewards"].shape == trace["rewards"].shape
    np.testing.assert_allclose(
        replayed["observations"], trace["observations"], rtol=0.0, atol=OBSERVATION_ATOL
    )
    counts = np.array([key.startswith(COUNT_KEYS) for key in keys])
    assert np.array_equal(replayed["infos"][:, counts], trace["infos"][:, counts])
    np.testing.assert_allclose(
        replayed["infos"][:, ~counts], trace["infos"][:, ~counts], rtol=PHYSICS_RTOL, atol=0.0
    )
    # The reward is r_off - penalties - U_c: its rounding is relative to the size of its terms.
    terms = np.abs(trace["infos"][:, ~counts]).sum(axis=1)
    off = np.abs(replayed["rewards"] - trace["rewards"]) / terms
    assert (off <= PHYSICS_RTOL).all(), f"step {off.argmax()}: {off.max():.2e} of its terms"


def test_bad_shield_arguments_are_refused(scenario):
    with pytest.raises(ValueError, match="shield = 'maybe'; allowed: safe, none"):
        UavMecEnv(scenario, shield="maybe")
    with pytest.raises(ValueError, match="intervention_penalty"):
        UavMecEnv(scenario, intervention_penalty=-1.0)


def test_shaping_telescopes_to_the_cost_of_computing_everything_locally(scenario):
    # With discount 1 the shaping terms sum to Phi(end) - Phi(start) = 0 + the all-local cost, so
    # the shaped return is the plain one plus that constant: the shaping changes no ranking.
    plain = UavMecEnv(scenario, "noma", max_slots=80)
    shaped = UavMecEnv(scenario, "noma", max_slots=80, shaping_discount=1.0)
    returns = []
    for env in (plain, shaped):
        env.reset(seed=0)
        rng = np.random.default_rng(5)
        total = 0.0
        while True:
            _, reward, terminated, _, _ = env.step(rng.uniform(size=13).astype(np.float32))
            total += reward
            if terminated:
                break
        returns.append(total)
    all_local = evaluate(scenario, local_plan(scenario), "noma").cost
    assert returns[1] - returns[0] == pytest.approx(all_local, rel=1e-9)
    with pytest.raises(ValueError, match="needs shield='safe'"):
        UavMecEnv(scenario, shield="none", shaping_discount=0.99)
