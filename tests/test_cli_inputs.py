"""Inputs that used to end in a traceback or a wrong file, and outputs replaced together.

Issue 22, items 7 and 9: a scenario nested thousands deep, a TOML date quoted as Python's
repr, huge input files parsed before they are refused, ``-o newdir/sub/`` writing a file named
``sub``, and Ctrl-C between ``optimize``'s plan and its history.
"""

import errno

import pytest

import model.plan
import solvers.sca.records
from model.atomic import atomic_paths
from model.scenario import Scenario
from model.scenario_file import MAX_SCENARIO_FILE_BYTES, save_scenario

# The `run` fixture (conftest.py) catches exceptions here: the tests read how a refusal ended.
CLI_CATCHES_EXCEPTIONS = True


def refused(result, *words):
    assert result.exit_code in (1, 2), result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    assert "Traceback" not in result.output
    for word in words:
        assert word in result.output, result.output


def small_scenario(tmp_path):
    path = tmp_path / "small.toml"
    save_scenario(
        Scenario(num_users=2, users_xy_m=((240.0, 260.0), (260.0, 240.0))), path, overwrite=True
    )
    return path


def test_a_scenario_nested_thousands_deep_is_a_message(run, tmp_path):
    path = tmp_path / "nested.toml"
    path.write_text("a = " + "[" * 50_000 + "]" * 50_000 + "\n")
    refused(run("scenario", "show", "--scenario", path), str(path), "nested too deeply")


def test_a_toml_date_is_quoted_as_the_file_wrote_it(run, tmp_path):
    path = tmp_path / "date.toml"
    path.write_text("[uav]\nmax_speed_mps = 1979-05-27\n")
    result = run("scenario", "show", "--scenario", path)
    refused(result, "max_speed_mps", "1979-05-27", "is not a number")
    assert "datetime" not in result.output


def test_a_huge_scenario_file_is_refused_by_its_size(run, tmp_path):
    path = tmp_path / "huge.toml"
    path.write_text("# " + "x" * MAX_SCENARIO_FILE_BYTES + "\n")
    refused(run("scenario", "show", "--scenario", path), str(path), "too large", "bytes")


def test_a_huge_plan_file_is_refused_by_its_size(run, tmp_path, monkeypatch):
    plan = tmp_path / "plan.csv"
    assert run("baseline", "local", "-o", plan).exit_code == 0
    monkeypatch.setattr(model.plan, "MAX_PLAN_FILE_BYTES", plan.stat().st_size - 1)
    refused(run("evaluate", plan), str(plan), "too large for a plan file")


def test_an_output_file_ending_in_a_slash_is_refused(run, tmp_path):
    target = tmp_path / "newdir" / "sub"
    refused(run("baseline", "local", "-o", f"{target}/"), "ends in '/'", "-o")
    assert not target.exists() and not target.parent.exists()


def test_outputs_written_together_are_replaced_together(tmp_path):
    first, second = tmp_path / "a.csv", tmp_path / "b.csv"
    first.write_text("old a")
    second.write_text("old b")
    with pytest.raises(KeyboardInterrupt), atomic_paths(first, second) as (one, two):
        one.write_text("new a")
        two.write_text("new b")
        raise KeyboardInterrupt
    assert (first.read_text(), second.read_text()) == ("old a", "old b")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv", "b.csv"]  # no temporary
    with atomic_paths(first, second) as (one, two):
        one.write_text("new a")
        two.write_text("new b")
    assert (first.read_text(), second.read_text()) == ("new a", "new b")


def test_a_full_disk_names_the_files_being_written(tmp_path):
    first, second = tmp_path / "a.csv", tmp_path / "b.csv"
    with pytest.raises(OSError) as caught, atomic_paths(first, second) as (one, _):
        one.write_text("a")
        raise OSError(errno.ENOSPC, "No space left on device")  # as a write() says it
    assert caught.value.filename == f"{first} or {second}"
    assert not first.exists() and not second.exists()


@pytest.mark.parametrize(
    "failure", [KeyboardInterrupt, lambda: OSError(errno.ENOSPC, "No space left on device")]
)
def test_optimize_replaces_its_plan_and_history_together(run, tmp_path, monkeypatch, failure):
    scenario = small_scenario(tmp_path)
    plan, history = tmp_path / "plan.csv", tmp_path / "history.csv"
    plan.write_text("the plan of an earlier run\n")
    history.write_text("its history\n")

    def interrupted(self, path):
        raise failure()

    monkeypatch.setattr(solvers.sca.records.SCAResult, "write_history", interrupted)
    result = run(
        "optimize", "--scenario", scenario, "--max-iter", "1", "-o", plan, "--history", history
    )
    assert result.exit_code != 0
    assert "Traceback" not in result.output
    if failure is not KeyboardInterrupt:
        refused(result, f"cannot write {history}", "No space left on device")
    assert plan.read_text() == "the plan of an earlier run\n"
    assert history.read_text() == "its history\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["history.csv", "plan.csv", "small.toml"]
