"""SCA/BCD from the caller's plan: `optimize(..., start=plan)` and `uavmec optimize --start`."""

import dataclasses
import itertools
import math

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from model.computing import local_bits
from model.evaluate import evaluate
from model.plan import Plan, PlanError
from model.scenario import Scenario, with_random_users
from model.scenario_file import save_scenario
from solvers.baselines import (
    InfeasiblePlanError,
    NoFeasiblePlanError,
    fly_and_serve_plan,
    serial_plan,
    shared_hover_plan,
)
from solvers.sca import SCASettings, optimize
from uavmec.cli import main

# One round: every assertion holds from the start on, and CI time is short.
SETTINGS = SCASettings(max_iter=1)


def infeasible_fly_and_serve(scenario, scheme) -> Plan:
    """The plan fly-and-serve builds and refuses as infeasible (it never returns one)."""
    with pytest.raises(InfeasiblePlanError) as refused:
        fly_and_serve_plan(scenario, scheme)
    return refused.value.plan


def assert_feasible_and_no_costlier(scenario, scheme, start, result):
    judged = evaluate(scenario, result.plan, scheme)  # judged again, from the plan alone
    broken = {kind: r.slots for kind, r in judged.violations.items() if r.slots}
    assert broken == {} and judged.unfinished_bits == 0.0, (broken, judged.unfinished_bits)
    assert judged.cost == result.cost
    start_cost = evaluate(scenario, start, scheme).cost
    assert result.start_cost == start_cost
    assert result.cost <= start_cost
    assert result.start_method == "given plan"
    assert result.history[0].block == "start"
    assert result.history[0].status == "start: given plan"
    best = [record.best_cost for record in result.history]
    assert all(later <= earlier for earlier, later in itertools.pairwise(best))


@pytest.mark.parametrize(
    ("layout_seed", "scheme"), [(None, "noma"), (None, "tdma"), (4, "noma"), (4, "tdma")]
)
def test_a_feasible_start_gives_a_feasible_plan_no_costlier(layout_seed, scheme):
    # Fly-and-serve is feasible on the paper layout and on random layout 4 in both schemes.
    scenario = Scenario() if layout_seed is None else with_random_users(Scenario(), layout_seed)
    start = fly_and_serve_plan(scenario, scheme)
    result = optimize(scenario, scheme, SETTINGS, start=start)
    assert_feasible_and_no_costlier(scenario, scheme, start, result)
    assert result.cost < result.start_cost  # fly-and-serve leaves room on all four


def test_the_heuristics_start_given_runs_the_same_optimisation():
    # On the paper layout the optimiser's own start is shared-hover without the serial start
    # (NOMA), and the serial plan of the bound's order (1, 3, 2, 5, 4) with it.
    scenario = Scenario()
    for settings, plan in (
        (dataclasses.replace(SETTINGS, serial_start=False), shared_hover_plan(scenario, "noma")),
        (SETTINGS, serial_plan(scenario, (1, 3, 2, 5, 4), "noma")),
    ):
        own = optimize(scenario, "noma", settings)
        given = optimize(scenario, "noma", settings, start=plan)
        assert own.start_method == (
            "serial (1, 3, 2, 5, 4)" if settings.serial_start else "shared-hover"
        )
        for field in ("positions_m", "tx_power_w", "cpu_hz", "uav_serving"):
            assert np.array_equal(getattr(own.plan, field), getattr(given.plan, field)), field
        assert own.cost == given.cost and own.start_cost == given.start_cost


def test_an_infeasible_start_is_refused_naming_what_it_breaks():
    # Fly-and-serve with TDMA on random layout 0 runs out of UAV energy with data left.
    scenario = with_random_users(Scenario(), 0)
    start = infeasible_fly_and_serve(scenario, "tdma")
    with pytest.raises(NoFeasiblePlanError) as error:
        optimize(scenario, "tdma", SETTINGS, start=start)
    message = str(error.value)
    assert message.startswith("the start plan is infeasible (237 slots, scheme tdma)")
    assert "user 3 with" in message and "bit unfinished" in message
    assert "uav_energy broken in 6 slot(s)" in message
    assert "SCA/BCD needs a feasible start" in message


def test_an_insecure_start_is_refused_with_its_slot_count():
    scenario = Scenario()
    start = fly_and_serve_plan(scenario, "noma")
    power = start.tx_power_w.copy()
    power[:3] = scenario.max_tx_power_w  # everyone at once while the UAV is still far away
    insecure = evaluate(scenario, start.with_changes(tx_power_w=power), "noma")
    slots = insecure.violations["secrecy"].slots
    assert slots > 0
    with pytest.raises(NoFeasiblePlanError, match=rf"secrecy broken in {slots} slot\(s\)"):
        optimize(scenario, "noma", SETTINGS, start=start.with_changes(tx_power_w=power))


def test_a_start_that_does_not_fit_the_scenario_is_refused():
    scenario = Scenario()
    start = fly_and_serve_plan(scenario, "noma")
    moved = start.positions_m.copy()
    moved[0, 0] += 1.0
    with pytest.raises(PlanError, match="q_S\\(0\\)"):
        optimize(scenario, "noma", SETTINGS, start=start.with_changes(positions_m=moved))


