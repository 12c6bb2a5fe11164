import dataclasses
import json
import re
import warnings

import numpy as np
import pandas as pd
import pytest

from model.evaluate import VIOLATION_KINDS, rollout
from model.plan import Plan
from model.rates import eve_actual_sinr
from model.scenario_file import scenario_to_toml
from studies.grid import Cell, CellResult, Execution, StudyConfigError, prepare_study_dir, run_grid
from studies.security import eavesdropper_positions, insecure_fraction
from studies.tables import format_table, summarize_runs

TIMING = ["solve_time_s", "decision_time_us", "training_time_s"]
QUIET = Execution(progress=False)


def test_cell_key_and_scenario(scenario):
    cell = Cell("sca", "noma", "random-3", 1, (("task_bits", 5e7), ("num_users", 7)))
    assert cell.key == "sca_noma_random-3_seed1_task_bits=50000000.0_num_users=7"
    built = cell.scenario(scenario)
    assert built.num_users == 7 and built.task_bits == 5e7
    assert Cell("sca", "noma").scenario(scenario) == scenario
    with pytest.raises(ValueError, match="needs a random layout"):
        Cell("sca", "noma", "paper", 0, (("num_users", 4),)).scenario(scenario)
    assert Cell.from_record(json.loads(json.dumps(dataclasses.asdict(cell)))) == cell


def test_study_dir_refuses_another_configuration(tmp_path, scenario):
    prepare_study_dir(tmp_path, scenario, {"preset": "quick"})
    prepare_study_dir(tmp_path, scenario, {"preset": "quick"})  # same: fine
    with pytest.raises(StudyConfigError, match="differs in: preset"):
        prepare_study_dir(tmp_path, scenario, {"preset": "default"})


def test_run_grid_skips_finished_cells(tmp_path, scenario):
    calls = []

    def count(cell, config, scenario_toml):
        calls.append(cell.key)
        return CellResult({"value": cell.seed * 2})

    study = prepare_study_dir(tmp_path, scenario, {})
    cells = [Cell("m", "noma", "paper", seed) for seed in range(3)]
    assert run_grid(cells[:2], count, study, {}, QUIET) == [{"value": 0}, {"value": 2}]
    assert run_grid(cells, count, study, {}, QUIET)[2] == {"value": 4}
    assert calls == [c.key for c in cells]  # each cell once


def test_summary_statistics():
    runs = pd.DataFrame(
        {
            "method": ["a"] * 3 + ["b"] * 2,
            "scheme": ["noma"] * 5,
            "cost": [1.0, 2.0, 3.0, 10.0, 10.0],
            "feasible": [True] * 5,
            "violations_speed": [0] * 5,
            **{
                m: [0.0] * 5
                for m in ["energy_J", "delay_s", "unfinished_bits", "uav_energy_J", *TIMING]
            },
        }
    )
    summary = summarize_runs(runs).set_index("method")
    assert summary.loc["a", "cost_mean"] == 2.0
    assert summary.loc["a", "cost_std"] == pytest.approx(1.0)
    # t(0.975, 2) = 4.302652729911275; half width 4.3027 * 1 / sqrt(3)
    assert summary.loc["a", "cost_ci95_low"] == pytest.approx(2.0 - 4.302652729911275 / 3**0.5)
    assert summary.loc["b", "cost_ratio_to_best"] == pytest.approx(5.0)


def test_security_of_secure_and_insecure_plans(scenario):
    from solvers.baselines import fly_and_serve_plan

    positions = eavesdropper_positions(scenario, np.random.default_rng(0), 300)
    assert (np.hypot(*(positions - scenario.eve_centre).T) <= scenario.eve_radius_m + 1e-9).all()
    secure = fly_and_serve_plan(scenario, "noma")
    count, fraction, worst = insecure_fraction(scenario, secure, "noma", positions)
    assert count > 0 and fraction == 0.0 and worst == 0.0
    # Everyone at full power from above the centroid: the model flags U2-U5 as insecure, and at
    # actual positions of E many of those transmissions are indeed below the threshold.
    slots = 4
    centre = np.append(scenario.users_xy.mean(axis=0), 100.0)
    path = np.vstack([scenario.uav_start, np.linspace(scenario.uav_start, centre, slots + 1)[1:]])
    loud = Plan(path, np.full((slots, 5), 0.1), np.zeros((slots, 5)))
    count, fraction, worst = insecure_fraction(scenario, loud, "noma", positions)
    # The same counts one position and one transmission at a time, E's rate written out:
    # B log2(1 + SINR_E) at the actual position, against R^sec_min.
    sent_rate = rollout(scenario, loud, "noma").flows.rate_at_uav_bps
    below = np.zeros(len(positions), dtype=int)
    for i, eve_xy in enumerate(positions):
        for n in range(slots):
            sinr = eve_actual_sinr(scenario, eve_xy, loud.tx_power_w[n])
            for k in range(5):
                at_eve = scenario.bandwidth_hz * np.log2(1.0 + sinr[k])
                below[i] += sent_rate[n, k] - at_eve < scenario.min_secrecy_rate_bps
    assert count == 20 and below.sum() > 0 and below.max() < count  # neither none nor all
    assert fraction == pytest.approx(below.sum() / (count * len(positions)), rel=1e-12)
    assert worst == pytest.approx(below.max() / count, rel=1e-12)


