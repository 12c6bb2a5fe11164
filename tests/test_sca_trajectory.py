"""The trajectory block's subproblem (solvers/sca/trajectory)."""

import cvxpy as cp
import numpy as np
import pytest
from numpy.testing import assert_allclose

from model.geometry import segment_distance_to_disk_m, speed_mps
from model.scenario import Scenario
from solvers.sca.context import Context, make_iterate
from solvers.sca.settings import SCASettings
from solvers.sca.start import starting_plan
from solvers.sca.trajectory import build_trajectory_problem, flight_halfspaces, trajectory_values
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
    # Collision along the flights, not only at their ends.
    gap = segment_distance_to_disk_m(
        positions[:-1], positions[1:], s.eve_centre, s.eve_radius_m, s.eve_altitude_m
    )[flights]
    assert gap.min() >= s.min_eve_distance_m
    candidate = make_iterate(context, iterate.plan.with_changes(positions_m=positions))
    for kind in ("speed", "altitude", "collision", "uav_energy"):
        assert candidate.evaluation.violations[kind].slots == 0


def _flights_beside_the_disk(rng, count, s):
    """Random flights of up to 2 V_max delta_t passing within a few metres of the keep-out
    region, at altitudes from z_E to Z_max: where a chord between two clear ends can dip."""
    angle = rng.uniform(0.0, 2.0 * np.pi, count)
    height = rng.uniform(0.0, 50.0, count)
    lift = np.minimum(height, s.min_eve_distance_m)
    rim = s.eve_radius_m + np.sqrt(s.min_eve_distance_m**2 - lift**2) + rng.uniform(0, 3, count)
    rim = np.where(height < s.min_eve_distance_m, rim, rng.uniform(0.0, 45.0, count))
    middle = np.column_stack(
        [*(s.eve_centre[:, None] + rim * np.stack([np.cos(angle), np.sin(angle)])),
         s.eve_altitude_m + height]
    )  # fmt: skip
    half = rng.normal(0.0, 1.0, (count, 3))
    half *= rng.uniform(0.0, 10.0, count)[:, None] / np.linalg.norm(half, axis=1)[:, None]
    return middle - half, middle + half


def test_flight_half_spaces_hold_the_flight_and_keep_d_min_from_the_disk():
    s = Scenario()
    rng = np.random.default_rng(12)
    start, end = _flights_beside_the_disk(rng, 3000, s)
    args = (s.eve_centre, s.eve_radius_m, s.eve_altitude_m)
    least = segment_distance_to_disk_m(start, end, *args)
    normal, offset = flight_halfspaces(s, start, end)
    assert_allclose(np.linalg.norm(normal, axis=1), 1.0)
    # The flight lies in its half-space at its least distance or deeper: both ends do.
    for point in (start, end):
        assert (np.einsum("jc,jc->j", normal, point) + offset >= least - 1e-9).all()
    # The half-space keeps d_min from the disk: g . y + c <= 0 for every disk point y (its
    # rim and centre suffice, g . y being linear in y), so any new flight whose ends are at
    # d_min or deeper in it clears.
    rim = np.linspace(0.0, 2.0 * np.pi, 721)
    rim_xy = s.eve_centre + s.eve_radius_m * np.column_stack([np.cos(rim), np.sin(rim)])
    disk_points = np.column_stack([rim_xy, np.full(rim.size, s.eve_altitude_m)])
    assert (normal @ disk_points.T + offset[:, None]).max() <= 1e-9
    moved_start = start + rng.normal(0.0, 5.0, start.shape)
    moved_end = end + rng.normal(0.0, 5.0, end.shape)
    inside = np.ones(start.shape[0], dtype=bool)
    for point in (moved_start, moved_end):
        inside &= np.einsum("jc,jc->j", normal, point) + offset >= s.min_eve_distance_m
    assert inside.sum() > 100
    gap = segment_distance_to_disk_m(moved_start[inside], moved_end[inside], *args)
    assert gap.min() >= s.min_eve_distance_m - 1e-9
