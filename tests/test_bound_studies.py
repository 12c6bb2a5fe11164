"""The lower bound where users meet it: `uavmec bound`, and the gap columns of the studies."""

import json

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from model.scenario import Scenario
from model.scenario_file import save_scenario
from solvers.bound import lower_bound
from studies.bounds import with_lower_bounds
from studies.compare import PRESETS, compare_cells, run_compare
from studies.tables import format_table, summarize_runs
from uavmec.cli import main

HEURISTICS = ["local", "fly-and-serve", "shared-hover"]


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    """A quick compare of the heuristics (seconds): runs and summary."""
    out = tmp_path_factory.mktemp("compare")
    runs, summary = run_compare(
        out, preset="quick", methods=HEURISTICS, progress=False, echo=lambda *_: None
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
