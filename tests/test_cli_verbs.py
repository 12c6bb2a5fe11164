"""Every `uavmec` verb end to end through the command line, checked against the library.

The verbs other files already run through the CLI are listed in `RUN_ELSEWHERE`; the rest run
here, with the smallest settings they have (``--preset quick``, one worker, the cheap
deterministic methods through ``--methods`` where a verb takes them), and each result is
compared with the library's own call: the plan a baseline writes is the heuristic's plan, the
cost `evaluate` prints is `model.evaluate`'s, a study's rows are the costs of its cells'
scenarios. `test_every_verb_runs_end_to_end_somewhere` keeps the list complete: a verb added to
the CLI fails it until some test runs it.
"""

import dataclasses
import json
from pathlib import Path

import click
import numpy as np
import pandas as pd
import pytest

from model.evaluate import evaluate
from model.plan import Plan
from model.scenario import Scenario, with_random_users
from model.scenario_file import load_scenario, save_scenario
from solvers.baselines import (
    InfeasiblePlanError,
    fly_and_serve_plan,
    local_plan,
    shared_hover_plan,
)
from solvers.bound import lower_bound
from studies.methods import METHODS
from uavmec.cli import main

TESTS = Path(__file__).resolve().parent

# Verbs run end to end by other test files: verb -> (file, test function).
RUN_ELSEWHERE = {
    "scenario new": ("test_cli.py", "test_scenario_new_and_show"),
    "scenario show": ("test_cli.py", "test_scenario_new_and_show"),
    "evaluate": ("test_cli.py", "test_local_baseline_then_evaluate"),
    "study compare": ("test_cli.py", "test_study_compare_runs_a_subset_of_methods"),
    "study tables": ("test_paired.py", "test_study_tables_writes_beside_the_runs_or_into_out"),
    "study profile": ("test_paired.py", "test_study_profile_writes_csv_and_png"),
    "train": ("test_ddpg.py", "test_cli_train_resume_and_rollout"),
    "rollout": ("test_ddpg.py", "test_cli_train_resume_and_rollout"),
    "bound": ("test_bound_studies.py", "test_cli_bound_prints_the_bound_and_its_parts"),
    "optimize": ("test_sca_cli.py", "test_optimize_writes_a_feasible_plan_and_its_history"),
    "dataset build": ("test_general_data.py", "test_cli_builds_a_dataset_and_clones_it"),
    "general train": ("test_general_data.py", "test_cli_builds_a_dataset_and_clones_it"),
    "general finetune": ("test_general_data.py", "test_cli_fine_tunes_a_general_policy"),
    "study generalise": (
        "test_general_data.py",
        "test_generalise_study_judges_the_policy_against_sca_layout_by_layout",
    ),
}
# Verbs run end to end here: verb -> test function of this file.
RUN_HERE = {
    "baseline local": "test_baseline_writes_the_heuristics_plan",
    "baseline fly-and-serve": "test_baseline_writes_the_heuristics_plan",
    "baseline shared-hover": "test_baseline_writes_the_heuristics_plan",
    "study convergence": "test_study_convergence_writes_the_training_logs",
    "study weights": "test_study_weights_costs_are_the_library_costs",
    "study trajectory": "test_study_trajectory_paths_are_the_plans",
    "study data-size": "test_study_data_size_costs_are_the_library_costs",
    "study secrecy": "test_study_secrecy_costs_are_the_library_costs",
    "study scale": "test_study_scale_costs_and_bound_are_the_library_ones",
    "study security": "test_study_security_checks_every_plan_of_a_study",
}
HEURISTICS = {
    "local": lambda scenario, scheme: local_plan(scenario),
    "fly-and-serve": fly_and_serve_plan,
    "shared-hover": shared_hover_plan,
}
QUICK = ["--preset", "quick", "--workers", "1"]  # one worker: the cells run in this process


def cli_verbs(group: click.Group = main, prefix: str = ""):
    """Every command of the CLI that does something, as its words: 'baseline local', ..."""
    for name, command in group.commands.items():
        if isinstance(command, click.Group):
            yield from cli_verbs(command, f"{prefix}{name} ")
        else:
            yield f"{prefix}{name}"


def test_every_verb_runs_end_to_end_somewhere():
    verbs = set(cli_verbs())
    assert verbs <= RUN_ELSEWHERE.keys() | RUN_HERE.keys(), "a verb no test runs"
    for verb in verbs:
        if verb in RUN_HERE:
            assert callable(globals().get(RUN_HERE[verb])), verb
            continue
        file, function = RUN_ELSEWHERE[verb]
        source = (TESTS / file).read_text()
        assert f"def {function}(" in source, (verb, file, function)
        assert f'"{verb.split()[-1]}"' in source, (verb, file)  # the verb's word is invoked


