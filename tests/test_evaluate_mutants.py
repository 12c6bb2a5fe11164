"""Tests that kill mutants of model/evaluate.py (docs/mutation.md).

The judge's refusals (a rollout too large for memory, figures that are not finite) with the
messages they promise, docs/model.md's rules at their edges (exactly one bit left), and per-user
constraints counted per slot.
"""

import dataclasses
import re
import warnings

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

import model.evaluate
from model.computing import local_bits
from model.evaluate import FIGURES, TABLE_COLUMNS, VIOLATION_KINDS, evaluate, rollout
from model.plan import Plan, PlanError


def _hover(scenario, slots, power=0.0, cpu=0.0):
    k = scenario.num_users
    return Plan(
        np.tile(scenario.uav_start, (slots + 1, 1)),
        np.full((slots, k), power),
        np.full((slots, k), cpu),
    )


def test_the_rollout_is_refused_only_beyond_the_memory_it_may_take(scenario, monkeypatch):
    # About 16 N K^2 + 400 N K bytes (the module docstring); the message gives that estimate
    # and the limit, both in GB, and a plan needing no more than the limit is evaluated.
    plan = _hover(scenario, 2000)
    needed = 16 * 2000 * 5 * 5 + 400 * 2000 * 5  # 4.8 MB
    monkeypatch.setattr(model.evaluate, "MAX_EVALUATION_BYTES", needed - 1)
    message = (
        "a plan of 2000 slots and K = 5 users needs about 0.0048 GB to evaluate, more than the "
        "0.0048 GB allowed (model.evaluate.MAX_EVALUATION_BYTES); fewer slots or users fit"
    )
    with pytest.raises(PlanError, match=f"^{re.escape(message)}$"):
        evaluate(scenario, plan)
    monkeypatch.setattr(model.evaluate, "MAX_EVALUATION_BYTES", 2 * 10**6)
    with pytest.raises(PlanError, match=r"needs about 0\.0048 GB .* than the 0\.002 GB allowed"):
        evaluate(scenario, plan)
    monkeypatch.setattr(model.evaluate, "MAX_EVALUATION_BYTES", needed)
    assert evaluate(scenario, plan).num_slots == 2000


