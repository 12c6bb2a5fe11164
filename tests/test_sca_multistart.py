"""SCA/BCD from several starts: the serial start, the bound's ranked orders, the cheapest kept."""

import dataclasses
import itertools

import numpy as np
import pytest

from model.evaluate import evaluate
from model.scenario import Scenario, with_random_users
from solvers.baselines import InfeasiblePlanError, serial_plan, shared_hover_plan
from solvers.bound import RANKED_ORDERS, lower_bound
from solvers.sca import SCASettings, optimize

SMALL = dataclasses.replace(with_random_users(Scenario(), 11, 2), task_bits=3e7)
THREE = dataclasses.replace(with_random_users(Scenario(), 23, 3), task_bits=2e7)


@pytest.mark.parametrize("seed", [None, 1, 2, 3])
def test_serial_plans_of_the_bounds_orders_are_feasible(seed):
    scenario = Scenario() if seed is None else with_random_users(Scenario(), seed)
    bound = lower_bound(scenario, "noma", cell_m=10.0, layer_m=5.0)
    plan = serial_plan(scenario, bound.order, "noma")
    evaluation = evaluate(scenario, plan, "noma")
    assert evaluation.feasible
    assert evaluation.cost >= bound.value
    # One transmitter per slot in NOMA: nobody interferes with the user served.
    assert ((plan.tx_power_w > 0.0).sum(axis=1) <= 1).all()


def test_a_serial_plan_serves_in_its_order():
    order = (2, 1, 3)
    plan = serial_plan(THREE, order, "noma", lead_slots=0)
    first_slot = [int(np.flatnonzero(plan.tx_power_w[:, user - 1] > 0)[0]) for user in order]
    assert first_slot == sorted(first_slot)


def test_a_serial_plan_refuses_an_order_that_is_not_a_permutation():
    with pytest.raises(ValueError, match=r"order = \(1, 1, 2\); allowed: each of the users 1 .. 3"):
        serial_plan(THREE, (1, 1, 2))


def test_a_serial_plan_that_breaks_the_budget_is_refused():
    starved = dataclasses.replace(Scenario(), uav_energy_budget_j=3000.0)
    with pytest.raises(InfeasiblePlanError, match="serial"):
        serial_plan(starved, (1, 2, 3, 4, 5), "noma")


def test_the_bound_ranks_its_own_order_first():
    bound = lower_bound(Scenario(), "noma", cell_m=10.0, layer_m=5.0)
    ranked = bound.ranked_orders
    assert ranked[0] == bound.order
    assert len(ranked) == RANKED_ORDERS == len(set(ranked))
    assert set(ranked) <= set(itertools.permutations(range(1, 6)))
    assert bound.to_dict()["ranked_orders"][0] == list(bound.order)


@pytest.mark.parametrize("scheme", ["noma", "tdma"])
def test_several_starts_keep_the_cheapest_and_never_cost_more_than_a_start(scheme):
    settings = SCASettings(max_iter=2, starts=3)
    result = optimize(THREE, scheme, settings)
    assert result.evaluation.feasible
    tried = [outcome for outcome in result.starts if outcome.cost == outcome.cost]  # not NaN
    assert len(result.starts) >= 2 and tried
    assert result.cost == min(outcome.cost for outcome in tried)
    assert result.cost <= min(outcome.start_cost for outcome in tried)
    assert result.start_method == min(tried, key=lambda outcome: outcome.cost).method
    assert all(outcome.cost <= outcome.start_cost for outcome in tried)
    bound = lower_bound(THREE, scheme)
    assert all(outcome.cost >= bound.value for outcome in tried)
    # The same settings and seed give the same result, in this process or in two workers.
    again = optimize(THREE, scheme, settings, workers=2)
    assert again.cost == result.cost
    np.testing.assert_array_equal(again.plan.positions_m, result.plan.positions_m)
    assert [o.cost for o in again.starts] == [o.cost for o in result.starts]


def test_a_given_start_runs_beside_the_others():
    given = shared_hover_plan(SMALL, "noma")
    result = optimize(SMALL, "noma", SCASettings(max_iter=1, starts=2), start=given)
    assert [outcome.method for outcome in result.starts][-1] == "given plan"
    assert result.cost <= evaluate(SMALL, given, "noma").cost
    single = optimize(SMALL, "noma", SCASettings(max_iter=1), start=given)
    assert single.starts == ()  # one start: the single path, as before
    assert result.cost <= single.cost


def test_starts_are_checked():
    with pytest.raises(ValueError, match="starts = 0 must be >= 1"):
        SCASettings(starts=0)
