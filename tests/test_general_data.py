"""The general policy's expert data, cloning and plans: datasets of a few SCA/BCD rounds and
clones of a few epochs, built once per module (about 25 s)."""

import dataclasses
import json

import pandas as pd
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from drl.general import TRAINING_LAYOUT_SEEDS, CloneConfig, clone, general_environment
from drl.runs import check_policy_fits, greedy_episode, load_agent
from model.evaluate import evaluate
from model.scenario import Scenario, with_random_users
from studies.dataset import build_dataset, load_dataset
from studies.grid import Execution

S = Scenario()
QUIET = Execution(progress=False)


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    """Two tiny datasets (3 layouts, one SCA/BCD round each), one per scheme."""
    root = tmp_path_factory.mktemp("datasets")
    return {
        scheme: build_dataset(
            root / scheme, 3, scheme, max_iter=1, execution=QUIET, echo=lambda _: None
        )
        for scheme in ("noma", "tdma")
    }


@pytest.mark.parametrize("scheme", ["noma", "tdma"])
def test_the_stored_actions_replay_the_expert_plan(datasets, scheme):
    # The documented tolerance: float32 actions (steps within ~1e-5 m, powers rounded up)
    # move a plan's cost by about 1e-9 relative; 1e-6 leaves room and still fails on any
    # mis-scaled decision (one silenced transmission moves it by percent).
    study = datasets[scheme]
    data = load_dataset(study)
    assert data.layouts == 3 and all(seed in TRAINING_LAYOUT_SEEDS for seed in data.layout_seeds)
    for i, seed in enumerate(data.layout_seeds):
        scenario = with_random_users(S, seed)
        env = general_environment(scenario, scheme)
        observation, _ = env.reset()
        rows = data.layout_index == i
        assert_array_equal(data.observations[rows][0], observation)
        for action in data.actions[rows]:
            env.step(action)
        replay = env.episode_evaluation()
        assert replay.feasible
        assert_allclose(replay.cost, data.expert_costs[i], rtol=1e-6)
    manifest = json.loads((study / "dataset.json").read_text())
    assert manifest["sha256"] == data.sha256 and manifest["transitions"] == len(data.actions)


def test_a_dataset_resumes_and_extends_without_solving_again(datasets, tmp_path):
    import shutil

    copy = tmp_path / "noma"
    shutil.copytree(datasets["noma"], copy)
    before = load_dataset(copy)
    build_dataset(copy, 4, "noma", max_iter=1, execution=QUIET, echo=lambda _: None)
    after = load_dataset(copy)
    assert after.layouts == 4 and after.layout_seeds[:3] == before.layout_seeds
    assert_array_equal(after.actions[after.layout_index < 3], before.actions)


def test_a_held_out_layout_in_a_dataset_is_refused(datasets, tmp_path):
    import shutil

    copy = tmp_path / "noma"
    shutil.copytree(datasets["noma"], copy)
    first = TRAINING_LAYOUT_SEEDS.start
    for path in (copy / "cells").glob(f"*random-{first}_*"):
        text = path.read_text().replace(f"random-{first}", "random-7")
        path.rename(path.with_name(path.name.replace(f"random-{first}", "random-7")))
        path.with_name(path.name.replace(f"random-{first}", "random-7")).write_text(text)
    with pytest.raises(ValueError, match="layout seed 7 is not a training seed"):
        load_dataset(copy)


@pytest.fixture(scope="module")
def policy_runs(datasets, tmp_path_factory):
    """A small clone per scheme (a few epochs: what matters here is that its plans hold), laid
    out as the shipped ones are: ``<root>/general/<scheme>``."""
    import torch

    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("runs")
    config = CloneConfig(epochs=4, checkpoint_every=2, validation_layouts=1,
                         hidden_sizes=(32, 32))  # fmt: skip
    for scheme, study in datasets.items():
        clone(load_dataset(study), config, root / "general" / scheme, progress=False)
    return root


@pytest.fixture(scope="module")
def policies(policy_runs):
    return {
        scheme: load_agent(policy_runs / "general" / scheme / "best_policy.pt")
        for scheme in ("noma", "tdma")
    }


@pytest.mark.parametrize("scheme", ["noma", "tdma"])
def test_every_plan_of_the_general_policy_is_feasible(policies, scheme):
    agent = policies[scheme]
    for seed in range(6):  # held-out layouts
        scenario = with_random_users(S, seed)
        episode = greedy_episode(agent, scenario, scheme)
        judged = evaluate(scenario, episode.plan, scheme)
        assert judged.feasible, (seed, judged.violations)
        assert judged.cost == episode.evaluation.cost


def test_a_policy_refuses_another_number_of_users_naming_both(policies):
    agent = policies["noma"]
    four = with_random_users(S, 3, num_users=4)
    with pytest.raises(ValueError, match=r"K = 5 users with the 'general' observation .* K = 4"):
        check_policy_fits(agent, four)
    with pytest.raises(ValueError, match="K = 4"):
        greedy_episode(agent, four, "noma")


