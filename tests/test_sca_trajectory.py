"""The trajectory block's subproblem (solvers/sca/trajectory)."""

import cvxpy as cp
import numpy as np
import pytest

from model.geometry import distance_to_disk_m, speed_mps
from model.scenario import Scenario
from solvers.sca.context import Context, make_iterate
from solvers.sca.settings import SCASettings
from solvers.sca.start import starting_plan
from solvers.sca.trajectory import build_trajectory_problem, trajectory_values
from solvers.sca.window import Window


@pytest.fixture(scope="module")
def start():
    context = Context.build(Scenario(), "noma", SCASettings())
    return context, make_iterate(context, starting_plan(context).plan)


def test_trajectory_problem_is_dpp():
    assert build_trajectory_problem(8, 3).problem.is_dcp(dpp=True)


@pytest.mark.parametrize("first", [1, 90])
def test_trajectory_step_keeps_the_flight_envelope(start, first):
    """Speed and altitude are exact and collision conservative: whatever the first-order rates
    do, the moved positions keep every bound of the UAV's flight."""
    context, iterate = start
    s = context.scenario
    built = build_trajectory_problem(32, 5)
    window = Window(first, 32, iterate.num_slots)
    values = trajectory_values(
        context, iterate, window, built.params, radius_m=20.0, curvature_factor=2.0
    )
    for parameter, value in values.items():
        parameter.value = value
    built.problem.solve(solver=cp.CLARABEL)
    assert built.problem.status == cp.OPTIMAL
    rows = min(32, iterate.num_slots + 1 - first)
    positions = iterate.plan.positions_m.copy()
    moved = built.variables.positions.value[1 : rows + 1] * context.units.length_m
    positions[first : first + rows] = moved
    assert np.abs(moved - iterate.plan.positions_m[first : first + rows]).max() <= 20.0 + 1e-6
    # The window's positions q_S(first ..) and the flights into and out of them.
    flights = slice(first - 1, first + rows)
    speed = speed_mps(positions[:-1], positions[1:], s.slot_s)[flights]
    assert speed.max() <= s.max_speed_mps
    assert moved[:, 2].min() >= s.min_altitude_m
    assert moved[:, 2].max() <= s.max_altitude_m
    gap = distance_to_disk_m(moved, s.eve_centre, s.eve_radius_m, s.eve_altitude_m)
    assert gap.min() >= s.min_eve_distance_m
    candidate = make_iterate(context, iterate.plan.with_changes(positions_m=positions))
    for kind in ("speed", "altitude", "collision", "uav_energy"):
        assert candidate.evaluation.violations[kind].slots == 0
