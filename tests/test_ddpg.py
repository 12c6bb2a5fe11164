import copy
import dataclasses
import json

import numpy as np
import pandas as pd
import pytest
import torch
from click.testing import CliRunner
from numpy.testing import assert_array_equal

import drl
from drl import (
    CHECKPOINT_FILE,
    GREEDY_LOG_FILE,
    LOG_COLUMNS,
    LOG_FILE,
    MLP,
    POLICY_FILE,
    DDPGAgent,
    DDPGConfig,
    ReplayBatch,
    ReplayBuffer,
    TrainingDivergedError,
    UavMecEnv,
    action_size,
    greedy_episode,
    greedy_plan,
    load_agent,
    noise_scale,
    observation_size,
    polyak_update,
    train,
)
from model.evaluate import evaluate
from model.scenario_file import save_scenario
from uavmec.cli import main

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def quick_config(**changes) -> DDPGConfig:
    settings = dict(episodes=4, max_slots=12, checkpoint_every=2, learning_starts=16, seed=1)
    return DDPGConfig(**(settings | changes))


def read_log(path, name=LOG_FILE) -> pd.DataFrame:
    # The Python parser reads each number with float(): back as the float64 that was written.
    log = pd.read_csv(path / name, engine="python")
    return log.drop(columns="wall_time_s", errors="ignore")


def assert_same_log(left: pd.DataFrame, right: pd.DataFrame) -> None:
    """The same log to the bit: no tolerance (`assert_frame_equal` allows rtol 1e-5 by default)."""
    pd.testing.assert_frame_equal(left, right, check_exact=True)


def test_same_log_is_exact():
    log = pd.DataFrame({"episode": [1, 2], "cost": [1234.5678, 98.765]})
    assert_same_log(log, log.copy())
    nudged = log.copy()
    nudged.loc[1, "cost"] *= 1 + 5e-6  # passes assert_frame_equal's default rtol of 1e-5
    pd.testing.assert_frame_equal(log, nudged)
    with pytest.raises(AssertionError):
        assert_same_log(log, nudged)


# --- configuration and pieces ---------------------------------------------------------------
def test_config_defaults_are_table_iv():
    config = DDPGConfig()
    assert (config.episodes, config.buffer_size, config.batch_size) == (1000, 10_000, 128)
    assert (config.actor_lr, config.critic_lr) == (1e-4, 6e-4)
    assert (config.tau, config.gamma) == (0.001, 0.99)
    assert config.hidden_sizes == (64, 128, 256, 256, 128, 64)
    assert DDPGConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ValueError, match="batch_size"):
        DDPGConfig(batch_size=20, buffer_size=10)
    with pytest.raises(ValueError, match="unknown"):
        DDPGConfig.from_dict({"episodes": 3, "epsilon": 0.1})
    with pytest.raises(ValueError, match="backward"):
        DDPGConfig(backward="finite differences")
    # A configuration saved before a field existed reads it as its default.
    older = {k: v for k, v in config.to_dict().items() if k not in ("backward", "twin_critic")}
    assert DDPGConfig.from_dict(older) == config


def test_the_package_exports_the_api():
    for name in drl.__all__:
        assert getattr(drl, name) is not None, name
    assert set(drl.__all__) <= set(dir(drl))
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        drl.nothing  # noqa: B018


def test_networks_have_the_papers_shape():
    agent = DDPGAgent(observation_size(5), action_size(5), DDPGConfig())
    linear_sizes = [(out, inp) for out, inp in agent.actor.shapes]
    assert linear_sizes[0] == (64, 23) and linear_sizes[-1] == (13, 64)
    assert [out for out, _ in linear_sizes] == [64, 128, 256, 256, 128, 64, 13]
    assert agent.critic.net.shapes[0] == (64, 36) and agent.critic.net.shapes[-1] == (1, 64)
    action = agent.greedy_action(np.zeros(23, dtype=np.float32))
    assert action.shape == (13,) and np.all((action > 0) & (action < 1))  # sigmoid


def test_noise_decays_to_its_floor():
    config = DDPGConfig()
    scales = [noise_scale(config, episode) for episode in range(1000)]
    assert scales[0] == 0.3 and all(np.diff(scales) <= 0) and scales[-1] == 0.02


