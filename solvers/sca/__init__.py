"""The convex-optimisation baseline: SCA/BCD over transmit power, CPU frequency and trajectory.

`optimize(scenario, scheme, settings)` starts from a feasible heuristic plan (or the caller's,
`start=plan`) and improves it by block coordinate descent, each block a convex subproblem built
once with cvxpy parameters (DPP) and re-solved by Clarabel; every candidate is judged by
`model.evaluate`. See
`solvers.sca.driver` for the loop, `solvers.sca.surrogates` for the bounds, and docs/sca.md.
"""

from solvers.baselines import NoFeasiblePlanError
from solvers.sca.driver import optimize
from solvers.sca.records import IterationRecord, SCAResult, Timings
from solvers.sca.settings import SCASettings, SolverAttempt
from solvers.sca.solve import SubproblemError

__all__ = [
    "IterationRecord",
    "NoFeasiblePlanError",
    "SCAResult",
    "SCASettings",
    "SolverAttempt",
    "SubproblemError",
    "Timings",
    "optimize",
]
