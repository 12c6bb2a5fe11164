import json

import pandas as pd
import pytest

from model.scenario_file import load_scenario


def test_scenario_new_and_show(run, tmp_path, scenario):
    path = tmp_path / "s.toml"
    assert run("scenario", "new", path).exit_code == 0
    assert load_scenario(path) == scenario
    again = run("scenario", "new", path)
    assert again.exit_code == 1 and "exists" in again.output
    shown = run("scenario", "show", "--scenario", path, "--json")
    assert json.loads(shown.output)["max_tx_power_w"] == 0.1
    assert "[security]" in run("scenario", "show").output


def test_scenario_new_random_layout(run, tmp_path):
    path = tmp_path / "r.toml"
    assert run("scenario", "new", path, "--layout-seed", 3, "--users", 7).exit_code == 0
    assert load_scenario(path).num_users == 7


def test_local_baseline_then_evaluate(run, tmp_path):
    plan = tmp_path / "local.csv"
    assert run("baseline", "local", "-o", plan).exit_code == 0
    text = run("evaluate", plan)
    assert text.exit_code == 0 and "cost U_c           500.05" in text.output
    as_json = run("evaluate", plan, "--json", "--per-slot", tmp_path / "slots.csv")
    data = json.loads(as_json.output)
    assert data["cost"] == pytest.approx(500.05) and data["feasible"]
    slots = pd.read_csv(tmp_path / "slots.csv")
    assert len(slots) == 2000 and "violates_secrecy" in slots.columns


def test_fly_and_serve_baseline_is_feasible_from_the_cli(run, tmp_path):
    plan = tmp_path / "fs.csv"
    assert run("baseline", "fly-and-serve", "--scheme", "tdma", "-o", plan).exit_code == 0
    data = json.loads(run("evaluate", plan, "--scheme", "tdma", "--json").output)
    assert data["feasible"] and data["unfinished_bits"] == 0


def test_bad_inputs_give_clean_messages(run, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[users]\nmax_tx_power_w = -1\n")
    result = run("scenario", "show", "--scenario", bad)
    assert result.exit_code == 1
    assert "'max_tx_power_w' = -1.0 is out of range; allowed: (0.0, inf) W" in result.output
    plan = tmp_path / "p.csv"
    plan.write_text("slot,x_m\n0,1\n")
    result = run("evaluate", plan)
    assert result.exit_code == 1 and "no power_<k>_w columns" in result.output
    result = run("evaluate", plan, "--scheme", "fdma")
    assert result.exit_code == 2 and "fdma" in result.output


def test_study_compare_runs_a_subset_of_methods(run, tmp_path):
    out = tmp_path / "compare"
    options = ["--preset", "quick", "--workers", 1, "--out", out]
    result = run("study", "compare", "--methods", "local, fly-and-serve,local", *options)
    assert result.exit_code == 0, result.output
    runs = pd.read_csv(out / "runs.csv")
    assert runs["method"].tolist() == ["local"] * 2 + ["fly-and-serve"] * 4
    assert sorted(json.loads((out / "config.json").read_text())["methods"]) == [
        "fly-and-serve",
        "local",
    ]


@pytest.mark.parametrize("verb", ["compare", "weights", "scale"])
def test_an_unknown_method_lists_the_allowed_ones(run, tmp_path, verb):
    from studies.methods import method_names

    result = run("study", verb, "--methods", "sca,nope", "--out", tmp_path / verb)
    assert result.exit_code == 2
    assert f"unknown method(s) nope; allowed: {', '.join(method_names())}" in " ".join(
        result.output.split()
    )
    assert not (tmp_path / verb).exists()
