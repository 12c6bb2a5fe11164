"""`uavmec optimize` (the SCA/BCD optimiser's command)."""

import dataclasses

import pandas as pd
from click.testing import CliRunner

from model.evaluate import evaluate
from model.plan import Plan
from model.scenario import Scenario
from model.scenario_file import save_scenario
from uavmec.cli import main


def test_optimize_writes_a_feasible_plan_and_its_history(tmp_path):
    plan_file, history_file = tmp_path / "plan.csv", tmp_path / "history.csv"
    result = CliRunner().invoke(
        main,
        ["optimize", "-o", str(plan_file), "--history", str(history_file), "--max-iter", "1"],
        catch_exceptions=False,
    )
    assert result.exit_code == 0, result.output
    assert "round 1: cost" in result.output and "worst violation" in result.output
    assert "feasible           yes" in result.output
    scenario = Scenario()
    assert evaluate(scenario, Plan.from_csv(plan_file, scenario)).feasible
    history = pd.read_csv(history_file)
    assert history.iteration.max() == 1 and history.block.iloc[0] == "start"


def test_optimize_names_the_user_that_cannot_be_secure(tmp_path):
    # User 5 at the rim of the eavesdropper's disk, R_min^sec above what it can reach anywhere
    # (the scenario of tests/test_sca_start.py).
    s = Scenario()
    unreachable = dataclasses.replace(
        s, users_xy_m=[*s.users_xy_m[:4], (290.0, 176.0)], min_secrecy_rate_bps=10.4e6
    )
    scenario_file = tmp_path / "unreachable.toml"
    save_scenario(unreachable, scenario_file)
    result = CliRunner().invoke(
        main,
        ["optimize", "--scenario", str(scenario_file), "-o", str(tmp_path / "plan.csv")],
    )
    assert result.exit_code == 1
    assert "user 5: its secrecy rate cannot reach" in result.output
    assert not (tmp_path / "plan.csv").exists()
