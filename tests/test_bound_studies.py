"""The lower bound where users meet it: `uavmec bound`, and the gap columns of the studies."""

import dataclasses
import json
import math

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from model.scenario import Scenario, with_random_users
from model.scenario_file import save_scenario
from solvers.bound import lower_bound
from studies.bounds import with_lower_bounds
from studies.compare import PRESETS, compare_cells, run_compare
from studies.grid import Execution
from studies.tables import format_table, summarize_runs
from uavmec.cli import main

HEURISTICS = ["local", "fly-and-serve", "shared-hover"]


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    """A quick compare of the heuristics (seconds): runs and summary."""
    out = tmp_path_factory.mktemp("compare")
    runs, summary = run_compare(
        out,
        preset="quick",
        methods=HEURISTICS,
        execution=Execution(progress=False),
        echo=lambda *_: None,
    )
    return out, runs, summary


def test_every_feasible_run_has_its_gap_to_its_own_scenarios_bound(compared):
    out, runs, _ = compared
    written = pd.read_csv(out / "runs.csv")
    assert {"lower_bound", "gap_to_bound"} <= set(written.columns)
    base = Scenario()
    cells = list(dict.fromkeys(compare_cells(PRESETS["quick"], HEURISTICS)))
    for cell, row in zip(cells, runs.itertuples(index=False), strict=True):
        schemes = ("noma", "tdma") if cell.scheme == "none" else (cell.scheme,)
        expected = min(lower_bound(cell.scenario(base), scheme).value for scheme in schemes)
        assert row.lower_bound == expected
        if row.feasible:
            assert row.gap_to_bound == pytest.approx(row.cost / expected - 1.0, rel=1e-12)
            assert row.gap_to_bound >= 0.0  # the bound holds for every feasible plan
        else:
            assert np.isnan(row.gap_to_bound)
    assert runs["feasible"].any() and runs["layout"].nunique() == 2


def test_an_infeasible_run_has_no_gap_and_the_summary_means_the_feasible_ones(compared):
    _, runs, _ = compared
    changed = runs.copy()
    changed.loc[0, "feasible"] = False
    cells = compare_cells(PRESETS["quick"], HEURISTICS)
    regapped = with_lower_bounds(
        changed.drop(columns=["lower_bound", "gap_to_bound"]), cells, Scenario()
    )
    assert np.isnan(regapped.loc[0, "gap_to_bound"])
    summary = summarize_runs(regapped)
    for row in summary.itertuples(index=False):
        members = regapped[(regapped.method == row.method) & (regapped.scheme == row.scheme)]
        gaps = members.loc[members.feasible.astype(bool), "gap_to_bound"]
        if gaps.empty:
            assert np.isnan(row.gap_to_bound_mean)
        else:
            assert row.gap_to_bound_mean == pytest.approx(gaps.mean(), rel=1e-12)
    table = format_table(summary)
    assert table.splitlines()[0].rstrip().endswith("gap")
    assert "%" in table


def test_rows_and_cells_must_match():
    cells = compare_cells(PRESETS["quick"], ["local"])
    runs = pd.DataFrame({"method": ["sca"] * len(set(cells)), "feasible": True, "cost": 1.0})
    with pytest.raises(ValueError, match="row of sca where the cell is local"):
        with_lower_bounds(runs, cells, Scenario())
    with pytest.raises(ValueError, match="1 rows for"):
        with_lower_bounds(runs.iloc[:1], cells, Scenario())


def test_cli_bound_prints_the_bound_and_its_parts(tmp_path):
    small = Scenario(num_users=2, users_xy_m=((10.0, 250.0), (60.0, 260.0)))
    path = tmp_path / "small.toml"
    save_scenario(small, path)
    expected = lower_bound(small, "tdma")
    runner = CliRunner()
    result = runner.invoke(main, ["bound", "--scenario", str(path), "--scheme", "tdma", "--json"])
    assert result.exit_code == 0, result.output
    printed = json.loads(result.output)
    assert printed["lower_bound"] == expected.value
    assert printed["delay_part"] + printed["energy_part"] == pytest.approx(expected.value)
    assert printed["seconds"] > 0.0
    text = runner.invoke(main, ["bound", "--scenario", str(path)])
    assert text.exit_code == 0, text.output
    assert f"lower bound on U_c, scheme noma: {lower_bound(small, 'noma').value:.6g}" in text.output
    assert "delay part" in text.output and "rests on" in text.output
    bad = runner.invoke(main, ["bound", "--scheme", "fdma"])
    assert bad.exit_code != 0 and "fdma" in bad.output


