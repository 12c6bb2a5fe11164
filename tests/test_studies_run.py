"""The studies end to end: the quick presets, resume after a real kill, and the backends."""

import signal
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from model.evaluate import VIOLATION_KINDS
from studies.compare import PRESETS, compare_cells, compare_methods, run_compare
from studies.figures import FIGURES, run_figure
from studies.grid import Cell, Execution, prepare_study_dir, run_grid
from studies.methods import run_cell
from studies.presets import method_settings
from studies.security import run_security

TIMING = ["solve_time_s", "decision_time_us", "training_time_s"]
QUIET = Execution(progress=False)
RUN_COLUMNS = [
    "method",
    "scheme",
    "layout",
    "seed",
    "cost",
    "energy_J",
    "delay_s",
    "unfinished_bits",
    "uav_energy_J",
    *(f"violations_{kind}" for kind in VIOLATION_KINDS),
    *TIMING,
    "no_plan",
]


@pytest.fixture(scope="module")
def quick_compare(tmp_path_factory):
    """The quick compare of both groups: the main table and the learners from scratch."""
    out = tmp_path_factory.mktemp("compare")
    main, summary = run_compare(out, preset="quick", execution=QUIET, echo=lambda *_: None)
    scratch = tmp_path_factory.mktemp("from-scratch")
    learners, _ = run_compare(scratch, preset="quick", group="from-scratch", execution=QUIET,
                              echo=lambda *_: None)  # fmt: skip
    return out, main, summary, scratch, learners


def test_quick_compare_tables(quick_compare):
    out, main, summary, scratch, learners = quick_compare
    written = pd.read_csv(out / "runs.csv")
    assert len(written) == len(main) and len(pd.read_csv(out / "summary.csv")) == len(summary)
    assert set(RUN_COLUMNS) <= set(written.columns)
    assert set(written["method"]) == set(compare_methods())
    trained = pd.read_csv(scratch / "runs.csv")
    assert set(trained["method"]) == set(compare_methods("from-scratch"))
    assert len(trained) == len(learners)
    written = pd.concat([written, trained], ignore_index=True)
    # the on-policy peer runs in the quick compare: 2 schemes x 2 layouts, its 200 steps
    ppo = written[written["method"] == "ppo"]
    assert len(ppo) == 4 and (ppo["num_slots"] > 0).all() and ppo["no_plan"].isna().all()
    assert set(written["layout"]) == {"paper", "random-0"}
    table = pd.read_csv(out / "summary.csv")
    for column in (
        "cost_mean",
        "cost_std",
        "cost_ci95_low",
        "cost_ci95_high",
        "cost_ratio_to_best",
        "feasible_runs",
    ):
        assert column in table.columns
    assert (out / "scenario.toml").exists() and (out / "config.json").exists()
    # every SCA plan is feasible and beats all-local, as the optimiser promises
    sca = written[written["method"] == "sca"]
    assert sca["feasible"].all()
    assert (sca["cost"] < written.loc[written["method"] == "local", "cost"].min()).all()
    # every learner trains and acts under the safety layer: each of its plans is feasible
    shielded = written[written["method"].isin(["ddpg", "ddpg+sca", "td3", "sac", "ppo"])]
    assert len(shielded) == 5 * 4 and shielded["feasible"].all()
    # ddpg+sca polishes the very plan ddpg hands over (same seed, same training): never dearer
    keys = ["scheme", "layout", "seed"]
    ddpg = written[written["method"] == "ddpg"].set_index(keys)["cost"]
    polished = written[written["method"] == "ddpg+sca"].set_index(keys)["cost"]
    assert (polished <= ddpg.loc[polished.index]).all()
    # the paper's unshielded agent is kept, infeasible as the paper trains it
    paper = written[written["method"] == "ddpg-paper-shipped"]
    assert len(paper) == 6 and not paper["feasible"].any()