@pytest.mark.parametrize("sigmoid_output", [True, False])
@pytest.mark.parametrize("frozen", [False, True])
def test_hand_written_backward_matches_autograd(sigmoid_output, frozen):
    torch.manual_seed(0)
    manual = MLP([7, 16, 32, 5], sigmoid_output=sigmoid_output)
    reference = copy.deepcopy(manual)
    reference.backward = "autograd"
    x = torch.rand(9, 7)
    grad_output = torch.randn(9, 5)
    grads = []
    for net in (manual, reference):
        net.requires_grad_(not frozen)
        leaf = x.clone().requires_grad_(True)
        output = net(leaf)
        (output * grad_output).sum().backward()
        grads.append((output.detach(), net.flat.grad, leaf.grad))
    (output, flat_grad, input_grad), (expected, expected_flat, expected_input) = grads
    assert_array_equal(output, expected)  # the same forward either way
    if frozen:
        assert flat_grad is None and expected_flat is None
    else:
        torch.testing.assert_close(flat_grad, expected_flat, rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(input_grad, expected_input, rtol=1e-5, atol=1e-7)


def random_batch(observation_size_, action_size_, batch_size=32) -> ReplayBatch:
    generator = torch.Generator().manual_seed(1)
    return ReplayBatch(
        torch.rand(batch_size, observation_size_, generator=generator),
        torch.rand(batch_size, action_size_, generator=generator),
        torch.randn(batch_size, 1, generator=generator),
        torch.rand(batch_size, observation_size_, generator=generator),
        (torch.rand(batch_size, 1, generator=generator) < 0.3).float(),
    )


def assert_same_networks(agent, reference):
    assert agent.networks().keys() == reference.networks().keys()
    for name, net in agent.networks().items():
        ours = torch.cat([p.reshape(-1) for p in net.parameters()])
        theirs = torch.cat([p.reshape(-1) for p in reference.networks()[name].parameters()])
        torch.testing.assert_close(ours, theirs, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("twin_critic", [False, True])
def test_update_is_ddpg_as_autograd_computes_it(twin_critic):
    """One update against CleanRL's autograd formulation of the same step (of TD3's clipped
    double Q with twin critics), on networks that autograd differentiates."""
    config = DDPGConfig(tau=0.01, twin_critic=twin_critic)
    torch.manual_seed(0)
    agent = DDPGAgent(6, 3, config)
    torch.manual_seed(0)
    reference = DDPGAgent(6, 3, dataclasses.replace(config, backward="autograd"))
    batch = random_batch(6, 3)
    critic_loss, actor_loss = agent.update(batch)

    critics = [reference.critic] + ([reference.critic2] if twin_critic else [])
    targets = [reference.critic_target] + ([reference.critic2_target] if twin_critic else [])
    with torch.no_grad():
        next_action = reference.actor_target(batch.next_observations)
        next_value = torch.stack([q(batch.next_observations, next_action) for q in targets])
        target = batch.rewards + 0.99 * (1 - batch.terminated) * next_value.min(dim=0).values
    mse = torch.nn.functional.mse_loss
    expected_critic_loss = sum(mse(q(batch.observations, batch.actions), target) for q in critics)
    reference.critic_optimizer.zero_grad()
    expected_critic_loss.backward()
    reference.critic_optimizer.step()
    expected_actor_loss = -reference.critic(
        batch.observations, reference.actor(batch.observations)
    ).mean()
    reference.actor_optimizer.zero_grad()
    expected_actor_loss.backward()
    reference.actor_optimizer.step()
    onlines, offlines = [reference.actor, *critics], [reference.actor_target, *targets]
    for online, target_net in zip(onlines, offlines, strict=True):
        polyak_update(online.parameters(), target_net.parameters(), 0.01)

    torch.testing.assert_close(critic_loss, expected_critic_loss.detach())
    torch.testing.assert_close(actor_loss, expected_actor_loss.detach())
    assert_same_networks(agent, reference)


@pytest.mark.parametrize("twin_critic", [False, True])
def test_the_autograd_backward_gives_the_same_updates(twin_critic):
    config = DDPGConfig(twin_critic=twin_critic, batch_size=16)
    agents = []
    for backward in ("manual", "autograd"):
        torch.manual_seed(0)
        agents.append(DDPGAgent(9, 4, dataclasses.replace(config, backward=backward)))
    batch = random_batch(9, 4, batch_size=16)
    for _ in range(5):
        losses, expected_losses = (agent.update(batch) for agent in agents)
        torch.testing.assert_close(losses, expected_losses, rtol=1e-5, atol=1e-7)
    assert_same_networks(*agents)
    assert set(agents[0].state_dict()) == set(agents[1].state_dict())


def test_polyak_update_moves_targets_by_tau():
    params, targets = [torch.ones(3)], [torch.zeros(3)]
    polyak_update(params, targets, 0.25)
    torch.testing.assert_close(targets[0], torch.full((3,), 0.25))


def test_replay_buffer_is_a_ring_sampled_from_its_generator():
    buffer = ReplayBuffer(4, 2, 1, np.random.default_rng(0))
    for i in range(6):  # the first two are overwritten
        row = np.full(2, i, dtype=np.float32)
        buffer.add(row, np.full(1, i, dtype=np.float32), float(i), row + 1, i == 5)
    assert len(buffer) == 4 and buffer.position == 2
    assert sorted(buffer.rewards[:, 0].tolist()) == [2.0, 3.0, 4.0, 5.0]
    batch = buffer.sample(64)
    assert isinstance(batch, ReplayBatch) and batch.observations.shape == (64, 2)
    torch.testing.assert_close(batch.next_observations, batch.observations + 1)
    torch.testing.assert_close(batch.terminated[:, 0], (batch.rewards[:, 0] == 5.0).float())
    again = ReplayBuffer(4, 2, 1, np.random.default_rng(0))
    again.load_state_dict(buffer.state_dict())
    buffer.rng, again.rng = np.random.default_rng(5), np.random.default_rng(5)
    for ours, theirs in zip(buffer.sample(8), again.sample(8), strict=True):
        torch.testing.assert_close(ours, theirs)


# --- training runs --------------------------------------------------------------------------
def test_a_few_episodes_train_end_to_end(small, tmp_path):
    run = train(small, "noma", quick_config(), tmp_path / "run", progress=False)
    assert run.episodes == 4 and run.steps > 16
    for name in ("scenario.toml", "config.json", LOG_FILE, GREEDY_LOG_FILE, POLICY_FILE):
        assert (tmp_path / "run" / name).exists(), name
    log = read_log(tmp_path / "run")
    assert list(log.columns) == [c for c in LOG_COLUMNS if c != "wall_time_s"]
    assert log["episode"].tolist() == [1, 2, 3, 4]
    assert log["steps"].sum() == run.steps
    # The first episode's 12 slots precede the first update (learning_starts = 16).
    assert log["critic_loss"].isna().tolist() == [True, False, False, False]
    assert read_log(tmp_path / "run", GREEDY_LOG_FILE)["episode"].tolist() == [2, 4]
    saved = torch.load(run.checkpoint_path, weights_only=True)
    assert saved["episodes"] == 4 and saved["steps"] == run.steps
    assert set(saved["agent"]) == {
        "actor",
        "critic",
        "actor_target",
        "critic_target",
        "actor_optimizer",
        "critic_optimizer",
    }
    assert saved["replay_buffer"]["rewards"].shape == (run.steps, 1)
    assert set(saved["rng"]) == {"noise", "replay", "env", "torch"}
    # The greedy policy's plan is judged by evaluate as the episode reported itself.
    episode = greedy_episode(run.agent)
    assert evaluate(small, episode.plan).cost == episode.evaluation.cost


def test_the_same_seed_gives_the_same_log(small, tmp_path):
    config = quick_config(episodes=3)
    for name in ("a", "b"):
        train(small, "tdma", config, tmp_path / name, progress=False)
    train(small, "tdma", dataclasses.replace(config, seed=2), tmp_path / "c", progress=False)
    first, second, other = (read_log(tmp_path / name) for name in "abc")
    assert_same_log(first, second)
    assert not first.equals(other)


class Interrupted(Exception):
    pass


def test_resume_after_an_interruption_continues_the_run(small, tmp_path):
    config = quick_config(episodes=5)
    train(small, "noma", config, tmp_path / "whole", progress=False)

    def interrupt_after_third(row):
        if row["episode"] == 3:
            raise Interrupted

    with pytest.raises(Interrupted):
        train(
            small, "noma", config, tmp_path / "cut", progress=False, callback=interrupt_after_third
        )
    assert len(read_log(tmp_path / "cut")) == 3  # logged past the checkpoint of episode 2
    resumed = train(small, "noma", config, tmp_path / "cut", resume=True, progress=False)
    assert resumed.episodes == 5
    for name in (LOG_FILE, GREEDY_LOG_FILE):
        assert_same_log(read_log(tmp_path / "cut", name), read_log(tmp_path / "whole", name))
    # A finished run can be extended.
    longer = dataclasses.replace(config, episodes=6)
    assert train(small, "noma", longer, tmp_path / "cut", resume=True, progress=False).episodes == 6
    assert read_log(tmp_path / "cut")["episode"].tolist() == [1, 2, 3, 4, 5, 6]


def test_a_twin_critic_run_checkpoints_and_resumes(small, tmp_path):
    config = quick_config(episodes=3, twin_critic=True)
    train(small, "noma", config, tmp_path / "whole", progress=False)
    shorter = dataclasses.replace(config, episodes=2)
    cut = train(small, "noma", shorter, tmp_path / "cut", progress=False)
    assert {"critic2", "critic2_target"} <= set(torch.load(cut.checkpoint_path)["agent"])
    train(small, "noma", config, tmp_path / "cut", resume=True, progress=False)
    for name in (LOG_FILE, GREEDY_LOG_FILE):
        assert_same_log(read_log(tmp_path / "cut", name), read_log(tmp_path / "whole", name))
    single = dataclasses.replace(config, twin_critic=False)
    with pytest.raises(ValueError, match="twin_critic = True, not False"):
        train(small, "noma", single, tmp_path / "cut", resume=True, progress=False)


def test_a_callback_can_stop_a_run_with_a_checkpoint(small, tmp_path):
    run = train(small, "noma", quick_config(), tmp_path, progress=False, callback=lambda r: False)
    assert run.episodes == 1
    assert torch.load(tmp_path / CHECKPOINT_FILE, weights_only=True)["episodes"] == 1


def test_runs_refuse_to_mix(small, tmp_path):
    config = quick_config(episodes=2)
    with pytest.raises(FileNotFoundError, match="resume"):
        train(small, "noma", config, tmp_path, resume=True, progress=False)
    train(small, "noma", config, tmp_path, progress=False)
    with pytest.raises(FileExistsError, match="holds a run"):
        train(small, "noma", config, tmp_path, progress=False)
    with pytest.raises(ValueError, match="tau"):
        train(small, "noma", dataclasses.replace(config, tau=0.5), tmp_path, resume=True)
    with pytest.raises(ValueError, match="scheme"):
        train(small, "tdma", config, tmp_path, resume=True, progress=False)


def test_a_nan_loss_stops_the_run_and_keeps_the_last_checkpoint(small, tmp_path, monkeypatch):
    step = UavMecEnv.step

    def poisoned_step(self, action):
        observation, reward, terminated, truncated, info = step(self, action)
        episode = (tmp_path / LOG_FILE).exists() and len(pd.read_csv(tmp_path / LOG_FILE))
        return observation, np.nan if episode >= 2 else reward, terminated, truncated, info

    monkeypatch.setattr(UavMecEnv, "step", poisoned_step)
    with pytest.raises(TrainingDivergedError, match=r"episode 3: critic loss nan.*keeps episode 2"):
        train(small, "noma", quick_config(), tmp_path, progress=False)
    assert torch.load(tmp_path / CHECKPOINT_FILE, weights_only=True)["episodes"] == 2
    assert len(pd.read_csv(tmp_path / LOG_FILE)) == 2


# --- the trained agent ----------------------------------------------------------------------
def test_load_agent_from_a_policy_a_checkpoint_or_a_run(small, tmp_path):
    run = train(small, "tdma", quick_config(episodes=2), tmp_path, progress=False)
    plans = [greedy_plan(load_agent(p)) for p in (tmp_path, run.policy_path, run.checkpoint_path)]
    for plan in plans[1:]:
        assert_array_equal(plan.positions_m, plans[0].positions_m)
    agent = load_agent(tmp_path)
    assert (agent.scheme, agent.episodes, agent.scenario) == ("tdma", 2, small)
    with pytest.raises(ValueError, match="trained for K = 2 users"):
        greedy_plan(agent, dataclasses.replace(small, num_users=1, users_xy_m=((1.0, 1.0),)))
    with pytest.raises(ValueError, match="scenario and scheme"):
        greedy_plan(DDPGAgent(17, 7, DDPGConfig()))
    with pytest.raises(ValueError, match=r"log\.csv is not a uavmec DDPG checkpoint"):
        load_agent(tmp_path / "log.csv")
    torch.save({"format": 99}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match=r"other\.pt is not a uavmec DDPG checkpoint"):
        load_agent(tmp_path / "other.pt")


def test_the_best_policy_is_the_cheapest_feasible_greedy_checkpoint(small, tmp_path):
    config = quick_config(episodes=12, checkpoint_every=1, max_slots=40)
    run = train(small, "noma", config, tmp_path, progress=False)
    greedy = read_log(tmp_path, GREEDY_LOG_FILE)
    feasible = greedy[
        (greedy["unfinished_bits"] == 0.0) & (greedy.filter(like="violations_") == 0).all(axis=1)
    ]
    assert len(feasible) >= 2  # under the layer every greedy plan is feasible
    cheapest = feasible.loc[feasible["cost"].idxmin()]
    best = load_agent(tmp_path, best=True)
    assert best.episodes == cheapest["episode"]
    assert greedy_episode(best).evaluation.cost == cheapest["cost"]
    assert drl.best_greedy_cost(greedy.to_dict("records")) == cheapest["cost"]
    # The last checkpoint's greedy plan is the run's last row, and never cheaper than the best.
    assert greedy_episode(run.agent).evaluation.cost == greedy["cost"].iloc[-1] >= cheapest["cost"]


def test_a_resumed_run_keeps_the_best_policy_it_had_not_copied(small, tmp_path):
    """Stopped between logging a new best greedy plan and copying its policy: resuming copies it."""
    config = quick_config(episodes=4, checkpoint_every=1, max_slots=40)
    train(small, "noma", config, tmp_path / "whole", progress=False)
    greedy = read_log(tmp_path / "whole", GREEDY_LOG_FILE)
    best_episode = int(greedy.loc[greedy["cost"].idxmin(), "episode"])

    def stop_at_best(row):
        if row["episode"] == best_episode:
            raise Interrupted

    with pytest.raises(Interrupted):
        train(small, "noma", config, tmp_path / "cut", progress=False, callback=stop_at_best)
    (tmp_path / "cut" / drl.BEST_POLICY_FILE).unlink()  # as if stopped before the copy
    train(small, "noma", config, tmp_path / "cut", resume=True, progress=False)
    kept = load_agent(tmp_path / "cut", best=True)
    assert kept.episodes == best_episode
    assert_array_equal(
        greedy_plan(kept).positions_m,
        greedy_plan(load_agent(tmp_path / "whole", best=True)).positions_m,
    )


def test_load_agent_best_names_a_run_without_one(small, tmp_path):
    config = quick_config(episodes=2, shield="none")
    train(small, "noma", config, tmp_path, progress=False)
    (tmp_path / drl.BEST_POLICY_FILE).unlink(missing_ok=True)
    with pytest.raises(FileNotFoundError, match=r"no best_policy\.pt"):
        load_agent(tmp_path, best=True)


def test_learning_lowers_the_cost_on_a_reduced_problem(small, tmp_path):
    """Three seeds of 50 short episodes: the greedy policy's cost falls below the untrained's."""
    config = DDPGConfig(episodes=50, max_slots=40, checkpoint_every=50)
    initial, trained = [], []
    for seed in (0, 1, 2):
        seeded = dataclasses.replace(config, seed=seed)
        torch.manual_seed(seed)  # as train() seeds the initial networks
        untrained = DDPGAgent(observation_size(2), action_size(2), seeded)
        initial.append(greedy_episode(untrained, small, "noma").evaluation.cost)
        run = train(small, "noma", seeded, tmp_path / str(seed), progress=False)
        trained.append(greedy_episode(run.agent).evaluation.cost)
    assert np.mean(trained) < np.mean(initial), (initial, trained)


# --- the command line -----------------------------------------------------------------------
def test_cli_train_resume_and_rollout(small, tmp_path):
    runner = CliRunner()

    def run(*args):
        return runner.invoke(main, [str(arg) for arg in args])

    scenario_file = tmp_path / "small.toml"
    save_scenario(small, scenario_file)
    out = tmp_path / "run"
    common = ["--scenario", scenario_file, "--out", out, "--threads", "1"]
    first = run("train", *common, "--scheme", "tdma", "--episodes", "1")
    assert first.exit_code == 0, first.output
    assert "trained 1 episodes" in first.output and "cost U_c" in first.output
    again = run("train", "--out", out, "--episodes", "2", "--resume")
    assert again.exit_code == 0, again.output
    assert len(pd.read_csv(out / LOG_FILE)) == 2 and load_agent(out).scheme == "tdma"
    plan_file = tmp_path / "plan.csv"
    rolled = run("rollout", out / POLICY_FILE, "-o", plan_file)
    assert rolled.exit_code == 0, rolled.output
    judged = run("evaluate", plan_file, "--scenario", scenario_file, "--scheme", "tdma", "--json")
    assert f"cost U_c           {json.loads(judged.output)['cost']:.6g}\n" in rolled.output
    missing = run("train", "--out", tmp_path / "none", "--resume")
    assert missing.exit_code == 1 and "no checkpoint.pt" in missing.output
