"""Starting plans and early verdicts of infeasibility (solvers/sca/start, shared_hover_plan)."""

import dataclasses

import numpy as np
import pytest

from model.evaluate import evaluate
from model.geometry import speed_mps
from model.propulsion import economical_speed_mps
from model.scenario import Scenario, with_random_users
from model.transition import positions_of
from solvers.baselines import (
    InfeasiblePlanError,
    NoFeasiblePlanError,
    fly_and_serve_plan,
    shared_hover_plan,
)
from solvers.bound import lower_bound
from solvers.sca import optimize
from solvers.sca.context import Context
from solvers.sca.settings import SCASettings
from solvers.sca.start import check_secrecy_reachable, serial_start, starting_plan


def unreachable_user_scenario() -> Scenario:
    """User 5 at the rim of the eavesdropper's disk, with a threshold it cannot reach anywhere.

    Straight above it at Z_min, alone, it would offload at most 10.31 Mbit/s securely (NOMA)
    while users 1-4 reach 10.49-13.22 Mbit/s; R_min^sec = 10.4 Mbit/s leaves it alone below.
    """
    s = Scenario()
    return dataclasses.replace(
        s, users_xy_m=[*s.users_xy_m[:4], (290.0, 176.0)], min_secrecy_rate_bps=10.4e6
    )


@pytest.mark.parametrize("seed", range(10))
def test_shared_hover_is_feasible_with_tdma_on_random_layouts(seed):
    """Where fly-and-serve runs out of UAV energy with TDMA, the shared hover point does not."""
    scenario = with_random_users(Scenario(), seed)
    result = evaluate(scenario, shared_hover_plan(scenario, "tdma"), "tdma")
    assert result.feasible, result.to_dict()


@pytest.mark.parametrize("scheme", ["noma", "tdma"])
def test_starting_plan_is_the_cheapest_feasible_heuristic(scheme):
    """Fly-and-serve and shared-hover, and with NOMA the serial plan of the bound's order; with
    `serial_start=False` the first two only."""
    scenario = Scenario()
    costs = []
    for make in (shared_hover_plan, fly_and_serve_plan):
        result = evaluate(scenario, make(scenario, scheme), scheme)
        if result.feasible:
            costs.append(result.cost)
    without = starting_plan(Context.build(scenario, scheme, SCASettings(serial_start=False)))
    assert without.evaluation.feasible and without.evaluation.cost == min(costs)
    start = starting_plan(Context.build(scenario, scheme, SCASettings()))
    assert start.evaluation.feasible
    if scheme == "noma":
        serial = serial_start(scenario, scheme)
        assert serial.method == f"serial {lower_bound(scenario, scheme).order}"
        costs.append(serial.evaluation.cost)
        assert start.method == serial.method  # on the paper layout it is the cheapest
    assert start.evaluation.cost == min(costs)


def test_a_user_that_cannot_be_secure_anywhere_is_named():
    scenario = unreachable_user_scenario()
    with pytest.raises(NoFeasiblePlanError, match=r"^user 5: .*secrecy constraint \(ratesec\)"):
        check_secrecy_reachable(scenario, positions_of(scenario), "noma")
    # The optimiser ends with the same message, before any solve.
    with pytest.raises(NoFeasiblePlanError, match=r"user 5: its secrecy rate cannot reach"):
        optimize(scenario, "noma")


@pytest.mark.parametrize("scheme", ["noma", "tdma"])
def test_a_user_the_eavesdropper_can_sit_on_is_named_with_the_reason(scheme):
    # z_E = 0 and user 4 inside the disk: its worst-case gain at E is infinite, so no power
    # is secure, and its task is too large to finish locally within the UAV's endurance.
    users = list(Scenario().users_xy_m)
    users[3] = (290.0, 160.0)
    scenario = dataclasses.replace(Scenario(), eve_altitude_m=0.0, users_xy_m=tuple(users))
    with pytest.raises(NoFeasiblePlanError, match=r"^user 4: .*the eavesdropper can sit on it"):
        optimize(scenario, scheme)


def test_reachable_users_pass_the_check():
    scenario = Scenario()
    for scheme in ("noma", "tdma"):
        check_secrecy_reachable(scenario, positions_of(scenario), scheme)


def test_no_feasible_start_names_users_and_constraints():
    """A budget too small for any heuristic: the message says who is left and what broke."""
    scenario = dataclasses.replace(Scenario(), uav_energy_budget_j=3000.0)
    with pytest.raises(
        NoFeasiblePlanError,
        match=r"no feasible starting plan: .* leaves user \d with .* bit unfinished",
    ):
        starting_plan(Context.build(scenario, "noma", SCASettings()))


def test_where_hovering_overspends_the_budget_the_start_loiters():
    """Ten random users: both heuristics finish every task hovering but overspend the UAV's
    budget; loitering at the economical speed instead of hovering fits it."""
    scenario = with_random_users(Scenario(), 0, 10)
    for make in (shared_hover_plan, fly_and_serve_plan):
        with pytest.raises(InfeasiblePlanError, match="uav_energy broken") as refused:
            make(scenario, "noma")
        hovering = refused.value.evaluation
        assert hovering.unfinished_bits == 0.0 and hovering.violations["uav_energy"].slots > 0
    start = starting_plan(Context.build(scenario, "noma", SCASettings()))
    assert start.method.endswith(", loitering") and start.evaluation.feasible


def test_loitering_flies_back_and_forth_at_the_economical_speed():
    scenario = with_random_users(Scenario(), 0, 10)
    plan = shared_hover_plan(scenario, "noma", loiter=True)
    speeds = speed_mps(plan.positions_m[:-1], plan.positions_m[1:], scenario.slot_s)
    economical = economical_speed_mps(scenario)
    assert np.isclose(speeds, economical).sum() > len(speeds) // 2  # most slots loiter
    assert not np.any(speeds < 1e-9)  # it never hovers
    with pytest.raises(InfeasiblePlanError) as refused:  # hovering overspends the budget
        shared_hover_plan(scenario, "noma")
    hovering = refused.value.evaluation
    loitering = evaluate(scenario, plan, "noma")
    assert loitering.uav_flight_energy_j < 0.85 * hovering.uav_flight_energy_j
    assert loitering.violations["collision"].slots == 0
