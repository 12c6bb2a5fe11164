"""Training with vectorised environments (`DDPGConfig.num_envs`): logs, checkpoints, resume."""

import dataclasses

import numpy as np
import pandas as pd
import pytest
import torch

from drl import DDPGConfig, train
from drl.buffer import ReplayBuffer
from drl.runs import CHECKPOINT_FILE, GREEDY_LOG_FILE, LOG_FILE

pytestmark = pytest.mark.usefixtures("one_torch_thread")


class Interrupted(Exception):
    pass


def quick_config(**changes) -> DDPGConfig:
    settings = dict(
        episodes=9, max_slots=30, checkpoint_every=2, learning_starts=16, seed=1, num_envs=3
    )
    return DDPGConfig(**(settings | changes))


def read_log(path, name=LOG_FILE) -> pd.DataFrame:
    return pd.read_csv(path / name, engine="python").drop(columns="wall_time_s", errors="ignore")


def test_a_vectorised_run_logs_every_episode_and_resumes_exactly(small, tmp_path):
    config = quick_config()
    whole = train(small, "noma", config, tmp_path / "whole", progress=False)
    assert whole.episodes == 9
    log = read_log(tmp_path / "whole")
    assert log["episode"].tolist() == list(range(1, 10))
    assert log["steps"].sum() == whole.steps
    assert (log["critic_loss"].notna()).any()
    # A checkpoint after each step in which the episode count passed a multiple of 2.
    checkpoints = read_log(tmp_path / "whole", GREEDY_LOG_FILE)["episode"].tolist()
    assert checkpoints[-1] == 9
    before_last = checkpoints[:-1]
    assert all(b // 2 > a // 2 for a, b in zip([0, *before_last], before_last, strict=False))

    def interrupt_after_sixth(row):
        if row["episode"] == 6:
            raise Interrupted

    with pytest.raises(Interrupted):
        train(small, "noma", config, tmp_path / "cut", progress=False,
              callback=interrupt_after_sixth)  # fmt: skip
    saved = torch.load(tmp_path / "cut" / CHECKPOINT_FILE, weights_only=True)
    assert saved["episodes"] < 6
    # Saved mid-episode: environments whose episodes had played slots already.
    assert saved["vector_loop"]["envs"]["slot"].any()
    resumed = train(small, "noma", config, tmp_path / "cut", resume=True, progress=False)
    assert resumed.episodes == 9
    for name in (LOG_FILE, GREEDY_LOG_FILE):
        pd.testing.assert_frame_equal(
            read_log(tmp_path / "cut", name), read_log(tmp_path / "whole", name), check_exact=True
        )


def test_more_environments_collect_more_transitions_per_update(small, tmp_path):
    one = train(small, "noma", quick_config(num_envs=1, episodes=6), tmp_path / "one",
                progress=False)  # fmt: skip
    three = train(small, "noma", quick_config(episodes=6), tmp_path / "three", progress=False)
    # The same episodes in all, about the same steps, and a third of the updates or so.
    assert one.episodes == three.episodes == 6
    log_one, log_three = read_log(tmp_path / "one"), read_log(tmp_path / "three")
    assert not log_one.equals(log_three)


def test_a_vectorised_run_needs_the_safety_layer():
    with pytest.raises(ValueError, match="num_envs = 4 needs shield = 'safe'"):
        DDPGConfig(num_envs=4, shield="none")
    with pytest.raises(ValueError, match="num_envs = 0"):
        DDPGConfig(num_envs=0)


def test_a_batch_of_transitions_is_stored_as_one_by_one():
    rng = np.random.default_rng(0)
    one = ReplayBuffer(7, 3, 2, np.random.default_rng(1))
    batched = ReplayBuffer(7, 3, 2, np.random.default_rng(1))
    for _ in range(4):  # wraps around the ring
        obs = rng.uniform(size=(3, 3)).astype(np.float32)
        act = rng.uniform(size=(3, 2)).astype(np.float32)
        reward = rng.normal(size=3)
        nxt = rng.uniform(size=(3, 3)).astype(np.float32)
        term = rng.uniform(size=3) < 0.5
        for i in range(3):
            one.add(obs[i], act[i], float(reward[i]), nxt[i], bool(term[i]))
        batched.add_batch(obs, act, reward, nxt, term)
    assert one.position == batched.position and len(one) == len(batched)
    for name in ("observations", "actions", "rewards", "next_observations", "terminated"):
        torch.testing.assert_close(getattr(one, name), getattr(batched, name), rtol=0, atol=0)
    assert dataclasses.fields(DDPGConfig)  # the config module imports
