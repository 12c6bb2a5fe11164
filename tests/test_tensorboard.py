"""TensorBoard curves of a training run (`uavmec train --tensorboard`, the optional extra)."""

import csv
import importlib.util
import sys

import pytest
from click.testing import CliRunner

from drl import DDPGConfig, train
from drl.runs import GREEDY_LOG_FILE, LOG_FILE
from drl.tensorboard_log import INSTALL_HINT
from model.scenario_file import save_scenario
from uavmec.cli import main

pytestmark = pytest.mark.usefixtures("one_torch_thread")

needs_tensorboard = pytest.mark.skipif(
    importlib.util.find_spec("tensorboard") is None,
    reason='the tensorboard package is not installed (pip install -e ".[tensorboard]")',
)


def invoke(*args):
    return CliRunner().invoke(main, [str(arg) for arg in args])


def rows(path):
    with open(path, newline="") as handle:
        return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in csv.DictReader(handle)]


def scalars(log_dir) -> dict:
    """{tag: [(step, value), ...]} of the event files in `log_dir`."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(log_dir))
    events.Reload()
    return {
        tag: [(event.step, event.value) for event in events.Scalars(tag)]
        for tag in events.Tags()["scalars"]
    }


@needs_tensorboard
def test_cli_train_writes_tensorboard_scalars(small, tmp_path):
    scenario_file = tmp_path / "small.toml"
    save_scenario(small, scenario_file)
    out, board = tmp_path / "run", tmp_path / "board"
    result = invoke("train", "--scenario", scenario_file, "--out", out, "--episodes", "1",
                    "--threads", "1", "--tensorboard", board)  # fmt: skip
    assert result.exit_code == 0, result.output
    assert list(board.glob("events.out.tfevents.*"))
    found = scalars(board)
    (row,) = rows(out / LOG_FILE)
    for column in ("return", "cost", "energy_j", "delay_s", "noise_scale"):
        assert found[f"train/{column}"] == [(1, pytest.approx(float(row[column])))], column
    assert found["train/violations"][0][0] == 1
    (greedy,) = rows(out / GREEDY_LOG_FILE)
    assert found["greedy/cost"] == [(1, pytest.approx(float(greedy["cost"])))]


@needs_tensorboard
def test_tensorboard_changes_nothing_of_the_run(small, tmp_path):
    config = DDPGConfig(episodes=3, max_slots=12, checkpoint_every=2, learning_starts=16, seed=2)
    plain = train(small, "noma", config, tmp_path / "plain", progress=False)
    logged = train(small, "noma", config, tmp_path / "logged", progress=False,
                   tensorboard=tmp_path / "board")  # fmt: skip
    assert (plain.episodes, plain.steps) == (logged.episodes, logged.steps)
    for name in (LOG_FILE, GREEDY_LOG_FILE):
        assert rows(plain.out_dir / name) == rows(logged.out_dir / name)
    found = scalars(tmp_path / "board")
    updated = [int(row["episode"]) for row in rows(plain.log_path) if row["critic_loss"] != ""]
    assert updated and [step for step, _ in found["train/critic_loss"]] == updated
    assert [step for step, _ in found["train/return"]] == [1, 2, 3]
    assert [step for step, _ in found["greedy/cost"]] == [2, 3]  # the checkpoints


def test_tensorboard_without_the_package_names_the_extra(small, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)  # its import fails
    scenario_file = tmp_path / "small.toml"
    save_scenario(small, scenario_file)
    out = tmp_path / "run"
    result = invoke("train", "--scenario", scenario_file, "--out", out, "--episodes", "1",
                    "--tensorboard", tmp_path / "board")  # fmt: skip
    assert result.exit_code == 1, result.output
    assert INSTALL_HINT in result.output and "tensorboard" in result.output
    assert not out.exists() and not (tmp_path / "board").exists()  # refused before training
    finetune = invoke("general", "finetune", "--out", out, "--episodes", "1",
                      "--tensorboard", tmp_path / "board")  # fmt: skip
    assert finetune.exit_code == 1 and INSTALL_HINT in finetune.output
    with pytest.raises(ImportError, match="tensorboard"):
        train(small, "noma", DDPGConfig(episodes=1), out, tensorboard=tmp_path / "board")
    assert not out.exists()
