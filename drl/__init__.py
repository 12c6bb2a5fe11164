"""The paper's DDPG-based TDRA agent and its gymnasium environment (Section III).

- `drl.env`: the MDP as a gymnasium environment, and its observation and action slices;
- `drl.networks`: the MLP, the actor and the critic, the soft target update;
- `drl.buffer`: the replay memory;
- `drl.ddpg`: the configuration (Table IV) and the agent's update (Algorithm 1);
- `drl.runs`: the training loop, its run directory, loading a trained agent, greedy rollouts;
- `drl.tensorboard_log`: the training curves as TensorBoard scalars (the optional extra).

Code outside `drl` imports from here: ``from drl import DDPGConfig, train, greedy_plan``. The
package's names are listed once, in `_EXPORTS` by the module that defines them (``__all__`` is
made from it); each loads its module (and torch) on first use, so that ``import drl`` stays light.

Importing `drl` registers the environment with gymnasium as ``uavmec/UavMec-v0``::

    import gymnasium as gym
    import drl  # noqa: F401

    env = gym.make("uavmec/UavMec-v0", scheme="tdma")
"""

from __future__ import annotations

import importlib

import gymnasium as gym

from drl.env import ENV_ID

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="drl.env:UavMecEnv")

# The package's names by the module that defines them, imported on first use (PEP 562).
_EXPORTS = {
    "drl.env": (
        "DEFAULT_MAX_SLOTS",
        "ENV_ID",
        "SILENCE_THRESHOLD",
        "ActionSlices",
        "EnvConfig",
        "ObservationSlices",
        "UavMecEnv",
        "action_size",
        "observation_size",
    ),
    "drl.buffer": ("ReplayBatch", "ReplayBuffer"),
    "drl.ddpg": ("DDPGAgent", "DDPGConfig", "noise_scale"),
    "drl.networks": ("MLP", "Critic", "make_actor", "polyak_update"),
    "drl.runs": (
        "BEST_POLICY_FILE",
        "CHECKPOINT_FILE",
        "GREEDY_LOG_COLUMNS",
        "GREEDY_LOG_FILE",
        "LOG_COLUMNS",
        "LOG_FILE",
        "POLICY_FILE",
        "GreedyEpisode",
        "TrainedAgent",
        "TrainingDivergedError",
        "TrainingRun",
        "best_greedy_cost",
        "greedy_episode",
        "greedy_plan",
        "load_agent",
        "run_settings",
        "train",
    ),
}
_MODULE_OF = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = sorted(_MODULE_OF)  # made from `_EXPORTS`, the one list


def __getattr__(name: str):
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module 'drl' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