def test_an_actor_that_is_not_its_observations_is_refused_naming_both():
    # An actor for the paper's observation (23 inputs at K = 5) configured as a general policy:
    # no K gives a general observation of 23 entries; and the paper's own agent on K = 4.
    from drl.ddpg import DDPGConfig
    from drl.networks import make_actor
    from drl.runs import TrainedAgent

    actor = make_actor(23, 13, (8,))
    general = TrainedAgent(actor, DDPGConfig(observation="general"), S, "noma", 0)
    with pytest.raises(ValueError, match="23 inputs, which no number of users gives for the "
                                         "'general' observation"):  # fmt: skip
        check_policy_fits(general, S)
    paper = TrainedAgent(actor, DDPGConfig(), S, "noma", 0)
    check_policy_fits(paper, S)
    with pytest.raises(ValueError, match=r"K = 5 users with the 'paper' observation \(23 inputs\)"):
        check_policy_fits(paper, with_random_users(S, 1, num_users=4))


def test_cloning_resumes_exactly(datasets, tmp_path):
    import torch

    torch.set_num_threads(1)
    data = load_dataset(datasets["tdma"])
    config = CloneConfig(epochs=4, checkpoint_every=2, validation_layouts=1, hidden_sizes=(16,))
    clone(data, config, tmp_path / "whole", progress=False)
    clone(data, config, tmp_path / "part", progress=False, callback=lambda row: False)
    assert len((tmp_path / "part" / "log.csv").read_text().splitlines()) == 2  # stopped at 2
    clone(data, config, tmp_path / "part", progress=False, resume=True)
    import pandas as pd

    logs = [pd.read_csv(tmp_path / run / "log.csv").drop(columns="wall_time_s")
            for run in ("whole", "part")]  # fmt: skip
    pd.testing.assert_frame_equal(*logs)
    actors = [torch.load(tmp_path / run / "policy.pt")["actor"] for run in ("whole", "part")]
    for name in actors[0]:
        assert torch.equal(actors[0][name], actors[1][name])
    with pytest.raises(FileExistsError, match="holds a run"):
        clone(data, config, tmp_path / "whole", progress=False)
    with pytest.raises(ValueError, match="other settings or data"):
        clone(data, dataclasses.replace(config, lr=1e-4), tmp_path / "whole", resume=True,
              progress=False)  # fmt: skip


def test_cli_builds_a_dataset_and_clones_it(run, tmp_path):
    out = tmp_path / "data"
    args = ("dataset", "build", "--layouts", 2, "--scheme", "tdma", "--out", out,
            "--max-iter", 1, "--workers", 1)  # fmt: skip
    result = run(*args)
    assert result.exit_code == 0, result.output
    manifest = json.loads((out / "dataset.json").read_text())
    assert manifest["layouts"] == 2 and manifest["scheme"] == "tdma"
    assert manifest["command"].startswith("uavmec dataset build")
    data = load_dataset(out)
    assert manifest["sha256"] == data.sha256
    run_dir = tmp_path / "policy"
    result = run("general", "train", "--dataset", out, "--out", run_dir, "--epochs", 2)
    # The default keeps 20 layouts to validate on; 2 leave none to fit: refused, named.
    assert result.exit_code != 0 and "leaves none of the dataset's 2 layouts" in result.output
    assert not (run_dir / "policy.pt").exists()
    result = run("general", "train", "--dataset", out, "--out", run_dir, "--epochs", 2,
                 "--validation-layouts", 1)  # fmt: skip
    assert result.exit_code == 0, result.output
    log = pd.read_csv(run_dir / "log.csv")
    assert log["epoch"].tolist() == [2] and log["validation_feasible"].tolist() == ["1/1"]
    agent = load_agent(run_dir / "best_policy.pt")
    assert agent.config.observation == "general" and agent.scheme == "tdma"


def test_generalise_study_judges_the_policy_against_sca_layout_by_layout(
    policy_runs, run, tmp_path, monkeypatch
):
    import studies.methods

    monkeypatch.setattr(studies.methods, "SHIPPED_RUNS", policy_runs)
    out = tmp_path / "generalise"
    result = run("study", "generalise", "--preset", "quick", "--out", out, "--workers", 1)
    assert result.exit_code == 0, result.output
    runs = pd.read_csv(out / "runs.csv")
    # The paper's layout and one held-out layout, four methods, two schemes.
    assert set(runs["layout"]) == {"paper", "random-0"} and len(runs) == 16
    assert runs.loc[runs["method"].str.startswith("general"), "feasible"].all()
    table = pd.read_csv(out / "generalise.csv").set_index(["method", "scheme"])
    for scheme in ("noma", "tdma"):
        mine = runs[(runs["scheme"] == scheme) & (runs["method"] == "general")].set_index("layout")
        sca = runs[(runs["scheme"] == scheme) & (runs["method"] == "sca")].set_index("layout")
        ratio = mine["cost"] / sca["cost"]
        row = table.loc[("general", scheme)]
        assert row["cost_over_sca_mean"] == pytest.approx(ratio.mean(), rel=1e-12)
        assert row["at_or_below_sca"] == pytest.approx((ratio <= 1.0).mean())
        assert table.loc[("sca", scheme), "cost_over_sca_mean"] == 1.0
        assert row["training_time_s"] > 0.0
    assert (out / "generalise.png").stat().st_size > 0
    assert (out / "paired.csv").exists() and (out / "normalised.csv").exists()
    # The study needs its references: without SCA/BCD it is refused before anything runs.
    result = run("study", "generalise", "--preset", "quick", "--out", tmp_path / "no-sca",
                 "--methods", "general,shared-hover")  # fmt: skip
    assert result.exit_code != 0 and "sca missing" in result.output


