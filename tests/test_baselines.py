import dataclasses

import pytest

from model.evaluate import evaluate
from solvers.baselines import NoFeasiblePlanError, fly_and_serve_plan, local_plan


def test_local_plan_shape(scenario):
    plan = local_plan(scenario)
    assert plan.num_slots == 2000 and not plan.uav_serving.any()
    assert (plan.cpu_hz == scenario.max_user_cpu_hz).all() and (plan.tx_power_w == 0).all()


@pytest.mark.parametrize("scheme", ["noma", "tdma"])
def test_default_scenario_is_feasible(scenario, scheme):
    """MODEL.md rule 8: some plan finishes every task with every constraint met."""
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
