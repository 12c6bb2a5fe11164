"""Hostile-but-fair input: every bad value a message, never a NaN, a traceback or a dead end.

Issue 12, items 3-5: non-finite and absurd numbers stopped at the door or refused before they
are spent, short plan rows, undecodable files, negative seeds, a run stopped before its first
checkpoint, a corrupt checkpoint, and the solver fallback chain of the core install.
"""

import dataclasses
import json
import math
import tomllib
from pathlib import Path

import cvxpy as cp
import numpy as np
import pandas as pd
import pytest
import torch

import model.evaluate
from drl import CHECKPOINT_FILE, LOG_FILE, DDPGConfig, train
from drl.runs import read_saved
from model.evaluate import evaluate
from model.plan import Plan, PlanError
from model.scenario import ScenarioError
from model.scenario_file import load_scenario
from solvers.baselines import NoFeasiblePlanError, fly_and_serve_plan, local_plan
from solvers.sca.settings import DEFAULT_SOLVER_ATTEMPTS

ROOT = Path(__file__).resolve().parents[1]


# The `run` fixture (conftest.py) catches exceptions here: the tests read how a refusal ended.
CLI_CATCHES_EXCEPTIONS = True


def _no_traceback(result, code=1):
    assert result.exit_code == code, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    assert "Traceback" not in result.output


def _strict_json(text):
    def refuse(constant):
        raise ValueError(f"non-finite JSON constant {constant}")

    return json.loads(text, parse_constant=refuse)


@pytest.fixture(scope="module")
def served_plan_text(tmp_path_factory, scenario):
    path = tmp_path_factory.mktemp("plans") / "fs.csv"
    fly_and_serve_plan(scenario).to_csv(path)
    return path.read_text()


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def _with_cell(text, row, column, value):
    lines = text.splitlines()
    header = lines[0].split(",")
    cells = lines[row + 1].split(",")
    cells[header.index(column)] = value
    lines[row + 1] = ",".join(cells)
    return "\n".join(lines) + "\n"


# --- 3. non-finite numbers --------------------------------------------------------------------
@pytest.mark.parametrize(
    ("column", "value", "allowed"),
    [
        ("power_1_w", "1e308", "allowed: [-1e+06, 1e+06] W"),
        ("cpu_2_hz", "-1e200", "allowed: [-1e+15, 1e+15] Hz"),
        ("x_m", "1e160", "allowed: [-1e+07, 1e+07] m"),
    ],
)
def test_a_huge_plan_value_is_refused_with_column_row_value_and_range(
    tmp_path, scenario, served_plan_text, column, value, allowed
):
    path = _write(tmp_path, "huge.csv", _with_cell(served_plan_text, 3, column, value))
    with pytest.raises(PlanError) as caught:
        Plan.from_csv(path, scenario)
    message = str(caught.value)
    assert f"column {column} at slot row 3" in message
    assert value in message and allowed in message
    with pytest.raises(PlanError, match="allowed"):
        Plan(np.zeros((2, 3)), np.full((1, 1), 1e308), np.zeros((1, 1)))


def test_a_power_of_1e308_gives_no_nan_from_the_cli(run, tmp_path, served_plan_text):
    path = _write(tmp_path, "huge.csv", _with_cell(served_plan_text, 3, "power_1_w", "1e308"))
    for extra in ((), ("--json",)):
        result = run("evaluate", path, *extra)
        _no_traceback(result)
        assert "nan" not in result.output.lower()
        assert "power_1_w" in result.output


def test_an_evaluation_that_overflows_is_refused_not_reported_as_nan(scenario):
    # A slot of 1e-200 s: one metre in a slot is a speed of 1e200 m/s, whose propulsion power
    # (v^3) overflows; the plan passes the door, the evaluation must not return inf or NaN.
    tiny = dataclasses.replace(scenario, slot_s=1e-200, task_bits=1e-195)
    plan = Plan(
        np.vstack([tiny.uav_start, tiny.uav_start + [1.0, 0.0, 0.0]]),
        np.zeros((1, 5)),
        np.full((1, 5), tiny.max_user_cpu_hz),
    )
    with pytest.raises(PlanError, match=r"not finite.*slot 0"):
        evaluate(tiny, plan)


def test_evaluate_json_is_strict(run, tmp_path):
    plan = tmp_path / "local.csv"
    assert run("baseline", "local", "-o", plan).exit_code == 0
    _strict_json(run("evaluate", plan, "--json").output)
    _strict_json(run("scenario", "show", "--json").output)
    source = (ROOT / "uavmec" / "cli.py").read_text()
    dumps = source.count("json.dumps(")
    assert dumps and source.count("allow_nan=False") >= dumps


