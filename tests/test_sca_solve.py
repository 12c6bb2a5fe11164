"""Solving subproblems: one compiled instance per solver, statuses checked, fallbacks in order."""

from typing import NamedTuple

import cvxpy as cp
import numpy as np
import pytest
from numpy.testing import assert_allclose

from solvers.sca.settings import SolverAttempt
from solvers.sca.solve import Subproblem, SubproblemError, shared_subproblem, solve


class Toy(NamedTuple):
    problem: cp.Problem
    params: cp.Parameter
    x: cp.Variable


def toy(size: int, num_users: int) -> Toy:
    """Least squares to a parameter under an exponential cone: min ||x - a||^2, sum log x >= 0."""
    x = cp.Variable(size)
    a = cp.Parameter(size)
    problem = cp.Problem(cp.Minimize(cp.sum_squares(x - a)), [cp.sum(cp.log(x)) >= 0.0])
    return Toy(problem, a, x)


def values_of(param):
    return {param: np.full(param.shape, 2.0)}


CLARABEL = SolverAttempt(cp.CLARABEL)
STARVED = SolverAttempt(cp.CLARABEL, (("max_iter", 1),))  # stops at its iteration limit


def test_a_first_attempt_that_fails_falls_back_to_the_next():
    built, report = solve(Subproblem(toy, 4, 1), values_of, [STARVED, CLARABEL])
    assert report.status == cp.OPTIMAL and report.solver == "CLARABEL"
    assert report.failures == ("CLARABEL(max_iter=1): user_limit",)
    assert_allclose(built.x.value, 2.0, rtol=1e-6)


def test_another_solver_gets_its_own_instance():
    subproblem = Subproblem(toy, 4, 1)
    primary, _ = solve(subproblem, values_of, [CLARABEL])
    fallback, report = solve(subproblem, values_of, [STARVED, SolverAttempt(cp.ECOS)])
    assert report.solver == "ECOS" and fallback is not primary
    assert_allclose(fallback.x.value, 2.0, rtol=1e-6)
    # Back on Clarabel, the compiled instance is reused: no second one-off compilation.
    _, again = solve(subproblem, values_of, [CLARABEL])
    assert not again.first_compile


def test_every_attempt_failing_raises_with_each_status():
    with pytest.raises(SubproblemError, match=r"CLARABEL\(max_iter=1\): user_limit"):
        solve(Subproblem(toy, 4, 1), values_of, [STARVED])


def test_an_infeasible_subproblem_is_a_failure():
    def impossible(param):
        return {param: np.full(param.shape, 2.0)}

    def builder(size, num_users):
        built = toy(size, num_users)
        problem = cp.Problem(built.problem.objective, [*built.problem.constraints, built.x <= 0.5])
        return Toy(problem, built.params, built.x)

    with pytest.raises(SubproblemError, match="infeasible"):
        solve(Subproblem(builder, 3, 1), impossible, [CLARABEL])


def test_every_parameter_must_have_a_value():
    with pytest.raises(ValueError, match="no value given"):
        solve(Subproblem(toy, 4, 1), lambda param: {}, [CLARABEL])


def test_shared_subproblem_is_one_per_process():
    assert shared_subproblem(toy, 4, 1) is shared_subproblem(toy, 4, 1)
    assert shared_subproblem(toy, 5, 1) is not shared_subproblem(toy, 4, 1)
