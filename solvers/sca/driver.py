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

import numpy as np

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
from solvers.sca.start import starting_plan
from solvers.sca.trajectory import build_trajectory_problem, trajectory_values
from solvers.sca.window import Window, window_starts

__all__ = ["optimize"]

logger = logging.getLogger(__name__)

BUILDERS = {
    "power": build_power_problem,
    "cpu": build_cpu_problem,
    "trajectory": build_trajectory_problem,
}


def optimize(scenario, scheme: str = "noma", settings: SCASettings | None = None) -> SCAResult:
    """Minimise the model's cost by SCA/BCD from a feasible heuristic plan.

    Parameters
    ----------
    scenario : Scenario
    scheme : {"noma", "tdma"}
        The multiple access the plan is made for (one code path for both).
    settings : SCASettings, optional

    Returns
    -------
    SCAResult
        The best feasible plan found, its evaluation, the history and the timings.

    Raises
    ------
    NoFeasiblePlanError
        When no feasible starting plan exists; the message names the user and the constraint.
    """
    started = time.perf_counter()
    check_scheme(scheme)
    settings = SCASettings() if settings is None else settings
    context = Context.build(scenario, scheme, settings)
    start = starting_plan(context)
    run = _Run(context, make_iterate(context, start.plan))
    run.record(0, "start", -1, f"start: {start.method}", True, run.iterate)
    stop_reason = "max_iter"
    rng = np.random.default_rng(settings.seed)
    iterations = stalled = 0
    for iteration in range(1, settings.max_iter + 1):
        iterations = iteration
        merit_before, best_before = run.iterate.merit, run.best.cost
        accepted_before, records_before = run.accepted_steps, len(run.history)
        offset = 0 if iteration == 1 else int(rng.integers(settings.window_slots))
        for block in BUILDERS:
            run.sweep(iteration, block, offset)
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
        solves = [r for r in run.history[records_before:] if r.block in BUILDERS]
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
    return SCAResult(
        plan=run.best.plan,
        evaluation=run.best.evaluation,
        scheme=scheme,
        start_method=start.method,
        start_cost=start.evaluation.cost,
        iterations=iterations,
        stop_reason=stop_reason,
        history=run.history,
        timings=run.timings(time.perf_counter() - started),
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
    def timings(self, total_s: float) -> Timings:
        return Timings(total_s, self.compile_s, self.cvxpy_s, self.solver_s, self.solves)

    def subproblem(self, block: str) -> Subproblem:
        builder = BUILDERS[block]
        size, users = self.settings.window_slots, self.context.scenario.num_users
        if self.settings.reuse_problems:
            return shared_subproblem(builder, size, users)
        return Subproblem(builder, size, users)

    def record(
        self,
        iteration: int,
        block: str,
        window_start: int,
        status: str,
        accepted: bool,
        candidate: Iterate | None,
        report: SolveReport | None = None,
        predicted: float = math.nan,
    ) -> None:
        """Append a record; a feasible candidate with a lower true cost becomes the best."""
        if accepted:
            if block != "start":
                self.accepted_steps += 1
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
                trust_radius_m=self.trust_radius_m if block == "trajectory" else math.nan,
            )
        )

    # --- the blocks ---------------------------------------------------------------------------
    def sweep(self, iteration: int, block: str, offset: int) -> None:
        """Solve `block` over every window of the plan, the grid shifted by `offset`."""
        size = self.settings.window_slots
        # The trajectory block moves q_S(1 .. N) (q_S(0) is fixed); the others slots 0 .. N-1.
        first = 1 if block == "trajectory" else 0
        for start in window_starts(self.iterate.num_slots, size, offset):
            start += first
            if start >= self.iterate.num_slots + first:  # the plan has shrunk past it
                continue
            window = Window(start, size, self.iterate.num_slots)
            step = self.trajectory_step if block == "trajectory" else self.convex_step
            step(iteration, block, window)

    def solve_window(self, iteration, block, window, values_of):
        """Solve a block's window problem; None (and a record) if every solver attempt fails."""
        try:
            return solve(
                self.subproblem(block),
                values_of,
                self.settings.solver_attempts,
                reuse=self.settings.reuse_problems,
            )
        except SubproblemError as error:
            logger.warning("%s window at slot %d not solved: %s", block, window.start, error)
            self.record(iteration, block, window.start, f"failed: {error}", False, None)
            return None, None

    def convex_step(self, iteration: int, block: str, window: Window) -> None:
        """A power or CPU step: conservative, tight at the iterate; backtrack on a model veto."""
        context, iterate = self.context, self.iterate
        # Per block: its parameter values, its variable (a share of the bound), the users it may
        # give a nonzero value, the bound, the values the model applies now, the plan's field.
        if block == "power":
            values_of, variable, allowed = power_values, "power", iterate.transmitting
            bound, applied, field = context.units.power_w, iterate.effective_power_w, "tx_power_w"
        else:
            values_of, variable, allowed = cpu_values, "cpu", iterate.active
            bound, applied, field = context.units.cpu_hz, iterate.plan.cpu_hz, "cpu_hz"
        built, report = self.solve_window(
            iteration, block, window, lambda params: values_of(context, iterate, window, params)
        )
        if built is None:
            return
        rows = slice(window.start, window.stop)
        solved = np.clip(getattr(built.variables, variable).value[: window.live], 0.0, 1.0)
        target = np.where(allowed[rows], solved * bound, 0.0)
        current = applied[rows]
        status = "rejected: no fall of the merit"
        candidate = None
        for halving in range(self.settings.backtracking_steps + 1):
            share = 0.5**halving
            values = getattr(iterate.plan, field).copy()
            values[rows] = current + share * (target - current)
            candidate = make_iterate(context, iterate.plan.with_changes(**{field: values}))
            if not candidate.feasible:
                status = "rejected: the model finds it infeasible"
                continue
            if candidate.merit < iterate.merit:
                self.iterate = candidate
                self.record(
                    iteration,
                    block,
                    window.start,
                    _accepted(report, share),
                    True,
                    candidate,
                    report,
                )
                return
            break
        self.record(iteration, block, window.start, status, False, candidate, report)

    def trajectory_step(self, iteration: int, block: str, window: Window) -> None:
        """A trajectory step: modelled rates in a trust region, accepted on the model's ratio."""
        context, iterate, settings = self.context, self.iterate, self.settings
        radius, factor = self.trust_radius_m, self.curvature_factor
        built, report = self.solve_window(
            iteration,
            block,
            window,
            lambda params: trajectory_values(context, iterate, window, params, radius, factor),
        )
        if built is None:
            return
        values = {p: p.value for p in built.problem.parameters()}
        predicted = context.objective_unit * (
            _progress_objective_at_iterate(context, iterate, window, built.params.progress, values)
            - report.objective
        )
        rows = min(window.size, iterate.num_slots + 1 - window.start)  # q_S(start ..) up to N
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
        self.record(iteration, block, window.start, status, accept, candidate, report, predicted)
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
        self.record(iteration, "schedule", -1, status, accepted, candidate)


def _broken_only_by_secrecy(candidate: Iterate) -> bool:
    """Whether the model rejects a plan for insecure transmissions (and the data they then do
    not deliver) and nothing else."""
    broken = {kind for kind, r in candidate.evaluation.violations.items() if r.slots}
    return broken == {"secrecy"}


def _accepted(report, share: float) -> str:
    return report.status if share == 1.0 else f"{report.status}, step halved to {share:g}"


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