def test_a_method_without_a_plan_is_a_row_not_a_crash(scenario):
    # No user can be secure anywhere and local computing outlasts the UAV: SCA/BCD finds no
    # start. The study keeps the cell as a result with the reason.
    from studies.methods import run_cell

    cell = Cell("sca", "noma", "paper", 0, (("min_secrecy_rate_bps", 5e7),))
    result = run_cell(cell, {}, scenario_to_toml(scenario))
    row = result.row
    assert "user 1" in row["no_plan"] and "(ratesec)" in row["no_plan"]
    assert row["feasible"] is False and np.isnan(row["cost"]) and np.isnan(row["violations_speed"])
    assert "plan.csv" not in result.files and row["solve_time_s"] >= 0.0
    runs = pd.DataFrame(
        [
            row,
            {**row, "no_plan": "", "cost": 3.0, "feasible": True}
            | {f"violations_{kind}": 0 for kind in VIOLATION_KINDS},
        ]
    )
    summary = summarize_runs(runs).iloc[0]
    assert summary["no_plan_runs"] == 1 and summary["feasible_runs"] == 1
    assert summary["cost_mean"] == 3.0 and summary["violation_slots_mean"] == 0.0
    assert "1 of 2 run(s) found no plan" in format_table(summarize_runs(runs))


def test_a_runs_csv_where_every_method_found_a_plan_is_summarised_without_warnings(tmp_path):
    # Its no_plan column is empty in every row, which pandas reads back as float NaN.
    path = tmp_path / "runs.csv"
    pd.DataFrame({"method": ["a"], "scheme": ["noma"], "no_plan": [""]}).to_csv(path, index=False)
    runs = pd.read_csv(path).assign(
        layout="paper",
        seed=0,
        cost=2.0,
        feasible=True,
        **{m: 0.0 for m in ["energy_J", "delay_s", "unfinished_bits", "uav_energy_J", *TIMING]},
        **{f"violations_{kind}": 0 for kind in VIOLATION_KINDS},
    )
    assert runs["no_plan"].isna().all()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert summarize_runs(runs).iloc[0]["no_plan_runs"] == 0


def test_a_method_whose_dependency_is_missing_is_refused_up_front(tmp_path, monkeypatch):
    from studies import methods
    from studies.compare import run_compare
    from studies.figures import run_figure

    missing = dataclasses.replace(methods.METHODS["td3"], dependency="no_such_module_here")
    monkeypatch.setitem(methods._REGISTRY, "td3", missing)
    reason = "no_such_module_here is not installed (pip install 'uavmec[peers]')"
    message = re.escape(f"method td3 cannot run: {reason}")
    with pytest.raises(ValueError, match=message):
        run_figure("weights", tmp_path / "w", preset="quick", methods=["td3"], execution=QUIET)
    assert not (tmp_path / "w").exists()
    with pytest.raises(ValueError, match=message):
        run_compare(tmp_path / "c", preset="quick", methods=["local", "td3"], execution=QUIET)
    assert not (tmp_path / "c").exists()
    # compare's default list skips it with a line saying so (all but local and td3 left out,
    # both in the group of td3)
    for name, spec in list(methods.METHODS.items()):
        kept = name in ("local", "td3")
        changed = dataclasses.replace(spec, in_compare=kept, trains_in_cell=True)
        monkeypatch.setitem(methods._REGISTRY, name, changed)
    lines = []
    runs, _ = run_compare(tmp_path / "c", preset="quick", group="from-scratch", execution=QUIET,
                          echo=lines.append)  # fmt: skip
    assert lines[0] == f"skipping td3: {reason}"
    assert set(runs["method"]) == {"local"}


def test_an_empty_method_list_is_refused():
    from studies.presets import method_settings

    with pytest.raises(ValueError, match="methods: none given; allowed: local"):
        method_settings("quick", [])


def test_security_of_a_directory_without_plans_is_refused(tmp_path, scenario):
    from studies.security import run_security

    prepare_study_dir(tmp_path, scenario, {})  # a study dir whose cells have not run
    with pytest.raises(ValueError, match="holds no finished cell with a plan"):
        run_security(tmp_path, echo=lambda *_: None)
    assert not (tmp_path / "security.csv").exists()
