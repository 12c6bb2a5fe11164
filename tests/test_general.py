"""The general policy's observation, power scaling and user permutations, and the layout seeds
(its data and clones: tests/test_general_data.py)."""

import dataclasses

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from drl.env import GeneralObservationSlices, ObservationSlices, UavMecEnv, observation_size
from drl.general import (
    HELD_OUT_LAYOUT_SEEDS,
    TRAINING_LAYOUT_SEEDS,
    check_training_seed,
    general_environment,
    user_permutation_indices,
)
from model.evaluate import evaluate
from model.scenario import Scenario
from solvers.baselines import fly_and_serve_plan

S = Scenario()


def test_the_general_observation_places_everything_relative_to_the_uav():
    env = general_environment(S, "noma", max_slots=200)
    observation, _ = env.reset()
    obs = GeneralObservationSlices.of(5)
    assert observation.shape == (observation_size(5, "general"),) == (30,)
    x, y, _z = S.uav_start_m
    users = np.asarray(S.users_xy_m)
    assert_allclose(observation[obs.users][0::2], (users[:, 0] - x) / 500.0, rtol=1e-6)
    assert_allclose(observation[obs.users][1::2], (users[:, 1] - y) / 500.0, rtol=1e-6)
    assert_allclose(observation[obs.uav], [x / 500.0, y / 500.0, 0.0], atol=1e-7)
    eve = [(S.eve_centre_xy_m[0] - x) / 500, (S.eve_centre_xy_m[1] - y) / 500, S.eve_radius_m / 500]
    assert_allclose(observation[obs.eavesdropper], eve, rtol=1e-6)
    assert_allclose(observation[obs.jammer], (np.asarray(S.jammer_xy_m) - [x, y]) / 500, rtol=1e-6)
    assert observation[obs.time_left] == 1.0 and observation[obs.energy] == 1.0
    assert_array_equal(observation[obs.remaining], 1.0)
    assert_array_equal(observation[obs.secrecy], 0.0)
    # One slot on: a fifth of a 5-slot limit... here 1/200 of the time is gone.
    observation, *_ = env.step(env.action_space.sample() * 0)
    assert_allclose(observation[obs.time_left], 199 / 200, rtol=1e-6)
    assert env.observation_space.contains(observation)


def test_the_slices_of_each_observation_tile_it():
    for kind in (ObservationSlices, GeneralObservationSlices):
        for k in (1, 2, 5, 9):
            obs = kind.of(k)
            covered = np.zeros(obs.size, dtype=int)
            for value in dataclasses.astuple(obs)[:-1]:
                covered[value] += 1
            assert (covered == 1).all(), (kind, k)
            assert kind.num_users(obs.size) == k
    with pytest.raises(ValueError, match="general observation of 31 entries"):
        GeneralObservationSlices.num_users(31)


def test_the_paper_observation_stays_the_default():
    env = UavMecEnv(S, "noma")
    assert env.config.observation == "paper" and env.config.power_action == "paper"
    assert env.observation_space.shape == (23,) and env.observation_space.low.min() == 0.0


@pytest.mark.parametrize("bad", [{"observation": "layout"}, {"power_action": "linear"}])
def test_unknown_observation_or_power_scaling_is_refused(bad):
    name, value = next(iter(bad.items()))
    with pytest.raises(ValueError, match=f"{name} = '{value}'"):
        UavMecEnv(S, "noma", **bad)


def test_the_shifted_power_scaling_gives_every_power_an_action():
    # action_of inverts the scaling: the played power is the asked one, rounded up in float32,
    # and a silent user stays silent; the paper's scaling plays powers below 10 mW as silence.
    rng = np.random.default_rng(3)
    asked = np.array([0.0, 2e-4, 5e-3, 0.03, 0.1])
    for power_action, expected in (("shifted", asked), ("paper", np.where(asked < 0.01, 0, asked))):
        env = UavMecEnv(S, "noma", power_action=power_action, shield="none")
        env.reset()
        target = env.uav_position_m + [3.0, -4.0, 0.0]
        action = env.action_of(target, asked, rng.uniform(0, 1e8, 5))
        env.step(action)
        plan = env.export_plan()
        assert_allclose(plan.positions_m[1], target, rtol=0, atol=1e-4)
        played = plan.tx_power_w[0]
        assert (played >= expected).all()
        # A float32 action near 0.1 has a spacing of 2^-27, below 1 of 2^-24 (one or two
        # roundings, / (1 - t) in the shifted scaling): within P_max 2^-23 / 0.9 of the asked.
        assert_allclose(played, expected, rtol=0, atol=S.max_tx_power_w * 2.0**-23 / 0.9)


def test_a_permuted_observation_is_the_observation_of_the_permuted_layout():
    users = np.asarray(S.users_xy_m)
    order = np.array([3, 0, 4, 1, 2])
    env = general_environment(S, "noma")
    observation, _ = env.reset()
    action = np.full(13, 0.6, dtype=np.float32)
    observation, *_ = env.step(action)
    permuted_env = general_environment(S, "noma")
    permuted_env.reset(options={"users_xy_m": users[order]})
    obs_index, act_index = user_permutation_indices(5, order[None, :])
    permuted_observation, *_ = permuted_env.step(action[act_index[0]])
    assert_allclose(permuted_observation, observation[obs_index[0]], rtol=1e-6, atol=1e-7)


