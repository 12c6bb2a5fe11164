import dataclasses

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from model.evaluate import VIOLATION_KINDS, evaluate
from model.plan import Plan, PlanError
from model.transition import initial_state, positions_of, slot_transition
from solvers.baselines import local_plan


def test_local_plan_delay_and_energy(scenario):
    result = evaluate(scenario, local_plan(scenario))
    # L_k C_k / F_max = 1e8 * 1000 / 1e8 = 1000 s per user
    assert_allclose(result.user_delay_s, 1000.0)
    # delta phi F^3 per slot over 2000 slots = 1000 s * 1e-28 * 1e24 = 0.1 J per user
    assert_allclose(result.user_energy_j, 0.1)
    assert_allclose(result.cost, (0.5 * 0.5 + 0.5 * 5000.0) / 5)
    assert result.unfinished_bits == 0.0 and result.uav_energy_j == 0.0
    assert result.feasible


def hover_plan(scenario, slots):
    return Plan(
        np.tile(scenario.uav_start, (slots + 1, 1)),
        np.zeros((slots, scenario.num_users)),
        np.full((slots, scenario.num_users), scenario.max_user_cpu_hz),
    )


def test_hover_plan_charges_hover_power_each_slot(scenario):
    result = evaluate(scenario, hover_plan(scenario, 10))
    hover_j = (79.86 + 88.63) * 0.5
    assert_allclose(result.trace.flows.flight_energy_j, hover_j)
    assert_allclose(result.uav_energy_j, 10 * hover_j)
    assert result.uav_computing_energy_j == 0.0
    assert_allclose(result.user_delay_s, 5.0)  # 10 slots with data
    assert result.unfinished_bits == pytest.approx(5 * (1e8 - 10 * 5e4))
    assert not result.feasible


def test_hovering_past_the_budget_breaks_the_energy_constraint(scenario):
    slots = 240  # 240 * 84.245 J = 20218.8 J > 20000 J from slot 238 on
    result = evaluate(scenario, hover_plan(scenario, slots))
    report = result.violations["uav_energy"]
    assert report.slots == slots - 237
    assert report.worst == pytest.approx(slots * 84.245 - 20000)


def random_plan(scenario, rng, slots=120):
    steps = rng.normal(size=(slots, 3))
    steps *= rng.uniform(0, 10, size=(slots, 1)) / np.linalg.norm(steps, axis=1, keepdims=True)
    steps[:, 2] *= 0.2
    positions = scenario.uav_start + np.vstack([np.zeros(3), np.cumsum(steps, axis=0)])
    power = rng.uniform(0, 0.1, (slots, scenario.num_users)) * (rng.uniform(size=(slots, 5)) < 0.6)
    cpu = rng.uniform(0, 1e8, (slots, scenario.num_users))
    return Plan(positions, power, cpu)


@pytest.mark.parametrize("mission", ["served", "ends early", "overruns"])
@pytest.mark.parametrize("scheme", ["noma", "tdma"])
def test_evaluate_is_the_sequential_rollout_to_the_bit(scenario, rng, scheme, mission):
    # Small tasks so that users finish at different slots and the fixed point needs passes.
    small = dataclasses.replace(scenario, task_bits=8e6)
    plan = random_plan(small, rng)
    if mission == "ends early":  # the UAV leaves at slot 70; the users finish locally
        plan = dataclasses.replace(plan, uav_serving=np.arange(plan.num_slots) < 70)
    if mission == "overruns":  # the budget is spent near slot 60 and overrun from then on
        small = dataclasses.replace(small, uav_energy_budget_j=60 * 90.0)
    result = evaluate(small, plan, scheme)
    trace = result.trace
    overrun_slots = int((trace.uav_energy_overrun_j > 0).sum())
    assert overrun_slots > 30 if mission == "overruns" else overrun_slots == 0
    if mission == "ends early":
        offloaded = trace.flows.offloaded_bits
        assert offloaded[:70].sum() > 0 and offloaded[70:].sum() == 0
    # NOMA couples the users through interference, so finishing users change the others' rates;
    # TDMA does not, and its second pass only confirms the first.
    assert trace.passes > 2 if scheme == "noma" else trace.passes == 2
    pos = positions_of(small)
    state = initial_state(small)
    for n in range(plan.num_slots):
        outcome = slot_transition(
            small,
            pos,
            state,
            plan.positions_m[n + 1],
            plan.tx_power_w[n],
            plan.cpu_hz[n],
            plan.uav_serving[n],
            scheme=scheme,
        )
        for name in outcome.flows._fields[:-1]:
            assert_array_equal(getattr(outcome.flows, name), getattr(trace.flows, name)[n], name)
        for kind in outcome.flows.violations._fields:
            assert_array_equal(
                getattr(outcome.flows.violations, kind),
                getattr(trace.flows.violations, kind)[n],
                kind,
            )
        assert_array_equal(outcome.state.remaining_bits, trace.remaining_bits[n + 1])
        assert outcome.state.uav_energy_left_j == trace.uav_energy_left_j[n + 1]
        assert outcome.uav_energy_overrun_j == trace.uav_energy_overrun_j[n]
        state = outcome.state
    assert (trace.remaining_bits[-1] == 0).sum() >= 2


def test_violations_are_counted_per_slot(scenario):
    plan = hover_plan(scenario, 4)
    positions = plan.positions_m.copy()
    positions[2:, 0] += 40.0  # one 40 m jump: 80 m/s in slot 1
    power = plan.tx_power_w.copy()
    power[0, 0] = 0.2  # above P_max
    result = evaluate(scenario, plan.with_changes(positions_m=positions, tx_power_w=power))
    assert result.violations["speed"].slots == 1
    assert result.violations["speed"].worst == pytest.approx(80.0 - 20.0)
    assert result.violations["power"].slots == 1
    assert result.violations["power"].worst == pytest.approx(0.1)
    assert set(result.violations) == set(VIOLATION_KINDS)
    assert result.violation_slots == 2
    as_dict = result.to_dict()
    assert next(iter(as_dict)) == "cost"
    assert as_dict["violations"]["speed"] == {
        "slots": 1,
        "worst": pytest.approx(60.0),
        "unit": "m/s",
    }


def test_per_slot_table(scenario):
    result = evaluate(scenario, hover_plan(scenario, 3))
    table = result.per_slot()
    assert len(table) == 3
    for column in (
        "rate_at_uav_1_bps",
        "secrecy_rate_5_bps",
        "remaining_2_bits",
        "uav_energy_left_j",
        "violates_collision",
        "violates_uav_energy",
        "cost",
    ):
        assert column in table.columns
    assert_allclose(table["remaining_1_bits"], [1e8, 1e8 - 5e4, 1e8 - 1e5])


def test_plan_must_fit_the_scenario(scenario):
    with pytest.raises(PlanError, match="plan has 5 users but the scenario has K = 4"):
        evaluate(
            dataclasses.replace(scenario, num_users=4, users_xy_m=scenario.users_xy[:4]),
            hover_plan(scenario, 2),
        )
    with pytest.raises(ValueError, match="scheme = 'oma'"):
        evaluate(scenario, hover_plan(scenario, 2), "oma")