def plan_with_local_tail(scenario, scheme, serving_slots):
    """Shared-hover for `serving_slots` slots, then the UAV gone (uav_serving 0) and every user
    left with data computing at F_max until done; the tail's positions are nonsense on purpose
    (far outside the flight box), which the model does not judge once the UAV has left."""
    head = shared_hover_plan(scenario, scheme)
    m = serving_slots
    cut = head.with_changes(
        positions_m=head.positions_m[: m + 1],
        tx_power_w=head.tx_power_w[:m],
        cpu_hz=head.cpu_hz[:m],
        uav_serving=head.uav_serving[:m],
    )
    left = evaluate(scenario, cut, scheme).user_unfinished_bits
    per_slot = local_bits(scenario.max_user_cpu_hz, scenario.slot_s, scenario.user_cycles_per_bit)
    tail, k = math.ceil(left.max() / per_slot), scenario.num_users
    return Plan(
        positions_m=np.vstack([cut.positions_m, np.tile([5000.0, -3000.0, 1.0], (tail, 1))]),
        tx_power_w=np.vstack([cut.tx_power_w, np.zeros((tail, k))]),
        cpu_hz=np.vstack([cut.cpu_hz, np.full((tail, k), scenario.max_user_cpu_hz)]),
        uav_serving=np.r_[np.ones(m, dtype=bool), np.zeros(tail, dtype=bool)],
    )


# What the polish does with the tail (measured): with NOMA the serving part, polished, finishes
# every task before the UAV leaves, so the tail goes; with TDMA a shorter tail stays.
@pytest.mark.parametrize(("scheme", "early", "tail_kept"), [("noma", 3, False), ("tdma", 6, True)])
def test_a_start_whose_mission_ends_early_is_polished_where_the_uav_serves(
    scheme, early, tail_kept
):
    scenario = Scenario()
    m = shared_hover_plan(scenario, scheme).num_slots - early
    start = plan_with_local_tail(scenario, scheme, m)
    assert evaluate(scenario, start, scheme).feasible and start.num_slots > m + 50
    result = optimize(scenario, scheme, SETTINGS, start=start)
    assert_feasible_and_no_costlier(scenario, scheme, start, result)
    assert result.cost < result.start_cost
    plan = result.plan
    serving = int(plan.uav_serving.sum())
    assert serving <= m  # the mission never grows
    assert not plan.uav_serving[serving:].any()
    # The trajectory moved only q_S(1 .. M); the tail's positions are the start's, and nobody
    # transmits there (nothing sent is received once the UAV has left).
    windows = [r.window_start for r in result.history if r.block == "trajectory"]
    assert windows and max(windows) <= m
    assert np.array_equal(plan.positions_m[m + 1 :], start.positions_m[m + 1 : plan.num_slots + 1])
    assert not plan.tx_power_w[m:].any()
    assert (not plan.uav_serving.all()) == tail_kept
    assert plan.num_slots < start.num_slots


# --- uavmec optimize --start ------------------------------------------------------------------
def test_optimize_start_polishes_the_plan_file(tmp_path):
    scenario = Scenario()
    start = fly_and_serve_plan(scenario, "tdma")
    start_file, plan_file, history_file = (tmp_path / n for n in ("start.csv", "p.csv", "h.csv"))
    start.to_csv(start_file)
    result = CliRunner().invoke(
        main,
        [
            "optimize",
            "--scheme",
            "tdma",
            "--start",
            str(start_file),
            "-o",
            str(plan_file),
            "--history",
            str(history_file),
            "--max-iter",
            "1",
        ],
        catch_exceptions=False,
    )
    assert result.exit_code == 0, result.output
    start_cost = evaluate(scenario, start, "tdma").cost
    assert f"started from {start_file} (cost {start_cost:.6g})" in result.output
    judged = evaluate(scenario, Plan.from_csv(plan_file, scenario), "tdma")
    assert judged.feasible and judged.cost <= start_cost
    history = pd.read_csv(history_file)
    assert history.status.iloc[0] == "start: given plan"


def test_optimize_start_refuses_an_infeasible_plan_file_by_name(tmp_path):
    scenario = with_random_users(Scenario(), 0)
    scenario_file, start_file = tmp_path / "random.toml", tmp_path / "start.csv"
    save_scenario(scenario, scenario_file)
    infeasible_fly_and_serve(scenario, "tdma").to_csv(start_file)
    result = CliRunner().invoke(
        main,
        [
            "optimize",
            "--scenario",
            str(scenario_file),
            "--scheme",
            "tdma",
            "--start",
            str(start_file),
            "-o",
            str(tmp_path / "plan.csv"),
        ],
    )
    assert result.exit_code == 1
    assert f"{start_file}: the start plan is infeasible" in result.output
    assert "uav_energy broken in 6 slot(s)" in result.output
    assert not (tmp_path / "plan.csv").exists()


def test_optimize_start_names_a_malformed_plan_file(tmp_path):
    start_file = tmp_path / "start.csv"
    frame = fly_and_serve_plan(Scenario(), "noma").to_frame().drop(columns="cpu_5_hz")
    frame.to_csv(start_file, index=False)
    result = CliRunner().invoke(
        main, ["optimize", "--start", str(start_file), "-o", str(tmp_path / "plan.csv")]
    )
    assert result.exit_code == 1
    assert f"{start_file}: missing column(s) cpu_5_hz" in result.output


def test_cli_refuses_to_overwrite_its_start_plan(tmp_path):
    from click.testing import CliRunner

    from uavmec.cli import main

    plan = tmp_path / "start.csv"
    shared_hover_plan(Scenario()).to_csv(plan)
    before = plan.read_bytes()
    result = CliRunner().invoke(main, ["optimize", "--start", str(plan), "-o", str(plan)])
    assert result.exit_code == 2 and "--start" in result.output
    assert "it would replace that input" in result.output
    assert plan.read_bytes() == before