def test_random_layouts_from_seeds_are_the_seeded_layouts():
    from drl.env import UavMecEnv

    env = UavMecEnv(S, random_layout=True, layout_seeds=range(5, 8))
    seen = set()
    for episode in range(12):
        env.reset(seed=episode)
        assert env.layout_seed in range(5, 8)
        expected = with_random_users(S, env.layout_seed).users_xy_m
        assert_array_equal(env.episode_scenario.users_xy_m, expected)
        seen.add(env.layout_seed)
    assert len(seen) > 1  # drawn, not fixed
    with pytest.raises(ValueError, match="layout_seeds = range"):
        UavMecEnv(S, random_layout=True, layout_seeds=range(3, 3))


def _small_fine_tuning(policy, **changes):
    from drl.general import fine_tuning_config

    settings = {"episodes": 2, "max_slots": 30, "learning_starts": 16, "batch_size": 16,
                "validation_layouts": 2, "checkpoint_every": 1}  # fmt: skip
    return fine_tuning_config(policy, **{**settings, **changes})


def test_fine_tuning_starts_from_the_policy_and_warms_the_critic_first(policy_runs, tmp_path):
    import torch

    from drl import train
    from drl.general import FINE_TUNING_LAYOUT_SEEDS, VALIDATION_LAYOUT_SEEDS

    assert not set(VALIDATION_LAYOUT_SEEDS) & set(FINE_TUNING_LAYOUT_SEEDS[-2000:])
    assert FINE_TUNING_LAYOUT_SEEDS.stop == VALIDATION_LAYOUT_SEEDS.start
    assert FINE_TUNING_LAYOUT_SEEDS.start == TRAINING_LAYOUT_SEEDS.start
    policy = policy_runs / "general" / "noma" / "best_policy.pt"
    initial = load_agent(policy)
    torch.set_num_threads(1)
    # Both episodes warm the critic only: the actor is the policy's, exactly.
    warm = train(None, "noma", _small_fine_tuning(policy, critic_warmup_episodes=2),
                 tmp_path / "warm", progress=False)  # fmt: skip
    for name, tensor in initial.actor.state_dict().items():
        assert torch.equal(warm.agent.actor.state_dict()[name], tensor), name
    target = torch.load(tmp_path / "warm" / "checkpoint.pt", weights_only=True)["agent"]
    for name, tensor in initial.actor.state_dict().items():
        assert torch.equal(target["actor_target"][name], tensor), name
    # One warm-up episode, then the actor learns.
    tuned = train(None, "noma", _small_fine_tuning(policy, critic_warmup_episodes=1),
                  tmp_path / "tuned", progress=False)  # fmt: skip
    changed = [not torch.equal(tuned.agent.actor.state_dict()[n], t)
               for n, t in initial.actor.state_dict().items()]  # fmt: skip
    assert any(changed)
    # The greedy log judges each checkpoint on the validation layouts: their mean cost.
    greedy = pd.read_csv(tmp_path / "tuned" / "greedy.csv")
    agent = load_agent(tmp_path / "tuned" / "policy.pt")
    costs = [greedy_episode(agent, with_random_users(S, seed), "noma").evaluation.cost
             for seed in VALIDATION_LAYOUT_SEEDS[:2]]  # fmt: skip
    assert greedy["cost"].iloc[-1] == pytest.approx(sum(costs) / 2, rel=1e-12)
    assert greedy["end"].iloc[-1] == "done" and greedy["unfinished_bits"].iloc[-1] == 0.0


def test_fine_tuning_refuses_a_policy_of_another_architecture(policy_runs, tmp_path):
    from drl import train

    policy = policy_runs / "general" / "noma" / "best_policy.pt"
    config = _small_fine_tuning(policy, hidden_sizes=(16,))
    with pytest.raises(ValueError, match=r"hidden sizes \(32, 32\); this run's .* \(16,\)"):
        train(None, "noma", config, tmp_path / "other", progress=False)


def test_cli_fine_tunes_a_general_policy(policy_runs, run, tmp_path):
    policy = policy_runs / "general" / "tdma" / "best_policy.pt"
    out = tmp_path / "tuned"
    result = run("general", "finetune", "--policy", policy, "--out", out, "--episodes", 1)
    assert result.exit_code == 0, result.output
    agent = load_agent(out / "policy.pt")
    assert agent.scheme == "tdma" and agent.config.initial_policy == str(policy)
    assert agent.config.random_layout and agent.config.observation == "general"
