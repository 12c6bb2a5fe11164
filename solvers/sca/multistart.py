"""SCA/BCD from several starts, the cheapest feasible result kept.

SCA/BCD finds a local optimum near its start, and which basin a start lies in matters more than
anything else it does: on the paper scenario (NOMA) it ends at 15.40 from the heuristics' start
and about 14.0 from a serial plan of the lower bound's completion order. `optimize_from_starts`
runs it from the heuristics' start (`solvers.sca.start.starting_plan`), from serial plans
(`solvers.baselines.serial_plan`) of the orders `solvers.bound.lower_bound` ranks first, and from
a caller's plan, and returns the cheapest result. Each run is the single-start `optimize_once`
with the same settings, so the result is the same whether the starts run one after the other or
side by side in worker processes.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor

from model.plan import Plan
from model.processes import end_with_parent
from solvers.baselines import InfeasiblePlanError, NoFeasiblePlanError, serial_plan
from solvers.bound import lower_bound
from solvers.sca.records import SCAResult, StartOutcome
from solvers.sca.settings import SCASettings

__all__ = ["HEURISTICS", "optimize_from_starts", "start_plans"]

# The name of the heuristics' start before `starting_plan` picks one of them.
HEURISTICS = "heuristics"


def start_plans(
    scenario, scheme: str, starts: int, given: Plan | None = None, *, serial_start: bool = True
):
    """The starts of a multi-start solve, in the order tried: (name, plan), the heuristics'
    start as None (`optimize_once` picks it), then serial plans of the bound's ranked orders up
    to `starts` in all (an order whose serial plan is infeasible is passed over, and so is the
    bound's own order where the heuristics already count its serial plan), then the caller's
    plan; and the bound's completion order (None with one start), which the heuristics' serial
    start follows rather than computing the bound again."""
    chosen: list[tuple[str, Plan | None]] = [(HEURISTICS, None)]
    order = None
    if starts > 1:
        bound = lower_bound(scenario, scheme)
        order, ranked = bound.order, bound.ranked_orders
        if serial_start and scheme == "noma":
            ranked = ranked[1:]  # already among the heuristics' starts
        for ranked_order in ranked:
            if len(chosen) >= starts:
                break
            try:
                plan = serial_plan(scenario, ranked_order, scheme)
            except InfeasiblePlanError:
                continue
            chosen.append((f"serial {tuple(ranked_order)}", plan))
    if given is not None:
        chosen.append(("given plan", given))
    return chosen, order


def _solve(scenario, scheme: str, settings: SCASettings, name: str, plan, serial_order):
    """One start's solve: (its result, seconds, None), or (None, seconds, why) where the
    heuristics find no feasible start. A given plan that is infeasible raises, as with one
    start."""
    from solvers.sca.driver import optimize_once

    single = dataclasses.replace(settings, starts=1)
    started = time.perf_counter()
    try:
        result = optimize_once(scenario, scheme, single, start=plan, serial_order=serial_order)
    except NoFeasiblePlanError as error:
        if plan is not None:
            raise
        return None, time.perf_counter() - started, str(error)
    return result, time.perf_counter() - started, None


def optimize_from_starts(
    scenario, scheme: str, settings: SCASettings, *, start: Plan | None = None, workers: int = 1
) -> SCAResult:
    """SCA/BCD from each of `start_plans`, the cheapest result returned (the first of equals),
    with every start's outcome in `SCAResult.starts`.

    Raises
    ------
    NoFeasiblePlanError
        If no start is feasible (the heuristics' message).
    """
    began = time.perf_counter()
    candidates, order = start_plans(
        scenario, scheme, settings.starts, start, serial_start=settings.serial_start
    )
    jobs = [(scenario, scheme, settings, name, plan, order) for name, plan in candidates]
    if workers > 1 and len(jobs) > 1:
        context = multiprocessing.get_context("spawn")
        # Workers end with this process, however it ends (SIGKILL included).
        with ProcessPoolExecutor(
            min(workers, len(jobs)),
            mp_context=context,
            initializer=end_with_parent,
            initargs=(os.getpid(),),
        ) as pool:
            solved = list(pool.map(_solve, *zip(*jobs, strict=True)))
    else:
        solved = [_solve(*job) for job in jobs]
    outcomes, best, why = [], None, "no feasible start"
    for (name, _), (result, seconds, failure) in zip(candidates, solved, strict=True):
        if result is None:
            why = failure
            outcomes.append(StartOutcome(name, math.nan, math.nan, 0, seconds))
            continue
        method = result.start_method if name == HEURISTICS else name
        outcomes.append(
            StartOutcome(method, result.start_cost, result.cost, result.iterations, seconds)
        )
        if best is None or result.cost < best.cost:
            best = dataclasses.replace(result, start_method=method)
    if best is None:
        raise NoFeasiblePlanError(why)
    total = time.perf_counter() - began
    return dataclasses.replace(
        best, starts=tuple(outcomes), timings=dataclasses.replace(best.timings, total_s=total)
    )