# --- 3. short rows ----------------------------------------------------------------------------
def test_a_last_row_cut_short_is_refused_with_its_row_number(tmp_path, scenario, served_plan_text):
    lines = served_plan_text.splitlines()
    last = len(lines) - 2  # the slot of the last row
    lines[-1] = ",".join(lines[-1].split(",")[:4])
    path = _write(tmp_path, "short.csv", "\n".join(lines) + "\n")
    with pytest.raises(PlanError, match=rf"line {last + 2} \(slot row {last}\) has 4 fields"):
        Plan.from_csv(path, scenario)


def test_a_middle_row_cut_short_is_refused_with_its_row_number(
    tmp_path, scenario, served_plan_text
):
    lines = served_plan_text.splitlines()
    lines[5] = ",".join(lines[5].split(",")[:-2])
    path = _write(tmp_path, "short.csv", "\n".join(lines) + "\n")
    with pytest.raises(PlanError, match=r"line 6 \(slot row 4\) has 13 fields; the header has 15"):
        Plan.from_csv(path, scenario)


def test_a_plan_still_reads_with_a_bom_crlf_and_a_blank_last_line(
    tmp_path, scenario, served_plan_text
):
    path = tmp_path / "bom.csv"
    path.write_bytes(b"\xef\xbb\xbf" + served_plan_text.replace("\n", "\r\n").encode() + b"\r\n")
    assert Plan.from_csv(path, scenario).num_slots == len(served_plan_text.splitlines()) - 2


# --- 4. decoding ------------------------------------------------------------------------------
def test_non_utf8_plan_and_scenario_give_a_message(run, tmp_path, scenario, served_plan_text):
    plan = tmp_path / "bad.csv"
    plan.write_bytes(served_plan_text.encode().replace(b"slot,", b"slot\xff,", 1))
    with pytest.raises(PlanError, match=r"bad\.csv.*not UTF-8 text.*byte 4"):
        Plan.from_csv(plan, scenario)
    _no_traceback(run("evaluate", plan))
    toml = tmp_path / "bad.toml"
    toml.write_bytes(b"[system]\nslot_s = 0.5 # \xff\n")
    with pytest.raises(ScenarioError, match=r"bad\.toml.*not UTF-8 text"):
        load_scenario(toml)
    _no_traceback(run("scenario", "show", "--scenario", toml))


def test_a_scenario_file_with_a_bom_is_read(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf[system]\nslot_s = 0.25\n")
    assert load_scenario(path).slot_s == 0.25


# --- 4. absurd sizes --------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"num_users": 1000}, r"'num_users' = 1000 is out of range; allowed: \[1, 100\]"),
        ({"task_bits": 1e300}, r"'task_bits' = 1e\+300 .*at most 200000 slots"),
        ({"task_bits": 1e12}, r"'task_bits' = 1000000000000.0 .*at most 200000 slots"),
        ({"slot_s": 1e9}, r"'slot_s' = 1000000000.0 .*longer than the UAV's whole mission"),
    ],
)
def test_absurd_sizes_are_refused_by_the_scenario(scenario, change, message):
    if "num_users" in change:
        change = change | {"users_xy_m": [(1.0, 1.0)] * change["num_users"]}
    with pytest.raises(ScenarioError, match=message):
        dataclasses.replace(scenario, **change)


def test_the_papers_and_the_studies_scenarios_pass_the_bounds(scenario):
    from model.scenario import with_random_users

    assert with_random_users(scenario, 0, 100).num_users == 100
    for task in (40e6, 120e6, 1e10):
        dataclasses.replace(scenario, task_bits=task)
    for budget in (300.0, 3000.0, 10e3, 30e3):
        dataclasses.replace(scenario, uav_energy_budget_j=budget)


@pytest.mark.parametrize(
    ("section", "key", "value", "verb"),
    [
        ("system", "slot_s", "1e9", "fly-and-serve"),
        ("users", "task_bits", "1e300", "local"),
        ("users", "task_bits", "1e12", "local"),
    ],
)
def test_absurd_scenarios_give_a_message_from_the_baselines(
    run, tmp_path, section, key, value, verb
):
    path = _write(tmp_path, "s.toml", f"[{section}]\n{key} = {value}\n")
    result = run("baseline", verb, "--scenario", path, "-o", tmp_path / "p.csv")
    _no_traceback(result)
    assert key in result.output and not (tmp_path / "p.csv").exists()


def test_a_slot_the_budget_cannot_hover_through_is_no_feasible_plan(scenario):
    # 130 s of hover (168.5 W) is more than the 20 kJ budget, 130 s at the economical speed not.
    long_slots = dataclasses.replace(scenario, slot_s=130.0)
    with pytest.raises(NoFeasiblePlanError, match="slot"):
        fly_and_serve_plan(long_slots)


