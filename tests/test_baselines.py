import dataclasses
import functools
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from model.evaluate import evaluate
from model.plan import PlanError
from model.scenario import Scenario, with_random_users
from model.transition import gains_to_uav, positions_of, slot_rates
from model.units import dbm_to_watt
from solvers.baselines import (
    InfeasiblePlanError,
    NoFeasiblePlanError,
    fly_and_serve_plan,
    local_plan,
    shared_hover_plan,
)


def test_local_plan_shape(scenario):
    plan = local_plan(scenario)
    assert plan.num_slots == 2000 and not plan.uav_serving.any()
    assert (plan.cpu_hz == scenario.max_user_cpu_hz).all() and (plan.tx_power_w == 0).all()


@pytest.mark.parametrize("scheme", ["noma", "tdma"])
def test_default_scenario_is_feasible(scenario, scheme):
    """docs/model.md rule 8: some plan finishes every task with every constraint met."""
    plan = fly_and_serve_plan(scenario, scheme)
    result = evaluate(scenario, plan, scheme)
    assert result.feasible, result.to_dict()
    assert result.uav_energy_j < scenario.uav_energy_budget_j
    assert result.cost < evaluate(scenario, local_plan(scenario)).cost


def test_heuristic_reports_an_unsafe_waypoint(scenario):
    close = dataclasses.replace(
        scenario, users_xy_m=[*scenario.users_xy_m[:4], (290.0, 180.0)], max_altitude_m=110.0
    )
    with pytest.raises(NoFeasiblePlanError, match=r"user 5: hovering above it at 110\.0 m"):
        fly_and_serve_plan(close)


# --- the promise: a feasible plan or NoFeasiblePlanError naming what breaks --------------------
QUIET = dataclasses.replace(Scenario(), noise_at_uav_w=dbm_to_watt(-130.0))


def test_a_quiet_channel_still_serves_the_user_whose_rate_overfills_the_uav_cpu():
    """sigma_S^2 = -130 dBm: user 1 alone at P_max above its waypoint sends more than F_S^max
    computes, so P_max would have it silenced in every slot and never served (the plan hovered
    until the budget broke); at the power that fills the CPU it is served and the plan holds."""
    s = QUIET
    above = np.array([*s.users_xy[0], s.max_altitude_m])  # cruise altitude: Z_max at the defaults
    alone = np.zeros(s.num_users)
    alone[0] = s.max_tx_power_w
    rates = slot_rates(
        s, positions_of(s), gains_to_uav(s, positions_of(s), above), alone, scheme="noma"
    )
    assert rates.secrecy_bps[0] * s.uav_cycles_per_bit > s.max_uav_cpu_hz  # the precondition
    plan = fly_and_serve_plan(s, "noma")
    result = evaluate(s, plan, "noma")
    assert result.feasible, result.to_dict()
    user_1 = plan.tx_power_w[:, 0]
    assert ((user_1 > 0.0) & (user_1 < s.max_tx_power_w)).any()  # served below P_max


@pytest.mark.parametrize(
    ("make", "name"),
    [
        (fly_and_serve_plan, "fly-and-serve"),
        (shared_hover_plan, "shared-hover"),
        (functools.partial(fly_and_serve_plan, loiter=True), "fly-and-serve, loitering"),
    ],
)
@pytest.mark.parametrize("scheme", ["noma", "tdma"])
def test_an_infeasible_plan_is_refused_naming_what_breaks(make, name, scheme):
    """A budget of 3 kJ lasts about 35 slots in hover: data is left and the energy is overspent;
    the refusal names the heuristic, the scheme, each user left and each broken constraint, as
    the model judges the plan it built."""
    s = dataclasses.replace(Scenario(), uav_energy_budget_j=3000.0)
    with pytest.raises(InfeasiblePlanError) as refused:
        make(s, scheme)
    message = str(refused.value)
    judged = evaluate(s, refused.value.plan, scheme)  # judged again, from the plan alone
    assert not judged.feasible and judged.cost == refused.value.evaluation.cost
    assert message.startswith(
        f"{name} (scheme {scheme}) found no feasible plan: its plan of {judged.num_slots} slots "
    )
    left = np.flatnonzero(judged.user_unfinished_bits > 0.0)
    assert left.size > 0
    for user in left:
        assert f"user {user + 1} with {judged.user_unfinished_bits[user]:.4g} bit" in message
    broken = {kind: r.slots for kind, r in judged.violations.items() if r.slots}
    for kind, slots in broken.items():
        assert f"{kind} broken in {slots} slot(s)" in message
    assert f"(UAV energy {judged.uav_energy_j:.6g} J of 3000 J)" in message


