"""The BCD driver: `optimize`, block coordinate descent over power, CPU and trajectory.

A round sweeps each block over windows of the plan (`solvers.sca.window`), solving the block's
convex subproblem around the current iterate with everything else fixed, and ends by trying to
add transmissions to the schedule (`solvers.sca.schedule`). Every candidate plan is judged by
`model.evaluate`:

- the iterate moves to a candidate only if the model finds it feasible (every constraint, no
  data left) and its merit Phi (`solvers.sca.context`) falls: for the power and CPU blocks, whose
  subproblems bound the model conservatively and are tight at the iterate, that is guaranteed
  up to the solver's accuracy, and a step that fails the model's check is halved (the
  candidate moves back toward the iterate) up to `backtracking_steps` times; for the
  trajectory block, whose rate model is not a proven bound, the fall must also be at least
  `accept_ratio` of the predicted one; the trust radius halves (and the model's curvature
  margin doubles) on a rejection, the radius doubles on a good step, and the margin halves where
  the model proves much too cautious;
- the plan returned is the best one found, replaced only when the model's true cost falls: the
  true cost never increases over accepted iterations (`IterationRecord.best_cost`).

A start with a non-serving tail (a mission that ends early, the users finishing by local
computing with the UAV gone, see `model.transition`) is polished where the UAV serves: the
trajectory block moves only q_S(1 .. M), M the serving slots (the tail's positions are judged by
nothing and stay as given), the schedule adds no transmission in the tail (nothing sent there is
received), and the power and CPU blocks work over every slot as before, so the tail's users may
compute more slowly where that still finishes them in time. The mission never grows: no slot
becomes serving, and the plan only shrinks as users finish earlier.

The rounds stop after `max_iter`, or after `patience` rounds in a row that lower neither the
merit nor the best true cost by `tol` (relative); the window grid moves between rounds, so a
round without progress may be followed by one with. A subproblem that no solver attempt solves
is reported in the history and skipped; the iterate stays the last feasible one; a round in which
every subproblem fails ends the run, with the first failure in the stop reason.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from operator import attrgetter

import numpy as np

from model.plan import Plan
from model.transition import check_scheme
from solvers.sca.context import Context, Iterate, make_iterate, worst_violation
from solvers.sca.cpu import build_cpu_problem, cpu_values
from solvers.sca.power import build_power_problem, power_values
from solvers.sca.records import IterationRecord, SCAResult, Timings
from solvers.sca.schedule import add_transmissions, restore_secrecy
from solvers.sca.settings import SCASettings
from solvers.sca.solve import (
    SolveReport,
    Subproblem,
    SubproblemError,
    shared_subproblem,
    solve,
)
from solvers.sca.start import given_start, starting_plan
from solvers.sca.trajectory import build_trajectory_problem, trajectory_values
from solvers.sca.window import Window, window_starts

__all__ = ["optimize"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class Share:
    """How a conservative block's solution becomes a plan: the solved variable is a share in
    [0, 1] of a bound per slot and user, applied to one field of the plan."""

    variable: str  # the subproblem's variable (an attribute of the builder's variables)
    field: str  # the plan field it sets
    bound: Callable[[Context], float]  # the bound the share is of (a `context.units` entry)
    allowed: Callable[[Iterate], np.ndarray]  # (N, K) users that may get a nonzero value
    applied: Callable[[Iterate], np.ndarray]  # (N, K) the values the model applies now


@dataclass(frozen=True, kw_only=True)
class BlockSpec:
    """One block of the BCD: its window subproblem and how the driver steps on it.

    A conservative block (`share` set; power, CPU) takes `_Run.convex_step`: its subproblem
    bounds the model and is tight at the iterate, so a step is backtracked on a model veto. A
    trust-region block (the trajectory) takes `_Run.trajectory_step`: its rate model is not a
    proven bound, so the step lies in a trust region and must pass the ratio test; that step
    writes the positions and calls `values` with the trust radius and curvature factor too.
    Adding a conservative block is one entry in `BLOCKS` plus its builder and values.
    """

    name: str  # the block's name in the history ("power", "cpu", "trajectory")
    build: Callable  # (window_slots, num_users) -> the DPP problem, built once
    values: Callable[..., dict]  # (context, iterate, window, params, ...) -> parameter values
    first_slot: int = 0  # the first slot the block moves: q_S(0) is fixed, so 1 for trajectory
    serving_only: bool = False  # windows over the serving slots only (positions matter there)
    trust_region: bool = False  # a trust region and a ratio test, not backtracking
    share: Share | None = None  # conservative blocks: how the solution becomes a plan

    def __post_init__(self) -> None:
        if self.trust_region == (self.share is not None):
            raise ValueError(f"block {self.name!r}: exactly one of trust_region and share")


# The blocks in the order a round sweeps them.
BLOCKS: dict[str, BlockSpec] = {
    spec.name: spec
    for spec in (
        BlockSpec(
            name="power",
            build=build_power_problem,
            values=power_values,
            share=Share(
                variable="power",
                field="tx_power_w",
                bound=attrgetter("units.power_w"),
                allowed=attrgetter("transmitting"),
                applied=attrgetter("effective_power_w"),
            ),
        ),
        BlockSpec(
            name="cpu",
            build=build_cpu_problem,
            values=cpu_values,
            share=Share(
                variable="cpu",
                field="cpu_hz",
                bound=attrgetter("units.cpu_hz"),
                allowed=attrgetter("active"),
                applied=attrgetter("plan.cpu_hz"),
            ),
        ),
        BlockSpec(
            name="trajectory",
            build=build_trajectory_problem,
            values=trajectory_values,
            first_slot=1,
            serving_only=True,
            trust_region=True,
        ),
    )
}


def optimize(
    scenario,
    scheme: str = "noma",
    settings: SCASettings | None = None,
    *,
    start: Plan | None = None,
    workers: int = 1,
) -> SCAResult:
    """Minimise the model's cost by SCA/BCD from a feasible plan, a heuristic's or the caller's,
    or from several (`SCASettings.starts`), keeping the cheapest result.

    Parameters
    ----------
    scenario : Scenario
    scheme : {"noma", "tdma"}
        The multiple access the plan is made for (one code path for both).
    settings : SCASettings, optional
    start : Plan, optional
        A feasible plan to polish (a learner's greedy plan, say) instead of the heuristics'
        start (with several starts: besides them); its mission may end early (a non-serving
        tail, see the module docstring). The plan returned never costs more than it.
    workers : int
        Processes the starts of a multi-start solve run in side by side (the result does not
        depend on it); 1 runs them in this process, one after the other.

    Returns
    -------
    SCAResult
        The best feasible plan found, its evaluation, the history and the timings.

    Raises
    ------
    NoFeasiblePlanError
        When no feasible starting plan exists, the message naming the user and the constraint;
        or when `start` is infeasible, the message naming each broken constraint with its slot
        count and each user left with data.
    PlanError
        When `start` does not fit the scenario (its number of users or its q_S(0)).
    """
    check_scheme(scheme)
    settings = SCASettings() if settings is None else settings
    if settings.starts > 1:
        from solvers.sca.multistart import optimize_from_starts

        return optimize_from_starts(scenario, scheme, settings, start=start, workers=workers)
    return optimize_once(scenario, scheme, settings, start=start)


def optimize_once(
    scenario, scheme: str, settings: SCASettings, *, start: Plan | None = None, serial_order=None
):
    """`optimize` from one start: the caller's plan, or the heuristics' best if None (the serial
    start following `serial_order` where given, the lower bound's order otherwise)."""
    started = time.perf_counter()
    context = Context.build(scenario, scheme, settings)
    start = starting_plan(context, serial_order) if start is None else given_start(context, start)
    start_s = time.perf_counter() - started
    run = _Run(context, make_iterate(context, start.plan))
    run.record(
        iteration=0,
        block="start",
        status=f"start: {start.method}",
        accepted=True,
        candidate=run.iterate,
    )
    stop_reason = "max_iter"
    rng = np.random.default_rng(settings.seed)
    iterations = stalled = 0
    for iteration in range(1, settings.max_iter + 1):
        iterations = iteration
        merit_before, best_before = run.iterate.merit, run.best.cost
        accepted_before, records_before = run.accepted_steps, len(run.history)
        offset = 0 if iteration == 1 else int(rng.integers(settings.window_slots))
        for spec in BLOCKS.values():
            run.sweep(iteration, spec, offset)
        if settings.add_transmissions:
            run.schedule(iteration)
        logger.info(
            "round %d: cost %.6g (best %.6g, start %.6g), merit %.6g, %d step(s) accepted, "
            "worst violation among candidates %.3g%s",
            iteration,
            run.iterate.cost,
            run.best.cost,
            start.evaluation.cost,
            run.iterate.merit,
            run.accepted_steps - accepted_before,
            run.round_worst[0],
            f" ({run.round_worst[1]})" if run.round_worst[1] else "",
        )
        run.round_worst = (0.0, "")
        solves = [r for r in run.history[records_before:] if r.block in BLOCKS]
        if solves and all(r.status.startswith("failed") for r in solves):
            stop_reason = f"every subproblem of round {iteration} failed; {solves[0].status}"
            break
        merit_fall = (merit_before - run.iterate.merit) / abs(merit_before)
        cost_fall = (best_before - run.best.cost) / abs(best_before)
        progress = merit_fall >= settings.tol or cost_fall >= settings.tol
        stalled = 0 if progress else stalled + 1
        if stalled >= settings.patience:
            stop_reason = (
                f"converged: {stalled} round(s) in a row lowered neither the merit nor the best "
                f"cost by tol = {settings.tol:g}"
            )
            break
    plan, evaluation = run.best.plan, run.best.evaluation
    if evaluation.cost > start.evaluation.cost:
        # Only where trimming the start to its last completion (`make_iterate`) changed the
        # floating-point sum of its cost and nothing improved on it: the start as given wins.
        plan, evaluation = start.plan, start.evaluation
    return SCAResult(
        plan=plan,
        evaluation=evaluation,
        scheme=scheme,
        start_method=start.method,
        start_cost=start.evaluation.cost,
        iterations=iterations,
        stop_reason=stop_reason,
        history=run.history,
        timings=run.timings(time.perf_counter() - started, start_s),
    )


class _Run:
    """The mutable state of one optimisation: iterate, best plan, trust radius, history."""

    def __init__(self, context: Context, iterate: Iterate) -> None:
        self.context = context
        self.settings = context.settings
        self.iterate = iterate
        self.best = iterate
        self.trust_radius_m = self.settings.trust_radius_m
        self.curvature_factor = self.settings.curvature_factor
        self.history: list[IterationRecord] = []
        self.accepted_steps = 0
        self.round_worst = (0.0, "")
        self.compile_s = self.cvxpy_s = self.solver_s = 0.0
        self.solves = 0

    # --- bookkeeping --------------------------------------------------------------------------
    def timings(self, total_s: float, start_s: float) -> Timings:
        return Timings(
            total_s=total_s,
            start_s=start_s,
            compile_s=self.compile_s,
            cvxpy_s=self.cvxpy_s,
            solver_s=self.solver_s,
            solves=self.solves,
        )

    def subproblem(self, spec: BlockSpec) -> Subproblem:
        size, users = self.settings.window_slots, self.context.scenario.num_users
        if self.settings.reuse_problems:
            return shared_subproblem(spec.build, size, users)
        return Subproblem(spec.build, size, users)

    def record(
        self,
        *,
        iteration: int,
        block: str,
        status: str,
        accepted: bool,
        candidate: Iterate | None,
        window_start: int = -1,
        report: SolveReport | None = None,
        predicted: float = math.nan,
        trust_radius_m: float = math.nan,
    ) -> None:
        """Append a record; a feasible candidate with a lower true cost becomes the best.

        `window_start` is -1 for a step without a window (the start, a schedule update);
        `predicted` and `trust_radius_m` are the trajectory step's, NaN for other steps.
        """
        if accepted:
            self.accepted_steps += 1  # the start's too: only the per-round difference is read
            if candidate.cost < self.best.cost:
                self.best = candidate
        worst, kind = (
            worst_violation(candidate.evaluation, self.context.scenario)
            if candidate is not None
            else (math.nan, "")
        )
        if candidate is not None and worst > self.round_worst[0]:
            self.round_worst = (worst, kind)
        if report is not None:
            self.solves += 1
            one_off = report.compile_s if report.first_compile else 0.0
            self.compile_s += one_off
            self.cvxpy_s += report.cvxpy_s - one_off
            self.solver_s += report.solver_s
        self.history.append(
            IterationRecord(
                iteration=iteration,
                block=block,
                window_start=window_start,
                status=status,
                accepted=accepted,
                true_cost=candidate.cost if candidate is not None else math.nan,
                best_cost=self.best.cost,
                merit=candidate.merit if candidate is not None else math.nan,
                surrogate_objective=report.objective if report is not None else math.nan,
                predicted_decrease=predicted,
                worst_violation=worst,
                worst_violation_kind=kind,
                num_slots=candidate.num_slots if candidate is not None else 0,
                solve_s=report.wall_s if report is not None else 0.0,
                solver_s=report.solver_s if report is not None else 0.0,
                cvxpy_s=report.cvxpy_s if report is not None else 0.0,
                compile_s=report.compile_s if report is not None else 0.0,
                solver=report.solver if report is not None else "",
                trust_radius_m=trust_radius_m,
            )
        )

    # --- the blocks ---------------------------------------------------------------------------
    def sweep(self, iteration: int, spec: BlockSpec, offset: int) -> None:
        """Solve a block over every window of the plan, the grid shifted by `offset`."""
        size = self.settings.window_slots
        # A block moves slots first_slot .. N - 1 + first_slot: the trajectory q_S(1 .. N), or
        # q_S(1 .. M) where the UAV serves M < N slots (`serving_only`).
        first = spec.first_slot
        step = self.trajectory_step if spec.trust_region else self.convex_step

        def span() -> int:
            return self.iterate.serving_slots if spec.serving_only else self.iterate.num_slots

        for start in window_starts(span(), size, offset):
            start += first
            if start >= span() + first:  # the plan has shrunk past it
                continue
            window = Window(start, size, self.iterate.num_slots)
            step(iteration, spec, window)

    def solve_window(self, iteration: int, spec: BlockSpec, window: Window, values_of):
        """Solve a block's window problem; None (and a record) if every solver attempt fails."""
        try:
            return solve(
                self.subproblem(spec),
                values_of,
                self.settings.solver_attempts,
                reuse=self.settings.reuse_problems,
            )
        except SubproblemError as error:
            logger.warning("%s window at slot %d not solved: %s", spec.name, window.start, error)
            self.record(
                iteration=iteration,
                block=spec.name,
                window_start=window.start,
                status=f"failed: {error}",
                accepted=False,
                candidate=None,
                trust_radius_m=self.trust_radius_m if spec.trust_region else math.nan,
            )
            return None, None

    def convex_step(self, iteration: int, spec: BlockSpec, window: Window) -> None:
        """A power or CPU step: conservative, tight at the iterate; backtrack on a model veto."""
        context, iterate, share = self.context, self.iterate, spec.share
        built, report = self.solve_window(
            iteration, spec, window, lambda params: spec.values(context, iterate, window, params)
        )
        if built is None:
            return
        rows, field = slice(window.start, window.stop), share.field
        solved = np.clip(getattr(built.variables, share.variable).value[: window.live], 0.0, 1.0)
        target = np.where(share.allowed(iterate)[rows], solved * share.bound(context), 0.0)
        current = share.applied(iterate)[rows]
        status = "rejected: no fall of the merit"
        candidate = None
        for halving in range(self.settings.backtracking_steps + 1):
            step = 0.5**halving
            values = getattr(iterate.plan, field).copy()
            values[rows] = current + step * (target - current)
            candidate = make_iterate(context, iterate.plan.with_changes(**{field: values}))
            if not candidate.feasible:
                status = "rejected: the model finds it infeasible"
                continue
            if candidate.merit < iterate.merit:
                self.iterate = candidate
                self.record(
                    iteration=iteration,
                    block=spec.name,
                    window_start=window.start,
                    status=_accepted(report, step),
                    accepted=True,
                    candidate=candidate,
                    report=report,
                )
                return
            break
        self.record(
            iteration=iteration,
            block=spec.name,
            window_start=window.start,
            status=status,
            accepted=False,
            candidate=candidate,
            report=report,
        )

    def trajectory_step(self, iteration: int, spec: BlockSpec, window: Window) -> None:
        """A trajectory step: modelled rates in a trust region, accepted on the model's ratio."""
        context, iterate, settings = self.context, self.iterate, self.settings
        radius, factor = self.trust_radius_m, self.curvature_factor
        built, report = self.solve_window(
            iteration,
            spec,
            window,
            lambda params: spec.values(context, iterate, window, params, radius, factor),
        )
        if built is None:
            return
        values = {p: p.value for p in built.problem.parameters()}
        predicted = context.objective_unit * (
            _progress_objective_at_iterate(context, iterate, window, built.params.progress, values)
            - report.objective
        )
        # q_S(start ..) up to q_S(M), the end of the last serving slot (M = N as a rule).
        rows = min(window.size, iterate.serving_slots + 1 - window.start)
        positions = iterate.plan.positions_m.copy()
        positions[window.start : window.start + rows] = (
            built.variables.positions.value[1 : rows + 1] * context.units.length_m
        )
        candidate = make_iterate(context, iterate.plan.with_changes(positions_m=positions))
        restored = _broken_only_by_secrecy(candidate)
        if restored:
            candidate = make_iterate(context, restore_secrecy(context, candidate))
        actual = iterate.merit - candidate.merit
        tiny = 1e-12 * max(abs(iterate.merit), 1.0)
        if not candidate.feasible:
            status, accept = "rejected: the model finds it infeasible", False
        elif predicted <= tiny:
            status, accept = "rejected: no fall predicted", False
        elif actual < settings.accept_ratio * predicted:
            status, accept = f"rejected: ratio {actual / predicted:.3g}", False
        else:
            status, accept = f"optimal, ratio {actual / predicted:.3g}", True
        if restored:
            status += ", insecure powers raised"
        self.record(
            iteration=iteration,
            block=spec.name,
            window_start=window.start,
            status=status,
            accepted=accept,
            candidate=candidate,
            report=report,
            predicted=predicted,
            trust_radius_m=radius,
        )
        lowest, highest = settings.curvature_factor / 16.0, settings.curvature_factor * 16.0
        if accept:
            self.iterate = candidate
            if actual > settings.expand_ratio * predicted:
                self.trust_radius_m = min(2.0 * radius, settings.max_trust_radius_m)
            if actual > 2.0 * predicted:  # the curvature margin was much too cautious
                self.curvature_factor = max(0.5 * factor, lowest)
        elif predicted > tiny:
            self.trust_radius_m = max(0.5 * radius, settings.min_trust_radius_m)
            self.curvature_factor = min(2.0 * factor, highest)

    def schedule(self, iteration: int) -> None:
        """Let silent active users transmit where the model finds it secure and worthwhile."""
        candidate, added = add_transmissions(self.context, self.iterate)
        accepted = added > 0
        if accepted:
            self.iterate = candidate
        status = f"added {added} transmission(s)" if accepted else "nothing added"
        self.record(
            iteration=iteration,
            block="schedule",
            status=status,
            accepted=accepted,
            candidate=candidate,
        )


def _broken_only_by_secrecy(candidate: Iterate) -> bool:
    """Whether the model rejects a plan for insecure transmissions (and the data they then do
    not deliver) and nothing else."""
    broken = {kind for kind, r in candidate.evaluation.violations.items() if r.slots}
    return broken == {"secrecy"}


def _accepted(report, step: float) -> str:
    return report.status if step == 1.0 else f"{report.status}, step halved to {step:g}"


def _progress_objective_at_iterate(context, iterate, window, progress, values) -> float:
    """The window subproblem's objective at the iterate itself (data in bit units)."""
    unit = context.units.bits
    size, stop = window.size, window.stop
    remaining = iterate.remaining_bits / unit
    inside = np.zeros((size - 1, remaining.shape[1]))
    rows = remaining[window.start + 1 : stop]
    inside[: rows.shape[0]] = rows
    end = remaining[stop]
    future = np.max(values[progress.future_slope] * end + values[progress.future_intercept], axis=0)
    return float(np.sum(values[progress.weights] * inside) + np.sum(future))
