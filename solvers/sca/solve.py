"""Solving a subproblem: built once per process, status checked every time, fallbacks in order.

`shared_subproblem` keeps one instance of each block's window problem per process and solver
(cvxpy compiles a problem for one solver at a time, so a fallback solver gets its own copy
rather than throwing the primary's compilation away), so cvxpy compiles each DPP form once and
every later solve only maps new parameter values onto the cached problem data. `solve` tries the
settings' solver attempts in turn and accepts a solution only with status "optimal" and finite
values; anything else (SolverError, InsufficientProgress, an inaccurate or infeasible status, a
NaN) moves on to the next attempt, and when none is left raises `SubproblemError`, which the
driver reports while it keeps the last feasible iterate.
"""

from __future__ import annotations

import functools
import time
import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

__all__ = ["SolveReport", "Subproblem", "SubproblemError", "shared_subproblem", "solve"]


class SubproblemError(RuntimeError):
    """Every solver attempt failed on a subproblem; the message lists what each one returned."""


class Subproblem:
    """A block's window problem: one built instance per solver, and how often each was solved."""

    def __init__(self, builder, size: int, num_users: int) -> None:
        self._make = functools.partial(builder, size, num_users)
        self._instances: dict[str, object] = {}
        self.solves: dict[str, int] = {}

    def instance(self, solver: str):
        """What the builder returns, the copy used with `solver` (built on first use)."""
        if solver not in self._instances:
            self._instances[solver] = self._make()
            self.solves[solver] = 0
        return self._instances[solver]


@functools.cache
def shared_subproblem(builder, size: int, num_users: int) -> Subproblem:
    """The process's one `Subproblem` of `builder(size, num_users)`."""
    return Subproblem(builder, size, num_users)


@dataclass(frozen=True)
class SolveReport:
    """How a subproblem solve went."""

    status: str  # the accepted attempt's status ("optimal")
    solver: str  # the accepted attempt, e.g. "CLARABEL"
    objective: float  # the subproblem's optimal value
    wall_s: float  # every attempt's `problem.solve`, cvxpy and solver together
    solver_s: float  # the solvers' own time (`solver_stats.solve_time`)
    compile_s: float  # cvxpy's `compilation_time` of these solves
    first_compile: bool  # whether these solves paid a problem's one-off DPP compilation
    failures: tuple[str, ...]  # what the rejected attempts returned

    @property
    def cvxpy_s(self) -> float:
        """cvxpy's own share of the wall time: compiling, mapping parameters, unpacking."""
        return max(self.wall_s - self.solver_s, 0.0)


def solve(subproblem: Subproblem, values_of, attempts, *, reuse: bool = True):
    """Set every parameter, solve, and check the outcome (see the module docstring).

    Parameters
    ----------
    subproblem : Subproblem
    values_of : callable
        Maps an instance's parameters (its `params`) to a dict cvxpy.Parameter -> value that
        covers every parameter of its problem.
    attempts : sequence of SolverAttempt
        Tried in order.
    reuse : bool
        False when the problem was built for this solve only: cvxpy then canonicalises it
        directly instead of compiling a DPP form it would use once.

    Returns
    -------
    (object, SolveReport)
        The instance that was solved (its variables hold the solution) and the report.

    Raises
    ------
    SubproblemError
        When no attempt returns an optimal, finite solution.
    """
    failures: list[str] = []
    wall = solver_time = compile_time = 0.0
    first = False
    for attempt in attempts:
        built = subproblem.instance(attempt.solver)
        problem = built.problem
        values = values_of(built.params)
        missing = set(problem.parameters()) - set(values)
        if missing:
            names = ", ".join(sorted(p.name() for p in missing))
            raise ValueError(f"no value given for parameter(s) {names}")
        for parameter, value in values.items():
            parameter.value = value
        first = first or (reuse and subproblem.solves[attempt.solver] == 0)
        start = time.perf_counter()
        try:
            with warnings.catch_warnings():
                # cvxpy warns of an inaccurate solution; the status is checked right below.
                warnings.simplefilter("ignore", UserWarning)
                problem.solve(
                    solver=attempt.solver,
                    ignore_dpp=not reuse,
                    warm_start=False,
                    **dict(attempt.options),
                )
            status = problem.status
        except cp.error.SolverError as error:
            status = f"SolverError ({str(error).splitlines()[0]})"
        wall += time.perf_counter() - start
        stats = problem.solver_stats
        if stats is not None and stats.solve_time is not None:
            solver_time += stats.solve_time
        compile_time += problem.compilation_time or 0.0
        subproblem.solves[attempt.solver] += 1
        if status == cp.OPTIMAL and _finite(problem):
            report = SolveReport(
                status=status,
                solver=str(attempt),
                objective=float(problem.value),
                wall_s=wall,
                solver_s=solver_time,
                compile_s=compile_time,
                first_compile=first,
                failures=tuple(failures),
            )
            return built, report
        failures.append(f"{attempt}: {status}")
    raise SubproblemError("; ".join(failures))


def _finite(problem: cp.Problem) -> bool:
    """Whether the optimal value and every variable are finite (never a silent NaN)."""
    if problem.value is None or not np.isfinite(problem.value):
        return False
    return all(v.value is not None and np.isfinite(v.value).all() for v in problem.variables())
