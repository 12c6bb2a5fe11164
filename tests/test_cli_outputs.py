"""The CLI never replaces one of its inputs, refuses an unwritable output before working and
reports a write error as a message (issue 12: inputs overwritten, write errors)."""

import os
import stat

import pytest
from click.testing import CliRunner

from uavmec.cli import main


@pytest.fixture
def run():
    runner = CliRunner()

    def invoke(*args):
        result = runner.invoke(main, [str(a) for a in args])
        # a clean refusal is a SystemExit (click's own message), never another exception
        assert result.exception is None or isinstance(result.exception, SystemExit), (
            result.output,
            result.exception,
        )
        assert "Traceback" not in result.output
        return result

    return invoke


@pytest.fixture
def plan(tmp_path, run):
    path = tmp_path / "P.csv"
    assert run("baseline", "local", "-o", path).exit_code == 0
    return path


@pytest.fixture
def scenario_file(tmp_path, run):
    path = tmp_path / "my.toml"
    assert run("scenario", "new", path).exit_code == 0
    return path


@pytest.fixture
def no_solve(monkeypatch):
    """optimize must refuse a bad output before its solve: the solve fails the test."""
    import solvers.sca

    def solve(*args, **kwargs):
        raise AssertionError("the solve started before the outputs were checked")

    monkeypatch.setattr(solvers.sca, "optimize", solve)


def unchanged(*paths):
    """A context that asserts the files' bytes are the same afterwards."""
    before = {p: p.read_bytes() for p in paths}

    class Check:
        def __enter__(self):
            return self

        def __exit__(self, *exc):
            for p, content in before.items():
                assert p.read_bytes() == content, f"{p} was changed"

    return Check()


def refused(result, *words):
    assert result.exit_code not in (0, None), result.output
    lines = [line for line in result.output.splitlines() if line.startswith("Error")]
    assert len(lines) == 1, result.output
    for word in words:
        assert word in result.output, (word, result.output)


# --- an output that is an input -------------------------------------------------------------
def test_evaluate_refuses_to_write_the_per_slot_table_over_the_plan(run, plan, scenario_file):
    with unchanged(plan, scenario_file):
        refused(run("evaluate", plan, "--per-slot", plan), "--per-slot", str(plan))
        os.chdir(plan.parent)
        try:
            refused(run("evaluate", "P.csv", "--per-slot", "./P.csv"), "--per-slot")
        finally:
            os.chdir("/")
        refused(
            run("evaluate", plan, "--scenario", scenario_file, "--per-slot", scenario_file),
            "--per-slot",
            str(scenario_file),
        )


def test_baseline_refuses_to_write_the_plan_over_its_scenario(run, scenario_file, tmp_path):
    link = tmp_path / "link.toml"
    link.symlink_to(scenario_file)
    with unchanged(scenario_file):
        for verb in ("local", "fly-and-serve", "shared-hover"):
            refused(
                run("baseline", verb, "--scenario", scenario_file, "-o", scenario_file),
                "-o",
                str(scenario_file),
            )
        refused(run("baseline", "local", "--scenario", scenario_file, "-o", link), "same file")


def test_optimize_refuses_one_file_for_two_outputs_before_the_solve(
    run, plan, scenario_file, no_solve
):
    with unchanged(plan, scenario_file):
        refused(run("optimize", "-o", plan, "--history", plan), "--history", str(plan))
        refused(run("optimize", "-o", plan, "--start", plan), str(plan))
        refused(run("optimize", "--start", plan, "-o", "x.csv", "--history", plan), "--history")
        refused(run("optimize", "--scenario", scenario_file, "-o", scenario_file), "-o")


def test_rollout_refuses_to_write_the_plan_over_its_policy(run, tmp_path):
    policy = tmp_path / "policy.pt"
    policy.write_bytes(b"not loaded: the output is refused first")
    with unchanged(policy):
        refused(run("rollout", policy, "-o", policy), "-o", "same file", str(policy))


# --- an output that cannot be written --------------------------------------------------------
@pytest.fixture
def afile(tmp_path):
    path = tmp_path / "afile"
    path.write_text("a file, not a directory\n")
    return path


@pytest.fixture
def locked(tmp_path, monkeypatch):
    """A read-only directory (for root, os.access is made to say so)."""
    path = tmp_path / "locked"
    path.mkdir()
    os.chmod(path, 0o555)
    if os.geteuid() == 0:
        real = os.access
        monkeypatch.setattr(
            os, "access", lambda p, m, **k: False if os.fspath(p) == str(path) else real(p, m)
        )
    yield path
    os.chmod(path, 0o755)


def test_unwritable_plan_outputs_are_refused_with_a_message(run, afile, locked, no_solve):
    for command in (("baseline", "local"), ("baseline", "fly-and-serve"), ("optimize",)):
        refused(run(*command, "-o", afile / "p.csv"), "-o", "not a directory")
        refused(run(*command, "-o", ""), "-o", "empty")
        refused(run(*command, "-o", locked / "p.csv"), "-o", "not writable")
    refused(run("optimize", "-o", "p.csv", "--history", afile / "h.csv"), "--history")


def test_unwritable_per_slot_table_is_refused(run, plan, afile, locked):
    refused(run("evaluate", plan, "--per-slot", afile / "s.csv"), "--per-slot", "not a directory")
    refused(run("evaluate", plan, "--per-slot", ""), "--per-slot", "empty")
    refused(run("evaluate", plan, "--per-slot", locked / "s.csv"), "--per-slot", "not writable")


def test_scenario_new_refuses_an_unwritable_file(run, afile, locked):
    refused(run("scenario", "new", afile / "s.toml"), "not a directory")
    refused(run("scenario", "new", ""), "empty")
    refused(run("scenario", "new", locked / "s.toml"), "not writable")


def test_train_and_study_refuse_an_unwritable_directory(run, afile, locked):
    refused(run("train", "--episodes", 1, "--out", afile / "run"), "--out", "not a directory")
    refused(run("train", "--episodes", 1, "--out", locked / "run"), "--out", "not writable")
    cheap = ("--preset", "quick", "--workers", 1, "--methods", "local")
    refused(run("study", "compare", *cheap, "--out", afile / "d"), "--out", "not a directory")
    refused(run("study", "compare", *cheap, "--out", locked / "d"), "--out", "not writable")
    refused(run("study", "security", "--out", afile / "d"), "--out", "not a directory")


# --- a write that fails ----------------------------------------------------------------------
def test_a_failed_write_is_a_message_naming_the_path(run, plan, tmp_path, make_device):
    full = make_device(tmp_path, "full", 7)
    result = run("baseline", "local", "-o", full)
    refused(result, str(full), "No space left")
    refused(run("evaluate", plan, "--per-slot", full), str(full))
    assert stat.S_ISCHR(os.stat(full).st_mode)


def test_a_device_output_is_written_not_replaced(run, tmp_path, make_device):
    null = make_device(tmp_path, "null", 3)
    assert run("baseline", "local", "-o", null).exit_code == 0
    assert stat.S_ISCHR(os.stat(null).st_mode)