def test_cli_bound_at_large_k_and_where_the_exact_method_refuses(run, tmp_path):
    """K = 22 ended in numpy's _ArrayMemoryError: now the default (auto) method is the relaxed
    one and exits cleanly; --method exact names K and its limit, exit 1, no traceback."""
    path = tmp_path / "k22.toml"
    save_scenario(with_random_users(Scenario(), 0, num_users=22), path)
    printed = json.loads(run("bound", "--scenario", path, "--json").output)
    assert printed["method"] == "relaxed" and printed["order"] == []
    assert printed["lower_bound"] > 0.0 and printed["energy_part"] == 0.0
    text = run("bound", "--scenario", path, "--scheme", "tdma").output
    assert "argument     relaxed, completion order none" in text
    refused = CliRunner().invoke(main, ["bound", "--scenario", str(path), "--method", "exact"])
    assert refused.exit_code == 1 and refused.exception is not None
    assert "num_users = 22 is not allowed; allowed: num_users in [1, 10]" in refused.output
    assert "Traceback" not in refused.output


@pytest.mark.parametrize(
    ("fields", "insecure"),
    [
        ({"min_altitude_m": 1e-7}, ()),  # was `ValueError: cannot convert float NaN to integer`
        ({"eve_altitude_m": 0.0, "users_xy_m": ((290.0, 160.0), (60.0, 260.0))}, (1,)),
    ],
)
def test_cli_bound_with_infinite_gains(run, tmp_path, fields, insecure):
    """A cell touching a user at altitude 0 (tiny Z_min) and a user the eavesdropper can sit
    on: a finite bound, exit 0; the insecure user is named."""
    base = Scenario(num_users=2, users_xy_m=((10.0, 250.0), (60.0, 260.0)))
    path = tmp_path / "edge.toml"
    save_scenario(dataclasses.replace(base, **fields), path)
    printed = json.loads(run("bound", "--scenario", path, "--json").output)
    assert math.isfinite(printed["lower_bound"]) and printed["lower_bound"] > 0.0
    assert printed["insecure_users"] == list(insecure)
    text = run("bound", "--scenario", path).output
    assert ("no secure rate" in text) == bool(insecure)
    if insecure:
        assert text.rstrip().splitlines()[5].endswith("users 1")


def test_cli_bound_with_a_plan_prints_its_certified_gap(tmp_path):
    """`uavmec bound --plan`: a feasible plan's gap is its cost over the bound less 1 (never
    negative); a plan cut short (data left) is infeasible and has no gap."""
    from model.evaluate import evaluate
    from model.plan import Plan
    from solvers.baselines import shared_hover_plan
    from solvers.bound import certified_gap

    small = Scenario(num_users=2, users_xy_m=((10.0, 250.0), (60.0, 260.0)))
    scenario_path = tmp_path / "small.toml"
    save_scenario(small, scenario_path)
    plan = shared_hover_plan(small, "tdma")
    cost = evaluate(small, plan, "tdma").cost
    plan.to_csv(tmp_path / "plan.csv")
    runner = CliRunner()
    args = ["bound", "--scenario", str(scenario_path), "--scheme", "tdma"]
    result = runner.invoke(main, [*args, "--plan", str(tmp_path / "plan.csv"), "--json"])
    assert result.exit_code == 0, result.output
    printed = json.loads(result.output)
    bound = printed["lower_bound"]
    assert printed["plan"]["feasible"] and printed["plan"]["cost"] == cost
    assert printed["plan"]["gap_to_bound"] == pytest.approx(cost / bound - 1.0, rel=1e-12)
    assert printed["plan"]["gap_to_bound"] >= 0.0
    text = runner.invoke(main, [*args, "--plan", str(tmp_path / "plan.csv")]).output
    assert f"certified gap {100.0 * (cost / bound - 1.0):.2f}%" in text

    short = Plan(plan.positions_m[:3], plan.tx_power_w[:2], plan.cpu_hz[:2])
    short.to_csv(tmp_path / "short.csv")
    result = runner.invoke(main, [*args, "--plan", str(tmp_path / "short.csv"), "--json"])
    assert result.exit_code == 0, result.output
    entry = json.loads(result.output)["plan"]
    assert not entry["feasible"] and entry["gap_to_bound"] is None
    assert (
        "infeasible" in runner.invoke(main, [*args, "--plan", str(tmp_path / "short.csv")]).output
    )

    not_a_plan = tmp_path / "nothing.csv"
    not_a_plan.write_text("a,b\n1,2\n")
    refused = runner.invoke(main, [*args, "--plan", str(not_a_plan)])
    assert refused.exit_code == 1 and "nothing.csv" in refused.output
    assert "Traceback" not in refused.output

    assert certified_gap(cost, bound) == pytest.approx(cost / bound - 1.0, rel=1e-12)
    assert math.isnan(certified_gap(cost, 0.0)) and math.isnan(certified_gap(math.inf, bound))
    np.testing.assert_array_equal(np.isnan(certified_gap([1.0, np.nan], [2.0, 2.0])), [False, True])