def test_the_model_does_not_depend_on_the_users_numbering():
    # What makes permuted demonstrations demonstrations: the same plan with the users
    # renumbered costs the same on the renumbered layout.
    order = np.array([3, 0, 4, 1, 2])
    for scheme in ("noma", "tdma"):
        plan = fly_and_serve_plan(S, scheme)
        renumbered = dataclasses.replace(S, users_xy_m=np.asarray(S.users_xy_m)[order])
        moved = plan.with_changes(
            tx_power_w=plan.tx_power_w[:, order], cpu_hz=plan.cpu_hz[:, order]
        )
        assert_allclose(evaluate(renumbered, moved, scheme).cost, evaluate(S, plan, scheme).cost,
                        rtol=1e-12)  # fmt: skip


def test_training_and_held_out_layout_seeds_are_disjoint():
    assert HELD_OUT_LAYOUT_SEEDS.stop <= TRAINING_LAYOUT_SEEDS.start
    assert check_training_seed(TRAINING_LAYOUT_SEEDS.start) == TRAINING_LAYOUT_SEEDS.start
    for seed in (0, 19, HELD_OUT_LAYOUT_SEEDS.stop - 1):
        with pytest.raises(ValueError, match=f"layout seed {seed} is not a training seed"):
            check_training_seed(seed)


@pytest.mark.parametrize("scheme", ["noma", "tdma"])
def test_the_shipped_general_policies_plan_held_out_layouts_and_name_their_data(scheme):
    import json
    from pathlib import Path

    from drl import greedy_episode, load_agent
    from drl.general import HELD_OUT_LAYOUT_SEEDS
    from model.evaluate import evaluate
    from model.scenario import with_random_users

    run = Path(__file__).resolve().parent.parent / "runs" / "general" / scheme
    agent = load_agent(run / "best_policy.pt")
    assert agent.scheme == scheme and agent.config.observation == "general"
    # The files beside it say what made it: the clone's config names the dataset's checksum.
    config = json.loads((run / "config.json").read_text())
    dataset = json.loads((run / "dataset.json").read_text())
    assert config["dataset_sha256"] == dataset["sha256"]
    assert config["dataset_layouts"] == dataset["layouts"]
    assert dataset["command"].startswith("uavmec dataset build --layouts ")
    for seed in HELD_OUT_LAYOUT_SEEDS[:2]:
        scenario = with_random_users(agent.scenario, seed)
        episode = greedy_episode(agent, scenario, scheme)
        assert evaluate(scenario, episode.plan, scheme).feasible


def test_the_clone_term_is_td3_bc_around_the_initial_actor():
    import copy

    import torch
    from torch.nn.functional import mse_loss

    from drl.buffer import ReplayBatch
    from drl.ddpg import DDPGAgent, DDPGConfig
    from drl.env import action_size

    with pytest.raises(ValueError, match=r"clone_alpha = 2\.5; allowed: None, or > 0 with an"):
        DDPGConfig(clone_alpha=2.5)
    torch.manual_seed(0)
    alpha = 1e-3
    # The critic steps first in an update; at a learning rate of 1e-12 it stays where the
    # expected loss below is computed (Adam moves each weight by about the rate).
    config = DDPGConfig(observation="general", actor="user-set", hidden_sizes=(16,),
                        initial_policy="unused.pt", clone_alpha=alpha, critic_lr=1e-12,
                        actor_lr=1e-2)  # fmt: skip
    inputs, outputs = observation_size(5, "general"), action_size(5)
    agent = DDPGAgent(inputs, outputs, config)
    reference = copy.deepcopy(agent.actor).requires_grad_(False)
    with torch.no_grad():
        for parameter in reference.parameters():
            parameter.add_(0.3 * torch.randn_like(parameter))
    agent.reference_actor = reference
    batch = ReplayBatch(torch.rand(8, inputs) * 2 - 1, torch.rand(8, outputs), torch.rand(8, 1),
                        torch.rand(8, inputs) * 2 - 1, torch.zeros(8, 1))  # fmt: skip
    with torch.no_grad():
        proposed = agent.actor(batch.observations)
        value = agent.critic(batch.observations, proposed)
        expected = -alpha / value.abs().mean() * value.mean() + mse_loss(
            proposed, reference(batch.observations)
        )
    before = mse_loss(proposed, reference(batch.observations))
    _, actor_loss = agent.update(batch)
    # The loss is TD3+BC's, written out here; and at a small alpha it pulls the actor towards
    # the reference (the critic's term is scaled to about alpha).
    assert float(actor_loss) == pytest.approx(float(expected), rel=1e-6)
    with torch.no_grad():
        after = mse_loss(agent.actor(batch.observations), reference(batch.observations))
    assert after < before


def test_the_cloning_step_is_the_models_spherical_step():
    import torch

    from drl.general import step_of_actions
    from model.geometry import spherical_step_m

    s = Scenario()
    actions = np.random.default_rng(0).random((50, 3))
    scale = s.max_speed_mps * s.slot_s
    steps = step_of_actions(torch.as_tensor(actions)).numpy() * scale
    model = spherical_step_m(np.zeros(3), actions[:, 0] * s.max_speed_mps, np.pi * actions[:, 1],
                             2 * np.pi * actions[:, 2], s.slot_s)  # fmt: skip
    np.testing.assert_allclose(steps, model, rtol=1e-12, atol=1e-12 * scale)
