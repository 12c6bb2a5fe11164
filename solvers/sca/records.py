"""What an optimisation reports: a record per step, the timings, and the result."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import pandas as pd

from model.atomic import atomic_path
from model.evaluate import Evaluation
from model.plan import Plan

__all__ = ["IterationRecord", "SCAResult", "Timings"]


@dataclass(frozen=True, kw_only=True)
class IterationRecord:
    """One step of the optimiser: a window solve of a block, a schedule update, or the start.

    `true_cost`, `merit` and `worst_violation` are the model's verdict on the step's candidate
    plan; `best_cost` is the true cost of the best plan so far (the one returned), which never
    increases. A step is `accepted` when its candidate becomes the next iterate.
    """

    iteration: int  # BCD round, 0 for the start
    block: str  # "start", "power", "cpu", "trajectory" or "schedule"
    window_start: int  # first slot of the window (-1 where there is none)
    status: str  # the solver's status, or why the step was rejected
    accepted: bool
    true_cost: float  # U_c of the candidate (model.evaluate)
    best_cost: float  # U_c of the best feasible plan so far
    merit: float  # the candidate's surrogate merit Phi (solvers.sca.context)
    surrogate_objective: float  # the subproblem's optimal value, in objective units (NaN if none)
    predicted_decrease: float  # of the merit, trajectory steps only (NaN otherwise)
    worst_violation: float  # largest violation of the candidate, relative to its bound
    worst_violation_kind: str  # its kind, "" if none
    num_slots: int  # N of the candidate
    solve_s: float  # wall time of the solve, cvxpy and solver together
    solver_s: float  # the solver's own time
    cvxpy_s: float  # cvxpy's own time: solve_s - solver_s
    compile_s: float  # cvxpy's compilation time within solve_s
    solver: str  # the solver attempt that succeeded ("" if none)
    trust_radius_m: float  # trajectory steps: the box half-width used (NaN otherwise)


@dataclass(frozen=True, kw_only=True)
class Timings:
    """Where the time of an optimisation went. [s]"""

    total_s: float  # the whole call, start heuristics and model evaluations included
    compile_s: float  # one-off DPP compilations paid in this call (0 when already compiled)
    cvxpy_s: float  # cvxpy's own work in every re-solve (parameters, data, unpacking)
    solver_s: float  # the solvers' own time
    solves: int  # subproblem solves
    start_s: float = 0.0  # choosing the start: the heuristics, the bound of the serial start

    @property
    def cvxpy_share(self) -> float:
        """cvxpy's share of the re-solves' time (the one-off compilations excluded)."""
        resolve = self.cvxpy_s + self.solver_s
        return self.cvxpy_s / resolve if resolve > 0.0 else 0.0


@dataclass(frozen=True)
class StartOutcome:
    """One start of a multi-start solve: where it began and where SCA/BCD took it."""

    method: str  # "shared-hover", "serial (1, 3, 2, 5, 4)", "given plan", ...
    start_cost: float  # the start's true cost
    cost: float  # the cost SCA/BCD reached from it (NaN: no feasible start of that kind)
    iterations: int
    seconds: float  # its solve's wall time [s]


@dataclass(frozen=True, eq=False)
class SCAResult:
    """What `solvers.sca.optimize` returns: the best feasible plan and how it was found."""

    plan: Plan
    evaluation: Evaluation  # model.evaluate of `plan`
    scheme: str
    start_method: str  # the heuristic the optimiser started from, or "given plan"
    start_cost: float  # its true cost (model.evaluate of the start as given)
    iterations: int  # BCD rounds run
    stop_reason: str
    history: list[IterationRecord]
    timings: Timings
    # With several starts (`SCASettings.starts`): every start's outcome, in the order tried;
    # `plan` is the cheapest result's (the first of equals) and `history` its run's.
    starts: tuple[StartOutcome, ...] = ()

    @property
    def cost(self) -> float:
        return self.evaluation.cost

    def history_frame(self) -> pd.DataFrame:
        """The history as a table, one row per record."""
        return pd.DataFrame([dataclasses.asdict(r) for r in self.history])

    def write_history(self, path) -> None:
        """Write the history CSV atomically."""
        with atomic_path(path) as temporary:
            self.history_frame().to_csv(temporary, index=False)
