"""The paper's DDPG-based TDRA agent and its gymnasium environment (Section III).

Importing `drl` registers the environment with gymnasium as ``uavmec/UavMec-v0``::

    import gymnasium as gym
    import drl  # noqa: F401

    env = gym.make("uavmec/UavMec-v0", scheme="tdma")
"""

import gymnasium as gym

from drl.env import ENV_ID

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="drl.env:UavMecEnv")

__all__ = ["ENV_ID"]
