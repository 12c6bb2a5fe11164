"""The power block's subproblem (solvers/sca/power)."""

import cvxpy as cp
import numpy as np
import pytest
from numpy.testing import assert_allclose

from model.scenario import Scenario
from solvers.sca.context import Context, make_iterate
from solvers.sca.power import build_power_problem, power_values
from solvers.sca.settings import SCASettings
from solvers.sca.start import starting_plan
from solvers.sca.window import Window

WINDOW = 32


@pytest.fixture(scope="module")
def start():
    """The paper scenario's starting iterate, NOMA."""
    context = Context.build(Scenario(), "noma", SCASettings())
    return context, make_iterate(context, starting_plan(context).plan)


def solved(built, context, iterate, window, solver, **options):
    for parameter, value in power_values(context, iterate, window, built.params).items():
        parameter.value = value
    built.problem.solve(solver=solver, **options)
    assert built.problem.status == cp.OPTIMAL
    return built.problem.value, built.variables.power.value.copy()


def test_power_problem_is_dpp():
    problem = build_power_problem(8, 3).problem
    assert problem.is_dcp(dpp=True)
    assert problem.parameters()  # built once, re-solved with new parameter values


def test_clarabel_and_ecos_agree_on_a_power_subproblem(start):
    context, iterate = start
    window = Window(0, WINDOW, iterate.num_slots)
    clarabel_value, clarabel_power = solved(
        build_power_problem(WINDOW, 5), context, iterate, window, cp.CLARABEL
    )
    ecos_value, ecos_power = solved(
        build_power_problem(WINDOW, 5), context, iterate, window, cp.ECOS
    )
    assert_allclose(ecos_value, clarabel_value, rtol=1e-6)
    # The optimum is flat in a few powers (a user whose data is worth little either way).
    assert_allclose(ecos_power, clarabel_power, atol=1e-4)


def test_power_step_is_secure_for_the_model(start):
    """The lower bound is conservative: every scheduled transmission of the solution is secure
    by the model's own rates, and the candidate plan is feasible."""
    context, iterate = start
    window = Window(0, WINDOW, iterate.num_slots)
    built = build_power_problem(WINDOW, 5)
    _, power = solved(built, context, iterate, window, cp.CLARABEL)
    scheduled = iterate.transmitting[: window.stop]
    powers = iterate.plan.tx_power_w.copy()
    powers[: window.stop] = np.where(scheduled, np.clip(power, 0, 1) * context.units.power_w, 0)
    candidate = make_iterate(context, iterate.plan.with_changes(tx_power_w=powers))
    assert candidate.evaluation.violations["secrecy"].slots == 0
    assert candidate.feasible
    # Majorisation: the merit does not rise.
    assert candidate.merit <= iterate.merit
