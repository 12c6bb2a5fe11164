"""The replay memory of the DDPG agent (Algorithm 1): a preallocated ring of transitions,
sampled uniformly from an injected generator."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

__all__ = ["ReplayBatch", "ReplayBuffer"]


class ReplayBatch(NamedTuple):
    """A mini-batch of experience (s_i, a_i, r_i, s_{i+1}) with the end-of-episode flag."""

    observations: torch.Tensor  # (B, 2K + 13)
    actions: torch.Tensor  # (B, 3 + 2K), as executed (noise added, clipped)
    rewards: torch.Tensor  # (B, 1)
    next_observations: torch.Tensor  # (B, 2K + 13)
    terminated: torch.Tensor  # (B, 1) 1.0 where s_{i+1} ends the mission: no bootstrapping


class ReplayBuffer:
    """Experience memory B of fixed capacity M_r, preallocated; the oldest goes first.

    A truncated episode (the time limit) is stored as not terminated, so that its last
    transition still bootstraps from s_{i+1}: the mission did not end there.

    Parameters
    ----------
    capacity : int
        M_r, the most transitions held.
    observation_size, action_size : int
        Sizes of s and a.
    rng : numpy.random.Generator
        The only source of the sampling's randomness.
    device : str or torch.device
        Where the memory lives (the networks' device).
    """

    def __init__(self, capacity, observation_size, action_size, rng, device="cpu") -> None:
        self.capacity = int(capacity)
        self.rng = rng
        self.device = torch.device(device)
        self.observations = torch.zeros(capacity, observation_size, device=self.device)
        self.actions = torch.zeros(capacity, action_size, device=self.device)
        self.rewards = torch.zeros(capacity, 1, device=self.device)
        self.next_observations = torch.zeros(capacity, observation_size, device=self.device)
        self.terminated = torch.zeros(capacity, 1, device=self.device)
        self.position = 0  # where the next transition goes
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(self, observation, action, reward: float, next_observation, terminated: bool):
        """Store one transition (numpy arrays from the environment and the agent)."""
        i = self.position
        self.observations[i] = torch.from_numpy(observation)
        self.actions[i] = torch.from_numpy(action)
        self.rewards[i] = reward
        self.next_observations[i] = torch.from_numpy(next_observation)
        self.terminated[i] = float(terminated)
        self.position = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def add_batch(self, observations, actions, rewards, next_observations, terminated) -> None:
        """Store N transitions at once (a vectorised environment's step), as N `add` calls in
        row order would."""
        n = len(rewards)
        rows = torch.from_numpy((self.position + np.arange(n)) % self.capacity).to(self.device)
        self.observations[rows] = torch.as_tensor(observations, device=self.device)
        self.actions[rows] = torch.as_tensor(actions, device=self.device)
        self.rewards[rows] = torch.as_tensor(
            np.asarray(rewards, dtype=np.float32), device=self.device
        ).unsqueeze(1)
        self.next_observations[rows] = torch.as_tensor(next_observations, device=self.device)
        self.terminated[rows] = torch.as_tensor(
            np.asarray(terminated, dtype=np.float32), device=self.device
        ).unsqueeze(1)
        self.position = (self.position + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int) -> ReplayBatch:
        """A mini-batch drawn uniformly, with replacement, from the stored transitions."""
        indices = torch.from_numpy(self.rng.integers(0, self.size, batch_size)).to(self.device)
        return ReplayBatch(
            self.observations.index_select(0, indices),
            self.actions.index_select(0, indices),
            self.rewards.index_select(0, indices),
            self.next_observations.index_select(0, indices),
            self.terminated.index_select(0, indices),
        )

    def state_dict(self) -> dict:
        """The stored transitions (only the filled rows) and the write position."""
        rows = slice(0, self.size)
        return {
            "observations": self.observations[rows].cpu(),
            "actions": self.actions[rows].cpu(),
            "rewards": self.rewards[rows].cpu(),
            "next_observations": self.next_observations[rows].cpu(),
            "terminated": self.terminated[rows].cpu(),
            "position": self.position,
        }

    def load_state_dict(self, state: dict) -> None:
        size = state["rewards"].shape[0]
        if size > self.capacity:
            raise ValueError(f"replay buffer holds {size} transitions; capacity {self.capacity}")
        for name in ("observations", "actions", "rewards", "next_observations", "terminated"):
            getattr(self, name)[:size] = state[name].to(self.device)
        self.size = size
        self.position = int(state["position"])
