"""The paper's DDPG-based TDRA agent and its gymnasium environment (Section III).

- `drl.env`: the MDP as a gymnasium environment, and its observation and action layouts;
- `drl.networks`: the MLP, the actor and the critic, the soft target update;
- `drl.buffer`: the replay memory;
- `drl.ddpg`: the configuration (Table IV) and the agent's update (Algorithm 1);
- `drl.runs`: the training loop, its run directory, loading a trained agent, greedy rollouts.

Code outside `drl` imports from here: ``from drl import DDPGConfig, train, greedy_plan``. The
agent's names load their modules (and torch) on first use, so that ``import drl`` stays light.

Importing `drl` registers the environment with gymnasium as ``uavmec/UavMec-v0``::

    import gymnasium as gym
    import drl  # noqa: F401

    env = gym.make("uavmec/UavMec-v0", scheme="tdma")
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

import gymnasium as gym

from drl.env import (
    DEFAULT_MAX_SLOTS,
    ENV_ID,
    SILENCE_THRESHOLD,
    ActionLayout,
    ObservationLayout,
    UavMecEnv,
    action_size,
    observation_size,
)

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="drl.env:UavMecEnv")

if TYPE_CHECKING:
    from drl.buffer import ReplayBatch, ReplayBuffer
    from drl.ddpg import DDPGAgent, DDPGConfig, noise_scale
    from drl.networks import MLP, Critic, make_actor, polyak_update
    from drl.runs import (
        BEST_POLICY_FILE,
        CHECKPOINT_FILE,
        GREEDY_LOG_COLUMNS,
        GREEDY_LOG_FILE,
        LOG_COLUMNS,
        LOG_FILE,
        POLICY_FILE,
        GreedyEpisode,
        TrainedAgent,
        TrainingDivergedError,
        TrainingRun,
        best_greedy_cost,
        greedy_episode,
        greedy_plan,
        load_agent,
        run_settings,
        train,
    )

# The agent's names by the module that defines them, imported on first use (PEP 562).
_LAZY = {
    "drl.buffer": ("ReplayBatch", "ReplayBuffer"),
    "drl.ddpg": ("DDPGAgent", "DDPGConfig", "noise_scale"),
    "drl.networks": ("MLP", "Critic", "make_actor", "polyak_update"),
    "drl.runs": (
        "CHECKPOINT_FILE",
        "GREEDY_LOG_COLUMNS",
        "GREEDY_LOG_FILE",
        "LOG_COLUMNS",
        "LOG_FILE",
        "POLICY_FILE",
        "BEST_POLICY_FILE",
        "best_greedy_cost",
        "GreedyEpisode",
        "TrainedAgent",
        "TrainingDivergedError",
        "TrainingRun",
        "greedy_episode",
        "greedy_plan",
        "load_agent",
        "run_settings",
        "train",
    ),
}
_MODULE_OF = {name: module for module, names in _LAZY.items() for name in names}

__all__ = [
    "BEST_POLICY_FILE",
    "CHECKPOINT_FILE",
    "DEFAULT_MAX_SLOTS",
    "ENV_ID",
    "GREEDY_LOG_COLUMNS",
    "GREEDY_LOG_FILE",
    "LOG_COLUMNS",
    "LOG_FILE",
    "MLP",
    "POLICY_FILE",
    "SILENCE_THRESHOLD",
    "ActionLayout",
    "Critic",
    "DDPGAgent",
    "DDPGConfig",
    "GreedyEpisode",
    "ObservationLayout",
    "ReplayBatch",
    "ReplayBuffer",
    "TrainedAgent",
    "TrainingDivergedError",
    "TrainingRun",
    "UavMecEnv",
    "action_size",
    "best_greedy_cost",
    "greedy_episode",
    "greedy_plan",
    "load_agent",
    "make_actor",
    "noise_scale",
    "observation_size",
    "polyak_update",
    "run_settings",
    "train",
]


def __getattr__(name: str):
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module 'drl' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