def test_the_refusal_survives_pickling():
    """A study's worker process may hand the error on: plan and evaluation come along."""
    s = dataclasses.replace(Scenario(), uav_energy_budget_j=3000.0)
    with pytest.raises(InfeasiblePlanError) as refused:
        shared_hover_plan(s, "noma")
    copy = pickle.loads(pickle.dumps(refused.value))
    assert str(copy) == str(refused.value)
    assert np.array_equal(copy.plan.tx_power_w, refused.value.plan.tx_power_w)
    assert copy.evaluation.cost == refused.value.evaluation.cost


HEURISTICS = {
    "all-local": lambda scenario, scheme: local_plan(scenario),
    "fly-and-serve": fly_and_serve_plan,
    "shared-hover": shared_hover_plan,
}


@settings(max_examples=25, database=None)
@given(
    seed=st.integers(0, 10_000),
    num_users=st.integers(1, 6),
    noise_dbm=st.floats(-140.0, -80.0),
    task_bits=st.floats(1e6, 3e8),
    jammer_power_w=st.floats(0.0, 1.0),
    max_uav_cpu_hz=st.floats(1e9, 3e10),
    uav_energy_budget_j=st.floats(2e3, 3e4),
)
def test_every_heuristic_returns_a_feasible_plan_or_says_why_not(
    seed, num_users, noise_dbm, task_bits, jammer_power_w, max_uav_cpu_hz, uav_energy_budget_j
):
    """Over random layouts, noise, task sizes, jammer powers, CPUs and budgets: a plan that is
    returned is feasible by the model's own judgement, a refusal's plan is indeed infeasible
    (never a silently infeasible plan, never a spurious refusal), and the all-local plan, which
    uses neither the UAV nor the channel, is always returned."""
    s = dataclasses.replace(
        with_random_users(Scenario(), seed, num_users),
        noise_at_uav_w=dbm_to_watt(noise_dbm),
        task_bits=task_bits,
        jammer_power_w=jammer_power_w,
        max_uav_cpu_hz=max_uav_cpu_hz,
        uav_energy_budget_j=uav_energy_budget_j,
    )
    for name, make in HEURISTICS.items():
        for scheme in ("noma", "tdma"):
            try:
                plan = make(s, scheme)
            except InfeasiblePlanError as refused:
                assert name != "all-local", str(refused)
                assert str(refused).startswith(f"{name} (scheme {scheme}) found no feasible")
                assert not evaluate(s, refused.plan, scheme).feasible
                continue
            except NoFeasiblePlanError:  # no plan built at all (a waypoint at the disk, ...)
                assert name != "all-local"
                continue
            result = evaluate(s, plan, scheme)
            assert result.feasible, (name, scheme, result.to_dict())


def test_a_study_cell_reports_a_refused_heuristic_plan_as_infeasible():
    """A study runs the heuristics on every layout: where one refuses its plan (fly-and-serve,
    TDMA, random layout 0) the row reports that plan as the model judges it, infeasible, with
    its violations and data left, as before the heuristics refused; nothing crashes."""
    from model.scenario_file import scenario_to_toml
    from studies.grid import Cell
    from studies.methods import run_cell

    cell = Cell("fly-and-serve", "tdma", layout="random-0")
    result = run_cell(cell, {}, scenario_to_toml(Scenario()))
    with pytest.raises(InfeasiblePlanError) as refused:
        fly_and_serve_plan(with_random_users(Scenario(), 0), "tdma")
    judged = refused.value.evaluation
    assert result.row["feasible"] is False and result.row["no_plan"] == ""
    assert result.row["cost"] == judged.cost and result.row["num_slots"] == judged.num_slots
    assert result.row["violations_uav_energy"] == judged.violations["uav_energy"].slots > 0
    assert result.row["unfinished_bits"] == judged.unfinished_bits > 0.0
    assert "plan.csv" in result.files


def test_a_plan_too_large_to_judge_is_not_handed_over(run, tmp_path, monkeypatch):
    """The promise needs the model's verdict: a plan `evaluate` refuses to judge (here made
    too large by lowering the limit) is a PlanError naming the heuristic, and the verb exits 1
    with it and writes nothing."""
    import model.evaluate

    monkeypatch.setattr(model.evaluate, "MAX_EVALUATION_BYTES", 10**6)
    with pytest.raises(PlanError, match=r"^all-local: its plan of 2000 slots cannot be judged"):
        local_plan(Scenario())
    plan_file = tmp_path / "plan.csv"
    result = run("baseline", "local", "-o", plan_file)
    assert result.exit_code == 1 and "Traceback" not in result.output
    assert result.output.startswith("Error: all-local: its plan of 2000 slots cannot be judged")
    assert "MAX_EVALUATION_BYTES" in result.output and not plan_file.exists()
