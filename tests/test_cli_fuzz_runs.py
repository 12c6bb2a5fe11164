"""The CLI fuzz test, grown to the studies and training (issue 22): a finished study's runs.csv,
cell files, config and scenario, and a training run's checkpoint, policy, settings, log and lock,
each corrupted the way a careful but unlucky user would (hand edits, a cut-short copy, garbage,
an empty file, a line lost), then the study verbs and the training commands run on them.

Whatever the damage, a command exits 0, 1 or 2 with a message, never a traceback; a command that
reads a study or a run changes none of its inputs and, when it fails, leaves no partial output;
and a study resumed over a damaged cell recomputes it: its table ends as the undamaged study's,
so no corrupted result is ever counted.
"""

import dataclasses
import shutil

import pandas as pd
import pytest
import torch
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drl import DDPGConfig, train
from model.scenario import Scenario
from uavmec.cli import main

STUDY_METHODS = "local,fly-and-serve"
KEY = ["method", "scheme", "layout", "seed"]
FUZZ = settings(
    max_examples=30,
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


def invoke(*args):
    result = CliRunner().invoke(main, [str(a) for a in args])
    assert result.exit_code in (0, 1, 2), (args, result.output, result.exception)
    assert result.exception is None or isinstance(result.exception, SystemExit), (
        args,
        repr(result.exception),
    )
    assert "Traceback" not in result.output, (args, result.output)
    return result


@st.composite
def damage(draw, content: bytes) -> bytes:
    """`content` damaged one way: emptied, cut short, garbage, a cell's value replaced, a line
    dropped or doubled, a byte that is not UTF-8."""
    kind = draw(st.sampled_from(["empty", "cut", "garbage", "value", "drop", "double", "utf8"]))
    if kind == "empty":
        return b""
    if kind == "cut":
        return content[: draw(st.integers(0, max(len(content) - 1, 0)))]
    if kind == "garbage":
        return draw(st.binary(min_size=1, max_size=64))
    if kind == "utf8":
        return content + b"\xff\xfe"
    lines = content.split(b"\n")
    row = draw(st.integers(0, max(len(lines) - 2, 0)))
    if kind == "drop":
        del lines[row]
    elif kind == "double":
        lines.insert(row, lines[row])
    else:
        cells = lines[row].split(b",")
        cells[draw(st.integers(0, len(cells) - 1))] = draw(
            st.sampled_from([b"maybe", b"inf", b"nan", b"", b"-1", b"1e308", b"{not json"])
        )
        lines[row] = b",".join(cells)
    return b"\n".join(lines)


# --- a finished study ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study") / "compare"
    result = invoke(
        "study", "compare", "--preset", "quick", "--methods", STUDY_METHODS, "--workers", "1",
        "--out", out,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    return out


def study_files(study) -> list[str]:
    names = ["runs.csv", "config.json", "scenario.toml"]
    return names + sorted(f"cells/{p.name}" for p in (study / "cells").iterdir())


def costs(runs_csv) -> pd.Series:
    runs = pd.read_csv(runs_csv)
    return runs.set_index(KEY)["cost"].sort_index()


READ_VERBS = {
    "tables": (
        ["study", "tables", "--reps", "100"],
        {"summary.csv", "normalised.csv", "paired.csv"},
    ),
    "profile": (["study", "profile"], {"profile.csv", "profile.png"}),
    "security": (["study", "security", "--samples", "20"], {"security.csv"}),
}


@FUZZ
@given(data=st.data(), verb=st.sampled_from([*READ_VERBS, "compare"]))
def test_the_study_verbs_answer_every_damaged_study(
    study, tmp_path_factory, tree_bytes, data, verb
):
    root = tmp_path_factory.mktemp("fuzz") / "compare"
    shutil.copytree(study, root)
    target = data.draw(st.sampled_from(study_files(study)), label="file")
    path = root / target
    path.write_bytes(data.draw(damage(path.read_bytes()), label="damage"))
    before = tree_bytes(root)
    if verb == "compare":
        result = invoke(
            "study", "compare", "--preset", "quick", "--methods", STUDY_METHODS,
            "--workers", "1", "--out", root,
        )  # fmt: skip
        if result.exit_code == 0:
            # A damaged cell was recomputed, never counted: the table is the undamaged one's.
            pd.testing.assert_series_equal(costs(root / "runs.csv"), costs(study / "runs.csv"))
        return
    arguments, outputs = READ_VERBS[verb]
    result = invoke(*arguments, "--study", root)
    after = tree_bytes(root)
    changed = {name for name in set(before) | set(after) if before.get(name) != after.get(name)}
    if result.exit_code == 0:
        assert changed <= outputs, (changed, result.output)
    else:
        assert changed == set(), (changed, result.output)


def test_a_damaged_runs_csv_is_never_counted(study, tmp_path, tree_bytes):
    """The issue's cases by hand: a feasible flag reading `maybe`, a row cut short, an inf
    cost: each is refused naming runs.csv, not tabulated."""
    original = (study / "runs.csv").read_text()
    header, first, *rest = original.splitlines()
    columns = header.split(",")
    cells = first.split(",")

    def replaced(column, value):
        at = columns.index(column)
        return cells[:at] + [value] + cells[at + 1 :]

    damaged = {
        "maybe": replaced("feasible", "maybe"),
        "cut": cells[:3],
        "inf": replaced("cost", "inf"),
    }
    for name, row in damaged.items():
        root = tmp_path / name
        shutil.copytree(study, root)
        (root / "runs.csv").write_text("\n".join([header, ",".join(row), *rest]) + "\n")
        before = tree_bytes(root)
        result = invoke("study", "tables", "--reps", "100", "--study", root)
        assert result.exit_code != 0, (name, result.output)
        assert "runs.csv" in result.output, (name, result.output)
        assert tree_bytes(root) == before


# --- a training run -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    scenario = dataclasses.replace(
        Scenario(), num_users=2, users_xy_m=((150.0, 250.0), (130.0, 300.0)), task_bits=5e7
    )
    config = DDPGConfig(episodes=1, max_slots=8, checkpoint_every=1, learning_starts=8, seed=1)
    out = tmp_path_factory.mktemp("trained") / "run"
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        train(scenario, "noma", config, out, progress=False)
    finally:
        torch.set_num_threads(threads)
    return out


RUN_FILES = ["checkpoint.pt", "policy.pt", "config.json", "scenario.toml", "log.csv", "greedy.csv"]


@FUZZ
@given(
    data=st.data(),
    target=st.sampled_from(RUN_FILES),
    verb=st.sampled_from(["rollout", "resume", "train-again", "study-there"]),
)
def test_the_training_commands_answer_every_damaged_run(
    trained, tmp_path_factory, tree_bytes, data, target, verb
):
    base = tmp_path_factory.mktemp("fuzz")
    root = base / "run"
    shutil.copytree(trained, root)
    path = root / target
    path.write_bytes(data.draw(damage(path.read_bytes()), label="damage"))
    before = tree_bytes(root)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        if verb == "rollout":
            plan = base / "plan.csv"
            result = invoke("rollout", root, "-o", plan)
            assert tree_bytes(root) == before
            assert plan.exists() == (result.exit_code == 0), result.output
            return
        if verb == "resume":
            result = invoke("train", "--resume", "--out", root, "--episodes", "2", "--threads", "1")
        elif verb == "train-again":
            result = invoke("train", "--out", root, "--episodes", "1", "--threads", "1")
            assert result.exit_code != 0, result.output  # an existing run needs --resume/--force
        else:
            result = invoke("study", "compare", "--preset", "quick", "--methods", "local",
                            "--out", root)  # fmt: skip
            assert result.exit_code != 0, result.output  # a training run is no study
    finally:
        torch.set_num_threads(threads)
    if result.exit_code != 0:
        assert tree_bytes(root) == before, result.output


def test_a_resumed_run_refuses_an_edited_settings_file(trained, tmp_path, tree_bytes):
    root = tmp_path / "run"
    shutil.copytree(trained, root)
    (root / "config.json").write_text("{not json")
    before = tree_bytes(root)
    result = invoke("train", "--resume", "--out", root, "--episodes", "2", "--threads", "1")
    assert result.exit_code != 0 and "config.json" in result.output, result.output
    assert tree_bytes(root) == before