def judged(scenario, method: str, scheme: str):
    """The library's evaluation of a deterministic method's plan ("none": the all-local plan,
    judged as the studies judge it, in NOMA)."""
    judging = "noma" if scheme == "none" else scheme
    return evaluate(scenario, HEURISTICS[method](scenario, judging), judging)


def study_files(out: Path, name: str, scenario: Scenario) -> pd.DataFrame:
    """What every study verb promises in `out`: the scenario and configuration it ran with (the
    quick preset), `<name>.csv` and `<name>.png`; returns the CSV."""
    assert load_scenario(out / "scenario.toml") == scenario
    assert json.loads((out / "config.json").read_text())["preset"] == "quick"
    assert (out / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    return pd.read_csv(out / f"{name}.csv")


# --- baselines ----------------------------------------------------------------------------------
# Random layout 4: every heuristic feasible in both schemes (on layouts 0 and 3 fly-and-serve with
# TDMA runs out of UAV energy, which `test_baseline_refuses_an_infeasible_plan` covers).
@pytest.mark.parametrize("layout", ["paper", "random-4"])
@pytest.mark.parametrize(
    ("verb", "scheme"),
    [
        ("local", None),
        ("fly-and-serve", "noma"),
        ("fly-and-serve", "tdma"),
        ("shared-hover", "noma"),
        ("shared-hover", "tdma"),
    ],
)
def test_baseline_writes_the_heuristics_plan(run, tmp_path, verb, scheme, layout):
    scenario = Scenario() if layout == "paper" else with_random_users(Scenario(), 4)
    options = [] if layout == "paper" else ["--scenario", tmp_path / "s.toml"]
    if options:
        save_scenario(scenario, options[1])
    schemes = [] if scheme is None else ["--scheme", scheme]
    plan_file = tmp_path / "plan.csv"
    result = run("baseline", verb, *options, *schemes, "-o", plan_file)
    assert result.exit_code == 0, result.output
    expected = HEURISTICS[verb](scenario, scheme or "noma")
    assert result.output == f"wrote {plan_file} ({expected.num_slots} slots)\n"
    written = Plan.from_csv(plan_file, scenario)
    for field in ("positions_m", "tx_power_w", "cpu_hz", "uav_serving"):
        assert np.array_equal(getattr(written, field), getattr(expected, field)), field
    # the plan file, judged by the command line, costs what the library says
    judging = scheme or "noma"
    printed = run("evaluate", plan_file, *options, "--scheme", judging, "--json")
    assert printed.exit_code == 0, printed.output
    library = evaluate(scenario, expected, judging)
    assert json.loads(printed.output)["cost"] == library.cost
    assert json.loads(printed.output)["feasible"] == library.feasible
    text = run("evaluate", plan_file, *options, "--scheme", judging).output
    assert f"  cost U_c           {library.cost:.6g}\n" in text


def test_baseline_refusals_name_what_is_wrong(run, tmp_path, scenario):
    plan_file = tmp_path / "plan.csv"
    bad = run("baseline", "shared-hover", "--scheme", "fdma", "-o", plan_file)
    assert bad.exit_code == 2 and "'--scheme'" in bad.output and "fdma" in bad.output
    missing = run("baseline", "shared-hover")
    assert missing.exit_code == 2 and "'-o' / '--output'" in missing.output
    broken = tmp_path / "broken.toml"
    broken.write_text("[users]\nmax_tx_power_w = -1\n")
    for verb in HEURISTICS:
        result = run("baseline", verb, "--scenario", broken, "-o", plan_file)
        assert result.exit_code == 1 and "'max_tx_power_w' = -1.0" in result.output, verb
    # user 5 beside the disk and Z_max lowered: no safe waypoint above it (tests/test_baselines)
    close = dataclasses.replace(
        scenario, users_xy_m=[*scenario.users_xy_m[:4], (290.0, 180.0)], max_altitude_m=110.0
    )
    save_scenario(close, tmp_path / "close.toml")
    result = run(
        "baseline", "fly-and-serve", "--scenario", tmp_path / "close.toml", "-o", plan_file
    )
    assert result.exit_code == 1 and "user 5: hovering above it at 110.0 m" in result.output
    assert not plan_file.exists()


def test_baseline_refuses_an_infeasible_plan(run, tmp_path):
    """Fly-and-serve with TDMA on random layout 0 leaves data when the UAV's energy runs out:
    the verb names the heuristic, the scheme and what breaks, exits 1 and writes nothing."""
    scenario = with_random_users(Scenario(), 0)
    save_scenario(scenario, tmp_path / "s.toml")
    plan_file = tmp_path / "plan.csv"
    result = run(
        "baseline", "fly-and-serve", "--scenario", tmp_path / "s.toml", "--scheme", "tdma",
        "-o", plan_file,
    )  # fmt: skip
    assert result.exit_code == 1 and "Traceback" not in result.output
    message = result.output.removeprefix("Error: ")
    assert message.startswith("fly-and-serve (scheme tdma) found no feasible plan: its plan of ")
    with pytest.raises(InfeasiblePlanError) as refused:
        fly_and_serve_plan(scenario, "tdma")
    assert message == f"{refused.value}\n"  # the library's message, whole
    judged = refused.value.evaluation
    energy = judged.violations["uav_energy"].slots
    assert energy > 0 and f"uav_energy broken in {energy} slot(s)" in message
    left = np.flatnonzero(judged.user_unfinished_bits > 0.0)
    assert left.size > 0
    for user in left:
        assert f"user {user + 1} with {judged.user_unfinished_bits[user]:.4g} bit" in message
    assert not plan_file.exists()


# --- the figure studies -------------------------------------------------------------------------
def test_study_convergence_writes_the_training_logs(run, tmp_path, scenario):
    """The figure's own method (DDPG), at the quick preset: a training log per scheme."""
    out = tmp_path / "convergence"
    result = run("study", "convergence", *QUICK, "--out", out)
    assert result.exit_code == 0, result.output
    assert f"wrote {out / 'convergence.csv'} and {out / 'convergence.png'}" in result.output
    table = study_files(out, "convergence", scenario)
    episodes = METHODS["ddpg"].settings["quick"]["episodes"]
    for scheme in ("noma", "tdma"):
        log = table[table["scheme"] == scheme]
        assert set(log["method"]) == {"ddpg"} and set(log["energy_weight"]) == {0.5}
        assert log["episode"].tolist() == list(range(1, episodes + 1))
        assert np.isfinite(log[["return", "cost"]].to_numpy()).all()
        # the table is the cell's own training log
        cell_log = pd.read_csv(
            out / "cells" / f"ddpg_{scheme}_paper_seed0_energy_weight=0.5.train_log.csv"
        )
        assert log["cost"].tolist() == cell_log["cost"].tolist()


def assert_rows_are_library_costs(table: pd.DataFrame, scenario_of) -> None:
    """Each row's cost, feasibility and slots are the library's for the row's scenario."""
    assert len(table) > 0
    for row in table.itertuples(index=False):
        expected = judged(scenario_of(row), row.method, row.scheme)
        assert row.cost == pytest.approx(expected.cost, rel=1e-12), row
        assert (row.feasible, row.num_slots) == (expected.feasible, expected.num_slots), row


def test_study_weights_costs_are_the_library_costs(run, tmp_path):
    base = with_random_users(Scenario(), 5)  # --scenario reaches every cell
    save_scenario(base, tmp_path / "s.toml")
    out = tmp_path / "weights"
    options = ["--scenario", tmp_path / "s.toml", "--methods", "local,shared-hover"]
    result = run("study", "weights", *QUICK, *options, "--out", out)
    assert result.exit_code == 0, result.output
    table = study_files(out, "weights", base)
    assert sorted(set(zip(table["method"], table["scheme"], strict=True))) == [
        ("local", "none"),
        ("shared-hover", "noma"),
        ("shared-hover", "tdma"),
    ]
    assert sorted(set(table["energy_weight"])) == [0.2, 0.8]
    assert_rows_are_library_costs(
        table, lambda row: dataclasses.replace(base, energy_weight=row.energy_weight)
    )
    assert np.allclose(table["energy_cost"] + table["delay_cost"], table["cost"], rtol=1e-12)


def test_study_data_size_costs_are_the_library_costs(run, tmp_path, scenario):
    out = tmp_path / "data-size"
    result = run("study", "data-size", *QUICK, "--methods", "local,fly-and-serve", "--out", out)
    assert result.exit_code == 0, result.output
    table = study_files(out, "data-size", scenario)
    assert sorted(set(table["task_mbit"])) == [50.0, 100.0]
    assert_rows_are_library_costs(
        table, lambda row: dataclasses.replace(scenario, task_bits=row.task_bits)
    )


def test_study_secrecy_costs_are_the_library_costs(run, tmp_path, scenario):
    out = tmp_path / "secrecy"
    result = run("study", "secrecy", *QUICK, "--methods", "shared-hover", "--out", out)
    assert result.exit_code == 0, result.output
    table = study_files(out, "secrecy", scenario)
    assert len(table) == 4 and set(table["scheme"]) == {"noma"}

    def changed(row):
        return dataclasses.replace(
            scenario, min_secrecy_rate_bps=row.min_secrecy_rate_bps, eve_radius_m=row.eve_radius_m
        )

    assert_rows_are_library_costs(table, changed)


def test_study_trajectory_paths_are_the_plans(run, tmp_path, scenario):
    out = tmp_path / "trajectory"
    methods = "fly-and-serve,shared-hover"
    result = run("study", "trajectory", *QUICK, "--methods", methods, "--out", out)
    assert result.exit_code == 0, result.output
    table = study_files(out, "trajectory", scenario)
    for method in methods.split(","):
        path = table[table["method"] == method]
        assert set(path["scheme"]) == {"noma"}
        expected = HEURISTICS[method](scenario, "noma").positions_m
        assert path["slot"].tolist() == list(range(len(expected)))
        assert np.array_equal(path[["x_m", "y_m", "z_m"]].to_numpy(), expected), method


def test_study_scale_costs_and_bound_are_the_library_ones(run, tmp_path):
    # Two users near the start: the bound of each cell takes a fraction of a second.
    small = Scenario(num_users=2, users_xy_m=((10.0, 250.0), (60.0, 260.0)))
    save_scenario(small, tmp_path / "small.toml")
    out = tmp_path / "scale"
    options = ["--scenario", tmp_path / "small.toml", "--methods", "shared-hover"]
    result = run("study", "scale", *QUICK, *options, "--out", out)
    assert result.exit_code == 0, result.output
    assert f"wrote {out / 'scale.csv'} and {out / 'scale.png'}" in result.output
    table = study_files(out, "scale", small)
    users = table.dropna(subset=["num_users"])
    budgets = table.dropna(subset=["uav_energy_budget_j"])
    assert users["num_users"].tolist() == [2, 4] and set(users["layout"]) == {"random-0"}
    assert budgets["uav_energy_budget_j"].tolist() == [15e3, 20e3]

    def cell_scenario(row):
        if row.layout == "random-0":
            return with_random_users(small, 0, int(row.num_users))
        return dataclasses.replace(small, uav_energy_budget_j=row.uav_energy_budget_j)

    assert_rows_are_library_costs(table, cell_scenario)
    for row in table.itertuples(index=False):
        assert row.lower_bound == lower_bound(cell_scenario(row), "noma").value, row
        assert row.gap_to_bound == pytest.approx(row.cost / row.lower_bound - 1.0), row


def test_study_verbs_refuse_a_bad_scenario_before_any_work(run, tmp_path):
    broken = tmp_path / "broken.toml"
    broken.write_text("[security]\neve_radius_m = -1.0\n")
    grids = ("compare", "convergence", "weights", "trajectory", "data-size", "secrecy", "scale")
    for verb in grids:
        out = tmp_path / verb
        result = run("study", verb, *QUICK, "--scenario", broken, "--out", out)
        assert result.exit_code == 1 and "'eve_radius_m' = -1.0" in result.output, verb
        assert not out.exists(), verb
        unknown = run("study", verb, "--preset", "huge", "--out", out)
        assert unknown.exit_code == 2 and "'--preset'" in unknown.output, verb


# --- security -----------------------------------------------------------------------------------
def test_study_security_checks_every_plan_of_a_study(run, tmp_path, scenario):
    study = tmp_path / "secrecy"
    made = run("study", "secrecy", *QUICK, "--methods", "shared-hover", "--out", study)
    assert made.exit_code == 0, made.output
    out = tmp_path / "security"
    result = run("study", "security", "--study", study, "--samples", 50, "--out", out)
    assert result.exit_code == 0, result.output
    assert f"wrote {out / 'security.csv'}" in result.output
    table = pd.read_csv(out / "security.csv")
    runs = pd.read_csv(study / "secrecy.csv")
    keys = ["min_secrecy_rate_bps", "eve_radius_m"]
    assert sorted(map(tuple, table[keys].to_numpy())) == sorted(map(tuple, runs[keys].to_numpy()))
    assert (table["eve_positions"] >= 50).all() and (table["transmissions"] > 0).all()
    # every plan the model calls secure stays secure wherever in its disk E is
    assert (table["model_secrecy_violations"] == 0).all()
    assert (table["insecure_fraction"] == 0.0).all()
    missing = run("study", "security", "--study", tmp_path / "none")
    assert missing.exit_code == 1 and "is not a study directory" in missing.output
