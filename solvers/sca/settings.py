"""What the SCA/BCD optimiser can be told: its settings, and the solvers it tries in turn."""

from __future__ import annotations

from dataclasses import dataclass, field

import cvxpy as cp

__all__ = ["DEFAULT_SOLVER_ATTEMPTS", "SCASettings", "SolverAttempt"]


@dataclass(frozen=True)
class SolverAttempt:
    """One way of solving a subproblem: a cvxpy solver name and the options passed to it."""

    solver: str
    options: tuple[tuple[str, object], ...] = ()

    def __str__(self) -> str:
        if not self.options:
            return self.solver
        return f"{self.solver}({', '.join(f'{k}={v}' for k, v in self.options)})"


# First Clarabel with steps kept to 90% of the way to the cone boundary and optimality gaps of
# 1e-7 (an SCA step needs no more; feasibility stays at Clarabel's 1e-8, far inside the margins
# of `SCASettings.relative_margin`): over six rounds on the paper's and three random scenarios,
# both schemes, it fails on 2 of 730 window solves where Clarabel's defaults fail on 27 of 732,
# mostly stopping short of the gap ("AlmostSolved"). Then
# Clarabel again with more iterations and stronger regularisation, what helps when it stops
# with InsufficientProgress; then ECOS, the other installed solver with exponential cones (SCS
# is no fallback: on these subproblems it is slow and 10-23% off, see the issue). Every solver
# named here is a core dependency in pyproject.toml, so every install solves the same way.
DEFAULT_SOLVER_ATTEMPTS = (
    SolverAttempt(
        cp.CLARABEL,
        (("max_step_fraction", 0.9), ("tol_gap_abs", 1e-7), ("tol_gap_rel", 1e-7)),
    ),
    SolverAttempt(
        cp.CLARABEL,
        (
            ("max_iter", 500),
            ("max_step_fraction", 0.8),
            ("static_regularization_constant", 1e-7),
            ("equilibrate_max_iter", 50),
        ),
    ),
    SolverAttempt(cp.ECOS, (("max_iters", 500),)),
)


@dataclass(frozen=True, kw_only=True)
class SCASettings:
    """Settings of `solvers.sca.optimize`; the defaults are what the CLI and the benchmark use.

    Attributes
    ----------
    max_iter : int
        Most BCD rounds; a round sweeps the power, CPU and trajectory blocks over every window of
        the plan, then tries to add transmissions to the schedule.
    tol : float
        A round makes progress when it lowers the surrogate merit or the best plan's true cost by
        at least this fraction.
    patience : int
        Stop after this many rounds in a row without progress.
    seed : int
        Seeds the random offset of the window grid from the second round on, so that the window
        boundaries move between rounds.
    window_slots : int
        Slots per subproblem. Each block is solved over a moving window of this many slots with
        the rest of the plan fixed, so one compiled problem serves every plan length (cvxpy's DPP
        compilation grows with the square of the problem size).
    delay_smoothing_bits : float or None
        epsilon of the log surrogate of the delay, log(1 + L_k(n) / epsilon); None takes
        delta_t R_min^sec, the data of the least secure transmission in one slot. [bit]
    trust_radius_m, max_trust_radius_m, min_trust_radius_m : float
        Initial, largest and smallest half-width of the trajectory block's per-slot box. [m]
    accept_ratio, expand_ratio : float
        A trajectory step is accepted when the true merit falls by at least `accept_ratio` of the
        predicted fall; the box doubles above `expand_ratio` and halves below `accept_ratio`.
    curvature_factor : float
        Initial factor on the curvature of the rates measured at the iterate, in the trajectory
        block's margin (`solvers.sca.trajectory`); the driver adapts it within
        [curvature_factor / 16, curvature_factor * 16].
    backtracking_steps : int
        Halvings of a power or CPU step tried when the full step fails the model's check.
    relative_margin : float
        Safety margin on every bound the model checks (secrecy, speed, altitude, collision, UAV
        CPU and energy, task completion), far above the model's tolerance of 1e-9 and Clarabel's
        accuracy, so a solution never lands on the wrong side of a bound.
    add_transmissions : bool
        Whether each round ends by trying to let silent active users transmit (see
        `solvers.sca.schedule`).
    solver_attempts : tuple of SolverAttempt
        Tried in order until one returns an optimal solution.
    reuse_problems : bool
        True: each subproblem is built and compiled once per process and re-solved with new
        parameter values. False: rebuilt from scratch for every solve (the benchmark's
        comparison).
    serial_start : bool
        With NOMA, count the serial plan of the lower bound's completion order among the
        heuristics' starts (`solvers.sca.start`); False leaves the two other heuristics only
        (what the optimiser did before it).
    starts : int
        Starts SCA/BCD runs from, the cheapest result kept (`solvers.sca.multistart`): the
        heuristics' start, then serial plans (`solvers.baselines.serial_plan`) of the lower
        bound's ranked completion orders, `starts` in all (fewer where the orders' plans are
        infeasible); a caller's start plan is run besides them. 1: the heuristics' start (or the
        caller's plan) alone.
    """

    max_iter: int = 20
    tol: float = 1e-4
    patience: int = 3
    seed: int = 0
    window_slots: int = 32
    delay_smoothing_bits: float | None = None
    trust_radius_m: float = 10.0
    max_trust_radius_m: float = 40.0
    min_trust_radius_m: float = 0.05
    accept_ratio: float = 0.1
    expand_ratio: float = 0.75
    curvature_factor: float = 2.0
    backtracking_steps: int = 3
    relative_margin: float = 1e-6
    add_transmissions: bool = True
    solver_attempts: tuple[SolverAttempt, ...] = field(default=DEFAULT_SOLVER_ATTEMPTS)
    reuse_problems: bool = True
    serial_start: bool = True
    starts: int = 1

    def __post_init__(self) -> None:
        if self.starts < 1:
            raise ValueError(f"starts = {self.starts} must be >= 1")
        if self.max_iter < 0:
            raise ValueError(f"max_iter = {self.max_iter} must be >= 0")
        if self.patience < 1:
            raise ValueError(f"patience = {self.patience} must be >= 1")
        if self.window_slots < 2:
            raise ValueError(f"window_slots = {self.window_slots} must be >= 2")
        if not self.solver_attempts:
            raise ValueError("solver_attempts must name at least one solver")
        if not 0.0 < self.min_trust_radius_m <= self.trust_radius_m <= self.max_trust_radius_m:
            raise ValueError(
                "trust radii must satisfy 0 < min_trust_radius_m <= trust_radius_m <= "
                f"max_trust_radius_m; got {self.min_trust_radius_m}, {self.trust_radius_m}, "
                f"{self.max_trust_radius_m}"
            )