def test_an_evaluation_too_large_for_memory_is_refused_before_it_starts(scenario, monkeypatch):
    plan = local_plan(scenario)
    monkeypatch.setattr(model.evaluate, "MAX_EVALUATION_BYTES", 10**6)
    with pytest.raises(PlanError, match=r"2000 slots and K = 5 users.*GB"):
        evaluate(scenario, plan)


# --- 4. negative seeds ------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("args", "option"),
    [
        (("scenario", "new", "{tmp}/x.toml", "--layout-seed", "-1"), "--layout-seed"),
        (("train", "--seed", "-1", "--episodes", "1", "--out", "{tmp}/run"), "--seed"),
        (("optimize", "--seed", "-1", "-o", "{tmp}/o.csv"), "--seed"),
    ],
)
def test_a_negative_seed_names_its_option(run, tmp_path, args, option):
    result = run(*(a.format(tmp=tmp_path) for a in args))
    _no_traceback(result, code=2)
    assert f"'{option}'" in result.output and "-1" in result.output
    assert list(tmp_path.iterdir()) == []


# --- 4. training runs -------------------------------------------------------------------------
class Interrupted(Exception):
    pass


def _quick(**changes):
    settings = dict(episodes=2, max_slots=8, checkpoint_every=5, learning_starts=8, seed=1)
    return DDPGConfig(**(settings | changes))


def _interrupt(row):
    raise Interrupted


def test_a_run_stopped_before_its_first_checkpoint_restarts_cleanly(small, tmp_path):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        whole = train(small, "noma", _quick(), tmp_path / "whole", progress=False)
        out = tmp_path / "cut"
        with pytest.raises(Interrupted):
            train(small, "noma", _quick(), out, progress=False, callback=_interrupt)
        assert (out / LOG_FILE).exists() and not (out / CHECKPOINT_FILE).exists()
        # Resuming says exactly what to do ...
        with pytest.raises(FileNotFoundError, match=r"before its first checkpoint.*without"):
            train(small, "noma", _quick(), out, resume=True, progress=False)
        # ... and doing it works: the run starts over and is the uninterrupted run.
        again = train(small, "noma", _quick(), out, progress=False)
    finally:
        torch.set_num_threads(threads)
    assert again.episodes == whole.episodes == 2
    pd.testing.assert_frame_equal(
        pd.read_csv(out / LOG_FILE).drop(columns="wall_time_s"),
        pd.read_csv(whole.log_path).drop(columns="wall_time_s"),
    )


def test_the_cli_resume_of_a_run_without_checkpoint_says_what_to_do(run, small, tmp_path):
    out = tmp_path / "cut"
    with pytest.raises(Interrupted):
        train(small, "noma", _quick(), out, progress=False, callback=_interrupt)
    result = run("train", "--resume", "--out", out)
    _no_traceback(result)
    assert "without --resume" in result.output


@pytest.mark.parametrize(
    "content",
    [np.random.default_rng(0).bytes(3000), b"PK\x03\x04garbage", b""],
    ids=["random", "zip-like", "empty"],
)
def test_a_garbage_checkpoint_is_named_in_the_projects_words(run, tmp_path, content):
    path = tmp_path / "checkpoint.pt"
    path.write_bytes(content)
    with pytest.raises(ValueError) as caught:
        read_saved(path, "cpu")
    message = str(caught.value)
    assert str(path) in message and "not a uavmec DDPG checkpoint" in message
    for torch_words in ("file an issue", "weights_only", "miniz", "pytorch.org"):
        assert torch_words not in message
    result = run("rollout", path, "-o", tmp_path / "p.csv")
    _no_traceback(result)
    assert "file an issue" not in result.output
    assert result.output.count(str(path)) == 1  # the file named once, not twice


# --- 5. the solver chain of the core install --------------------------------------------------
def test_every_fallback_solver_is_a_core_dependency():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    core = {
        dep.split(">")[0].split("=")[0].split("<")[0].strip().lower()
        for dep in project["dependencies"]
    }
    packages = {cp.CLARABEL: "clarabel", cp.ECOS: "ecos", cp.SCS: "scs", cp.OSQP: "osqp"}
    for attempt in DEFAULT_SOLVER_ATTEMPTS:
        assert packages[attempt.solver] in core, f"{attempt.solver} is not a core dependency"
        assert attempt.solver in cp.installed_solvers()


def test_no_evaluation_figure_is_ever_nan(scenario):
    # The figures of a feasible plan are finite (the guard costs nothing where all is well).
    result = evaluate(scenario, fly_and_serve_plan(scenario))
    assert all(math.isfinite(v) for v in (result.cost, result.uav_energy_j, result.energy_j))
    assert np.isfinite(result.per_slot().select_dtypes("number").to_numpy()).all()
