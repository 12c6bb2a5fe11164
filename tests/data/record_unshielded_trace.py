"""Record the golden trace of the unshielded environment that tests/test_env_shield.py replays.

    python tests/data/record_unshielded_trace.py OUT.npz

It was recorded with the environment as it was before the safety layer existed (commit
5090d05, `UavMecEnv` without a `shield` argument); rerun it only to re-record on purpose. The
replay meets it to 1e-12 relative, not to the bit: numpy's and libm's kernels round the last bit
differently on different CPUs.
"""

import sys

import numpy as np

from drl.env import UavMecEnv
from model.scenario import Scenario, with_random_users

CASES = [("noma", 0), ("tdma", 0), ("noma", 3), ("tdma", 5)]  # (scheme, layout seed; 0 = paper)
STEPS = 400


def record(scheme: str, layout_seed: int) -> dict[str, np.ndarray]:
    scenario = Scenario() if layout_seed == 0 else with_random_users(Scenario(), layout_seed)
    kwargs = {} if "shield" not in UavMecEnv.__init__.__code__.co_varnames else {"shield": "none"}
    env = UavMecEnv(scenario, scheme, max_slots=300, **kwargs)
    rng = np.random.default_rng(layout_seed + 17)
    observation, _ = env.reset(seed=layout_seed)
    actions, observations, rewards, infos = [], [observation], [], []
    for _ in range(STEPS):
        action = rng.uniform(size=env.action_space.shape).astype(np.float32)
        observation, reward, terminated, truncated, info = env.step(action)
        actions.append(action)
        observations.append(observation)
        rewards.append(reward)
        infos.append(info)
        if terminated or truncated:
            ended = "terminated" if terminated else "truncated"
            break
    keys = sorted(infos[0])
    return {
        "actions": np.array(actions),
        "observations": np.array(observations),
        "rewards": np.array(rewards),
        "info_keys": np.array(keys),
        "infos": np.array([[float(info[key]) for key in keys] for info in infos]),
        "ended": np.array(ended),
    }


if __name__ == "__main__":
    arrays = {}
    for scheme, layout_seed in CASES:
        for name, value in record(scheme, layout_seed).items():
            arrays[f"{scheme}_{layout_seed}_{name}"] = value
    np.savez_compressed(sys.argv[1], **arrays)
