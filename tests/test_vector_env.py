"""The vectorised environment is N shielded environments of their own, step for step."""

import numpy as np
import pytest
import torch

from drl.env import UavMecEnv
from drl.general import TRAINING_LAYOUT_SEEDS
from drl.vector_env import UavMecVectorEnv
from model.scenario import Scenario

SETTINGS = {
    "general-random-layouts": dict(
        observation="general",
        random_layout=True,
        layout_seeds=TRAINING_LAYOUT_SEEDS,
        power_action="shifted",
        max_slots=30,
        shaping_discount=0.99,
    ),
    "paper-layout": dict(max_slots=25, intervention_penalty=0.5),
}


def _singles(n, scenario, scheme, settings, seed):
    envs = [UavMecEnv(scenario, scheme, **settings) for _ in range(n)]
    observations = [env.reset(seed=seed + i)[0] for i, env in enumerate(envs)]
    return envs, np.stack(observations)


def _actions(rng, n, size, towards_zero):
    actions = rng.uniform(size=(n, size)).astype(np.float32)
    actions[:, 0] *= towards_zero  # slower flights: some episodes end by the UAV's energy
    return actions


def _assert_same_episode(evaluation, env):
    """The batch's figures and plan of an episode are the environment's own, exactly."""
    assert evaluation.to_dict() == env.episode_evaluation().to_dict()
    plan = env.export_plan()
    for name in ("positions_m", "tx_power_w", "cpu_hz", "uav_serving"):
        np.testing.assert_array_equal(getattr(evaluation.trace.plan, name), getattr(plan, name))


@pytest.mark.parametrize("scheme", ["noma", "tdma"])
@pytest.mark.parametrize("name", list(SETTINGS))
def test_each_environment_of_the_batch_steps_as_one_of_its_own(name, scheme):
    settings = SETTINGS[name]
    # A small energy budget: missions end by the time limit and by the UAV's energy alike.
    scenario = Scenario(uav_energy_budget_j=2500.0)
    n, seed = 4, 5
    singles, expected = _singles(n, scenario, scheme, settings, seed)
    vector = UavMecVectorEnv(n, scenario, scheme, executed_action=True, **settings)
    observation, _ = vector.reset(seed=seed)
    np.testing.assert_array_equal(observation, expected)
    rng = np.random.default_rng(1)
    finished = 0
    ends = set()
    for _ in range(70):
        actions = _actions(rng, n, vector.single_action_space.shape[0], 0.4)
        observation, reward, terminated, truncated, info = vector.step(actions)
        for i, env in enumerate(singles):
            obs_i, reward_i, terminated_i, truncated_i, info_i = env.step(actions[i])
            assert reward[i] == reward_i
            assert terminated[i] == terminated_i and truncated[i] == truncated_i
            for key, value in info_i.items():
                np.testing.assert_array_equal(info[key][i], value, err_msg=key)
            if terminated_i:
                np.testing.assert_array_equal(info["final_obs"][i], obs_i)
                assert info["_final_obs"][i]
                _assert_same_episode(info["final_evaluation"][i], env)
                ends.add("tail" if info_i["tail_slots"] else "done")
                obs_i, _ = env.reset()
                finished += 1
            np.testing.assert_array_equal(observation[i], obs_i)
    assert finished >= n  # every environment was reset at least once on average
    assert "tail" in ends


def test_a_batch_resumes_mid_episode_from_its_state_dict(tmp_path):
    settings = SETTINGS["general-random-layouts"]
    scenario = Scenario()
    rng = np.random.default_rng(2)
    vector = UavMecVectorEnv(3, scenario, "noma", **settings)
    vector.reset(seed=0)
    size = vector.single_action_space.shape[0]
    for _ in range(40):
        vector.step(_actions(rng, 3, size, 1.0))
    path = tmp_path / "state.pt"
    torch.save(vector.state_dict(), path)
    resumed = UavMecVectorEnv(3, scenario, "noma", **settings)
    resumed.load_state_dict(torch.load(path, weights_only=True))
    for _ in range(40):
        actions = _actions(rng, 3, size, 1.0)
        a = vector.step(actions)
        b = resumed.step(actions)
        for x, y in zip(a[:4], b[:4], strict=True):
            np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(a[4].get("_final_obs", 0), b[4].get("_final_obs", 0))
        for x, y in zip(a[4].get("final_evaluation", ()), b[4].get("final_evaluation", ()),
                        strict=True):  # fmt: skip
            assert (x is None) == (y is None)
            assert x is None or x.to_dict() == y.to_dict()


def test_bad_settings_and_actions_are_refused():
    with pytest.raises(ValueError, match="shield = 'none'"):
        UavMecVectorEnv(2, shield="none")
    with pytest.raises(ValueError, match="num_envs = 0"):
        UavMecVectorEnv(0)
    vector = UavMecVectorEnv(2)
    with pytest.raises(RuntimeError, match="reset"):
        vector.step(np.zeros((2, 13)))
    vector.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(13,\)"):
        vector.step(np.zeros(13))
    with pytest.raises(ValueError, match="non-finite"):
        vector.step(np.full((2, 13), np.nan))