def test_security_of_the_quick_compare(quick_compare):
    out, runs, *_ = quick_compare
    table = run_security(out, samples=200, echo=lambda *_: None)
    # every run with a plan (a shipped policy not trained yet is a no_plan row)
    assert len(table) == int((runs["no_plan"].fillna("") == "").sum())
    secure = table[table["model_secrecy_violations"] == 0]
    assert len(secure) > 0 and (secure["insecure_fraction"] == 0.0).all()
    assert (out / "security.csv").exists()


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_every_figure_writes_csv_and_png(tmp_path, name):
    table = run_figure(name, tmp_path / name, preset="quick", execution=QUIET, echo=lambda *_: None)
    assert len(table) > 0
    assert (tmp_path / name / f"{name}.csv").stat().st_size > 0
    png = (tmp_path / name / f"{name}.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_scale_quick(tmp_path):
    from studies.scale import run_scale

    runs = run_scale(tmp_path, preset="quick", execution=QUIET, echo=lambda *_: None)
    assert set(runs["num_users"].dropna()) == {2, 4}
    assert (tmp_path / "scale.png").exists() and (tmp_path / "scale.csv").exists()


# The study's own CLI, run with a cell function that SIGKILLs its process when the cell after
# `argv[1]` finished ones starts: the kill lands at the same cell on every machine, however fast.
_KILLED_AFTER = """
import os, signal, sys
import studies.compare
from uavmec.cli import main

limit, real, calls = int(sys.argv[1]), studies.compare.run_cell, []

def run_cell_then_die(cell, config, scenario_toml):
    if len(calls) == limit:
        os.kill(os.getpid(), signal.SIGKILL)
    calls.append(cell)
    return real(cell, config, scenario_toml)

studies.compare.run_cell = run_cell_then_die
sys.argv = ["uavmec", *sys.argv[2:]]
main()
"""


def test_a_killed_study_resumes_without_recomputing(tmp_path):
    out = tmp_path / "study"
    arguments = ["study", "compare", "--preset", "quick", "--out", str(out), "--workers", "1"]
    total = len(compare_cells(PRESETS["quick"]))
    done_before_kill = total // 2
    killed = subprocess.run(
        [sys.executable, "-c", _KILLED_AFTER, str(done_before_kill), *arguments],
        capture_output=True,
        text=True,
    )
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    cells = out / "cells"
    finished = {p: p.stat().st_mtime_ns for p in cells.glob("*.json")}
    assert len(finished) == done_before_kill
    assert not (out / "runs.csv").exists()
    again = subprocess.run(
        [sys.executable, "-m", "uavmec.cli", *arguments], capture_output=True, text=True, check=True
    )
    assert f"resuming: {done_before_kill} of {total} cells already done" in (
        again.stdout + again.stderr
    )
    assert {p: p.stat().st_mtime_ns for p in finished} == finished  # untouched
    assert len(list(cells.glob("*.json"))) == total
    assert len(pd.read_csv(out / "runs.csv")) == total


def _grid(study_dir: Path, backend: str, workers: int) -> pd.DataFrame:
    cells = [
        Cell("fly-and-serve", "tdma", "random-1"),
        Cell("sca", "noma", "random-2"),
        Cell("ddpg", "noma", "paper", 3),
        Cell("td3", "tdma", "paper", 1),
    ]
    config = {
        "preset": "quick",
        "methods": method_settings("quick", ["fly-and-serve", "sca", "ddpg", "td3"]),
    }
    from model.scenario import Scenario

    prepare_study_dir(study_dir, Scenario(), config)
    execution = Execution(workers=workers, backend=backend, progress=False)
    rows = run_grid(cells, run_cell, study_dir, config, execution)
    return pd.DataFrame(rows).drop(columns=TIMING)


def test_workers_give_the_same_table(tmp_path):
    assert _grid(tmp_path / "one", "local", 1).equals(_grid(tmp_path / "two", "local", 2))


def test_ray_gives_the_same_table_as_local_workers(tmp_path):
    # Never a skip: the README's test command installs the ray extra, so a missing Ray is a
    # broken install that this test must report (ModuleNotFoundError: ray).
    import ray  # noqa: F401

    local = _grid(tmp_path / "local", "local", 2)
    assert _grid(tmp_path / "ray", "ray", 2).equals(local)
