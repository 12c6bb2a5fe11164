"""The constraint registry is the only list of constraints: every report is built from it."""

import ast
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from drl.env import UavMecEnv
from model.constraints import CONSTRAINTS, SlotViolations, constraint, constraint_scales
from model.evaluate import VIOLATION_KINDS, ConstraintReport, evaluate
from model.plan import Plan
from model.scenario import Scenario
from solvers.baselines import local_plan
from solvers.sca.context import worst_violation

NAMES = [c.name for c in CONSTRAINTS]
ROOT = Path(__file__).resolve().parent.parent


def test_registry_names_are_unique_and_complete():
    assert len(set(NAMES)) == len(NAMES)
    # Every constraint of P1 the model checks: the trajectory (eq:1a, 1b, 1d), secrecy
    # (ratesec), the UAV's CPU (Lkoff) and energy (ESN), the users' power and CPU (eq:1e, 1f).
    assert {c.equation for c in CONSTRAINTS} == {
        "eq:1a", "eq:1b", "eq:1d", "ratesec", "Lkoff", "ESN", "eq:1e", "eq:1f"
    }  # fmt: skip
    assert list(SlotViolations._fields) == [c.name for c in CONSTRAINTS if c.source == "slot"]
    with pytest.raises(KeyError, match="known: speed"):
        constraint("no-such-constraint")


def test_evaluate_reports_exactly_the_registry_kinds_with_their_units(scenario):
    result = evaluate(scenario, local_plan(scenario))
    assert list(VIOLATION_KINDS) == NAMES
    assert list(result.violations) == NAMES
    assert {k: r.unit for k, r in result.violations.items()} == {
        c.name: c.unit for c in CONSTRAINTS
    }
    per_slot = result.per_slot()
    assert [c for c in per_slot.columns if c.startswith("violates_")] == [
        f"violates_{name}" for name in NAMES
    ]
    assert list(result.to_dict()["violations"]) == NAMES


def test_environment_info_flags_exactly_the_registry_kinds():
    env = UavMecEnv()
    env.reset(seed=0)
    _, _, _, _, info = env.step(env.action_space.sample())
    assert [key for key in info if key.startswith("violates_")] == [
        f"violates_{name}" for name in NAMES
    ]


def test_study_rows_carry_exactly_the_registry_kinds(scenario):
    row = evaluate(scenario, local_plan(scenario)).table_row()
    assert [key for key in row if key.startswith("violations_")] == [
        f"violations_{name}" for name in NAMES
    ]


@pytest.mark.parametrize("kind", NAMES)
def test_sca_scales_every_registry_kind_by_its_bound(kind, scenario):
    # A plan broken only in `kind`, by twice the scale of its bound: the optimiser's worst
    # violation must name it and measure it relative to that scale.
    judged = evaluate(scenario, local_plan(scenario))
    scale = constraint(kind).scale(scenario)
    reports = {name: ConstraintReport(0, 0.0, r.unit) for name, r in judged.violations.items()}
    reports[kind] = ConstraintReport(1, 2.0 * scale, reports[kind].unit)
    broken = dataclasses.replace(judged, violations=reports)
    worst, named = worst_violation(broken, scenario)
    assert named == kind and worst == pytest.approx(2.0)
    assert list(constraint_scales(scenario)) == NAMES


def test_scales_follow_the_scenario():
    wide = Scenario(max_speed_mps=40.0)
    assert constraint_scales(wide)["speed"] == 40.0
    assert constraint_scales(Scenario())["speed"] == Scenario().max_speed_mps


def test_per_user_kinds_are_per_user_in_the_transition(scenario):
    # The registry's `per` is what the transition computes: (N, K) per user, (N,) per slot.
    n = 4
    plan = Plan(
        np.tile(scenario.uav_start, (n + 1, 1)),
        np.full((n, scenario.num_users), 0.05),
        np.full((n, scenario.num_users), 1e8),
    )
    violations = evaluate(scenario, plan).trace.flows.violations
    for c in CONSTRAINTS:
        if c.source == "slot":
            expected = (n, scenario.num_users) if c.per == "user" else (n,)
            assert np.shape(getattr(violations, c.name)) == expected, c.name


def _string_collections(tree: ast.AST):
    """Every tuple, list, set or dict display in a module with the strings it holds."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Tuple | ast.List | ast.Set):
            items = node.elts
        elif isinstance(node, ast.Dict):
            items = [key for key in node.keys if key is not None]
        else:
            continue
        strings = {item.value for item in items if isinstance(item, ast.Constant)}
        yield node, {s for s in strings if isinstance(s, str)}


def test_no_module_restates_the_list_of_constraints():
    # A literal holding three or more constraint names outside the registry is a second list
    # that would drift from it.
    names = set(NAMES)
    restated = []
    for package in ("model", "solvers", "drl", "studies", "uavmec"):
        for path in sorted((ROOT / package).rglob("*.py")):
            if path.name == "constraints.py" and path.parent.name == "model":
                continue
            tree = ast.parse(path.read_text(encoding="utf-8"))
            for node, strings in _string_collections(tree):
                if len(strings & names) >= 3:
                    restated.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert restated == []


def test_collision_is_judged_along_the_whole_flight_of_a_slot():
    # The case: with slot_s = 6 one step of 106 m crosses E's disk at its altitude,
    # both ends 28 m from it. Judged at the ends it was feasible; along the flight it touches
    # the disk, d_min short. The next slot hovers at the end, which is clear.
    s = Scenario(slot_s=6.0, uav_start_m=(290.0 - 25.0 - 28.0, 150.0, 100.0))
    end = np.array([290.0 + 25.0 + 28.0, 150.0, 100.0])
    plan = Plan(
        np.array([s.uav_start, end, end]),
        np.zeros((2, s.num_users)),
        np.full((2, s.num_users), s.max_user_cpu_hz),
    )
    judged = evaluate(s, plan)
    assert judged.violations["collision"] == ConstraintReport(1, s.min_eve_distance_m, "m")
    assert judged.trace.flows.violations.collision.tolist() == [s.min_eve_distance_m, 0.0]
    # Beside the disk, 30 m from its rim at the closest, the same flight is clear.
    beside = np.array([0.0, 55.0, 0.0])
    clear = Plan(plan.positions_m + beside, plan.tx_power_w, plan.cpu_hz)
    moved = Scenario(slot_s=6.0, uav_start_m=tuple(s.uav_start + beside))
    assert evaluate(moved, clear).violations["collision"].slots == 0