def _refusal(scenario, plan):
    """The PlanError of evaluating `plan`, with numpy's floating-point warnings as errors."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(PlanError) as caught:
            evaluate(scenario, plan)
    return str(caught.value)


def test_an_overflow_is_named_by_its_first_slot_and_quantity(scenario):
    # A slot of 1e-200 s: the 1 m step of slot 2 is a speed of 1e200 m/s, whose propulsion
    # power (v^3) overflows; slots 0 and 1 hover and are finite. The quantity named is the
    # slot's own (its flight energy), not the state it spoils (the UAV's energy left).
    tiny = dataclasses.replace(scenario, slot_s=1e-200, task_bits=1e-195)
    positions = np.vstack([tiny.uav_start] * 3 + [tiny.uav_start + [1.0, 0.0, 0.0]])
    power = np.zeros((3, 5))
    power[2, 1] = 0.05
    cpu = np.zeros((3, 5))
    cpu[2, 3] = 1e6
    message = _refusal(tiny, Plan(positions, power, cpu))
    expected = (
        "the model's flight_energy_j is not finite in slot 2 (the plan's numbers there: "
        "position [0.0, 250.0, 100.0] -> [1.0, 250.0, 100.0] m, powers "
        "[0.0, 0.05, 0.0, 0.0, 0.0] W, CPU [0.0, 0.0, 0.0, 1000000.0, 0.0] Hz): the scenario's "
        "and the plan's values are too extreme for its arithmetic, so the plan cannot be judged"
    )
    assert message == expected


def test_an_energy_left_that_overflows_is_named(scenario):
    # Slots of 1e306 s: each slot's hover energy (1.7e308 J) is finite, the energy left after
    # three of them is not. The first slot where it is not finite is slot 2.
    big = dataclasses.replace(scenario, slot_s=1e306, uav_energy_budget_j=1.7e308)
    message = _refusal(big, _hover(big, 3))
    assert message.startswith("the model's uav_energy_left_j is not finite in slot 2 ")


def test_a_division_by_zero_is_refused_without_a_warning(scenario):
    # The UAV on the ground on top of user 1: distance 0 and an infinite gain from slot 1.
    user = scenario.users_xy[0]
    positions = np.vstack([scenario.uav_start, [*user, 0.0], [*user, 0.0]])
    message = _refusal(scenario, Plan(positions, np.full((2, 5), 0.05), np.zeros((2, 5))))
    assert re.match(r"the model's \w+ is not finite in slot 1 ", message)


def test_one_bit_left_takes_another_slot(scenario):
    # After slot 0 every user holds exactly one bit (a task, not a residue: less than one bit
    # would be), so it is active in slot 1 as well: two slots of delay, energy for both.
    per_slot = local_bits(scenario.max_user_cpu_hz, scenario.slot_s, scenario.user_cycles_per_bit)
    s = dataclasses.replace(scenario, task_bits=1.0 + per_slot)
    result = evaluate(s, _hover(s, 2, cpu=s.max_user_cpu_hz))
    assert_array_equal(result.trace.remaining_bits[:, 0], [1.0 + per_slot, 1.0, 0.0])
    assert_array_equal(result.trace.flows.active, [[True] * 5, [True] * 5])
    assert_allclose(result.user_delay_s, 2 * s.slot_s)
    assert result.unfinished_bits == 0.0


@pytest.mark.parametrize("scheme", ["noma", "tdma"])
def test_the_report_names_its_scheme(scenario, scheme):
    result = evaluate(scenario, _hover(scenario, 2), scheme)
    assert result.scheme == scheme and result.to_dict()["scheme"] == scheme


def test_rollout_is_noma_by_default(scenario):
    plan = _hover(scenario, 2, power=0.05)
    default, noma = rollout(scenario, plan), rollout(scenario, plan, "noma")
    assert_array_equal(default.flows.rate_at_uav_bps, noma.flows.rate_at_uav_bps)


def test_a_per_user_constraint_is_counted_in_each_slot_it_breaks(scenario):
    # Two of three slots with a user above P_max (a different user each time): two slots.
    power = np.zeros((3, 5))
    power[0, 1] = 0.15
    power[2, 4] = 0.125
    cpu = np.zeros((3, 5))
    cpu[1, :] = 1.5 * scenario.max_user_cpu_hz
    plan = _hover(scenario, 3).with_changes(tx_power_w=power, cpu_hz=cpu)
    result = evaluate(scenario, plan)
    assert result.violations["power"].slots == 2
    assert result.violations["power"].worst == pytest.approx(0.05)
    assert result.violations["frequency"].slots == 1
    table = result.per_slot()
    assert_array_equal(table["violates_power"], [1, 0, 1])
    assert_array_equal(table["violates_frequency"], [0, 1, 0])


def _served_plan(scenario):
    """Three slots: fly 5 m, hover, then the UAV leaves; two users offload, all compute."""
    start = scenario.uav_start
    positions = np.vstack([start, start + [5.0, 0.0, 0.0], start + [5.0, 0.0, 0.0], start])
    power = np.zeros((3, 5))
    power[:, 2] = 0.05
    power[:, 3] = 0.02
    cpu = np.tile(np.linspace(0.2, 1.0, 5) * scenario.max_user_cpu_hz, (3, 1))
    return Plan(positions, power, cpu, uav_serving=np.array([True, True, False]))


def test_the_report_adds_up_and_carries_the_trace(scenario):
    result = evaluate(scenario, _served_plan(scenario))
    trace = result.trace
    flows = trace.flows
    assert flows.active.dtype == bool and flows.transmitting.dtype == bool
    assert (flows.offloaded_bits > 0.0).any()
    assert_allclose(result.user_energy_j, flows.user_energy_j.sum(axis=0), rtol=1e-14)
    assert_allclose(result.energy_j, flows.user_energy_j.sum(), rtol=1e-14)
    assert_allclose(result.delay_s, result.user_delay_s.sum(), rtol=1e-14)
    assert_allclose(result.delay_s, 3 * 5 * scenario.slot_s)
    assert_allclose(result.uav_flight_energy_j, flows.flight_energy_j.sum(), rtol=1e-14)
    assert_allclose(result.uav_computing_energy_j, flows.uav_computing_energy_j.sum(), rtol=1e-14)
    assert_allclose(
        result.uav_energy_j, result.uav_flight_energy_j + result.uav_computing_energy_j, rtol=1e-12
    )
    assert result.uav_flight_energy_j > 0.0 and flows.flight_energy_j[2] == 0.0
    # what --json prints: every figure under its name
    as_dict = result.to_dict()
    assert list(as_dict) == [
        "cost", "scheme", "feasible", "num_slots", "energy_j", "delay_s", "unfinished_bits",
        "uav_energy_j", "uav_flight_energy_j", "uav_computing_energy_j", "user_energy_j",
        "user_delay_s", "user_unfinished_bits", "violations",
    ]  # fmt: skip
    for name in list(as_dict)[:10]:
        assert as_dict[name] == getattr(result, name), name
    for name in ("user_energy_j", "user_delay_s", "user_unfinished_bits"):
        assert as_dict[name] == getattr(result, name).tolist(), name
    assert as_dict["feasible"] is False and as_dict["num_slots"] == 3
    # what a study's runs.csv holds: the same figures under the table's names
    row = result.table_row()
    assert tuple(row) == TABLE_COLUMNS == (
        "cost", "energy_J", "delay_s", "unfinished_bits", "uav_energy_J",
        *(f"violations_{kind}" for kind in VIOLATION_KINDS), "feasible", "num_slots",
    )  # fmt: skip
    for figure in FIGURES:
        if figure.column is not None:
            assert row[figure.column] == as_dict[figure.name] == getattr(result, figure.name)
    for kind in VIOLATION_KINDS:
        assert row[f"violations_{kind}"] == as_dict["violations"][kind]["slots"]
    assert row["feasible"] is False and row["num_slots"] == 3


def test_constraints_never_broken_report_a_worst_of_zero(scenario):
    # Hovering at the start with nothing sent breaks no constraint: no slots, and a worst of
    # +0.0, which --json prints as 0.0 (not -0.0, not anything else).
    result = evaluate(scenario, _hover(scenario, 3))
    for kind, report in result.violations.items():
        assert report.slots == 0, kind
        assert str(report.worst) == "0.0", kind


def test_the_per_slot_table_is_the_trace(scenario):
    result = evaluate(scenario, _served_plan(scenario))
    trace = result.trace
    flows = trace.flows
    table = result.per_slot()
    per_user = [
        ("remaining_{u}_bits", trace.remaining_bits[:-1]),
        ("active_{u}", flows.active),
        ("rate_at_uav_{u}_bps", flows.rate_at_uav_bps),
        ("rate_at_eve_{u}_bps", flows.rate_at_eve_bps),
        ("secrecy_rate_{u}_bps", flows.secrecy_rate_bps),
        ("local_{u}_bits", flows.local_bits),
        ("offloaded_{u}_bits", flows.offloaded_bits),
        ("energy_{u}_j", flows.user_energy_j),
    ]
    expected = {
        "slot": np.arange(3),
        "x_m": trace.plan.positions_m[:-1, 0],
        "y_m": trace.plan.positions_m[:-1, 1],
        "z_m": trace.plan.positions_m[:-1, 2],
        "uav_serving": [1, 1, 0],
        "speed_mps": flows.speed_mps,
    }
    for user in range(5):
        for pattern, values in per_user:
            expected[pattern.format(u=user + 1)] = values[:, user]
    expected["uav_flight_energy_j"] = flows.flight_energy_j
    expected["uav_computing_energy_j"] = flows.uav_computing_energy_j
    expected["uav_energy_left_j"] = trace.uav_energy_left_j[1:]
    expected["cost"] = flows.cost
    kinds = list(result.violations)
    assert list(table.columns) == list(expected) + [f"violates_{kind}" for kind in kinds]
    for column, values in expected.items():
        assert_array_equal(table[column], values, err_msg=column)
    # the flags of the CSV are 0/1 integers, as are the activity and serving columns
    flags = [c for c in table.columns if c.startswith(("violates_", "active_"))]
    for column in [*flags, "uav_serving"]:
        assert table[column].dtype.kind == "i", column
    assert_array_equal(table["violates_power"], 0)


def test_a_remainder_that_overflows_is_named(scenario):
    # Slots of 1e301 s at 10 cycles/bit: user 4 computes 1e308 bits and offloads 5e307 in slot
    # 0, every figure of the slot finite; L - L^loc - L^off is not, and is named.
    user = scenario.users_xy[3]
    big = dataclasses.replace(
        scenario,
        slot_s=1e301,
        user_cycles_per_bit=10.0,
        uav_energy_budget_j=1e306,
        uav_start_m=(*user, 100.0),
    )
    power = np.zeros((1, 5))
    power[0, 3] = 0.1
    cpu = np.zeros((1, 5))
    cpu[0, 3] = big.max_user_cpu_hz
    plan = Plan(np.vstack([big.uav_start] * 2), power, cpu)
    message = _refusal(big, plan)
    assert message.startswith("the model's remaining_bits is not finite in slot 0 ")
