"""The SCA/BCD optimiser end to end (solvers/sca/driver): judged by model.evaluate alone."""

import itertools
import math

import numpy as np
import pytest

from model.evaluate import evaluate
from model.scenario import Scenario, with_random_users
from solvers.baselines import local_plan
from solvers.sca import IterationRecord, SCASettings, SolverAttempt, optimize
from solvers.sca.driver import BLOCKS, BlockSpec, Share

# Few rounds: the assertions hold from the first accepted step on, and CI time is short.
PAPER_SETTINGS = SCASettings(max_iter=3)
LAYOUT_SETTINGS = {"noma": SCASettings(max_iter=2), "tdma": SCASettings(max_iter=1)}


@pytest.fixture(scope="module")
def paper_runs():
    scenario = Scenario()
    return {scheme: optimize(scenario, scheme, PAPER_SETTINGS) for scheme in ("noma", "tdma")}


def assert_feasible_and_better_than_local(scenario, result, scheme):
    judged = evaluate(scenario, result.plan, scheme)  # judged again, from the plan alone
    assert judged.unfinished_bits == 0.0
    broken = {kind: r.slots for kind, r in judged.violations.items() if r.slots}
    assert broken == {}, broken
    assert judged.cost == result.evaluation.cost
    assert judged.cost < evaluate(scenario, local_plan(scenario)).cost
    assert judged.cost <= result.start_cost


@pytest.mark.parametrize("scheme", ["noma", "tdma"])
def test_paper_scenario_plan_is_feasible_and_beats_local_and_the_start(paper_runs, scheme):
    result = paper_runs[scheme]
    assert_feasible_and_better_than_local(Scenario(), result, scheme)
    assert result.cost < result.start_cost  # the optimiser improves on its heuristic start


def raises_above_the_best(history) -> int:
    """How many accepted steps have a true cost above the best so far (merit fell, cost rose)."""
    best, raised = math.inf, 0
    for record in history:
        if record.accepted:
            raised += record.true_cost > best
            best = min(best, record.true_cost)
    return raised


def assert_best_cost_never_increases(result):
    history = result.history
    best = [record.best_cost for record in history]
    assert all(later <= earlier for earlier, later in itertools.pairwise(best))
    # The best plan is the cheapest accepted iterate, and it is the one returned.
    accepted = [record.true_cost for record in history if record.accepted]
    assert best[-1] == min(accepted) == result.cost
    # Accepted iterates are feasible: the model found no violation in them.
    assert all(record.worst_violation == 0.0 for record in history if record.accepted)


# Layout 7 under NOMA accepts steps whose merit falls while the true cost rises (4 of them, by
# up to 0.016), which the paper NOMA run of 3 rounds never does: without it, dropping the driver's
# `candidate.cost < best.cost` check goes unseen in NOMA.
RAISING_LAYOUTS = {"noma": (7,), "tdma": ()}


@pytest.mark.parametrize("scheme", ["noma", "tdma"])
def test_true_cost_never_increases_over_accepted_iterations(paper_runs, scheme):
    results = [paper_runs[scheme]] + [
        optimize(with_random_users(Scenario(), seed), scheme, LAYOUT_SETTINGS[scheme])
        for seed in RAISING_LAYOUTS[scheme]
    ]
    # The guard is exercised: some accepted step costs more than the best before it.
    assert sum(raises_above_the_best(result.history) for result in results) > 0
    for result in results:
        assert_best_cost_never_increases(result)


def test_history_has_a_record_per_step_and_timings_add_up(paper_runs):
    result = paper_runs["noma"]
    frame = result.history_frame()
    assert {
        "iteration",
        "true_cost",
        "surrogate_objective",
        "worst_violation",
        "solve_s",
        "status",
    } <= set(frame.columns)
    assert frame.iteration.max() == result.iterations
    solved = frame[frame.solve_s > 0.0]
    assert len(solved) == result.timings.solves
    assert np.isfinite(solved.surrogate_objective).all()
    assert (solved.solver_s <= solved.solve_s).all()
    assert set(frame.block) == {"start", "power", "cpu", "trajectory", "schedule"}
    timings = result.timings
    assert 0.0 < timings.solver_s < timings.total_s
    assert 0.0 <= timings.cvxpy_share < 1.0
    assert math.isclose(
        timings.solver_s, solved.solver_s.sum(), rel_tol=1e-9
    )  # every solve is accounted for


@pytest.mark.parametrize("scheme", ["noma", "tdma"])
@pytest.mark.parametrize("seed", range(10))
def test_random_layouts_plan_is_feasible_and_beats_local(seed, scheme):
    scenario = with_random_users(Scenario(), seed)
    result = optimize(scenario, scheme, LAYOUT_SETTINGS[scheme])
    assert_feasible_and_better_than_local(scenario, result, scheme)
    assert_best_cost_never_increases(result)


def test_when_every_solve_fails_the_start_is_kept_and_reported():
    """A solver that always stops short: every window is reported, the plan stays feasible."""
    starved = (SolverAttempt("CLARABEL", (("max_iter", 1),)),)
    scenario = Scenario()
    result = optimize(scenario, "noma", SCASettings(max_iter=2, solver_attempts=starved))
    failed = [r for r in result.history if r.status.startswith("failed")]
    assert failed and all("CLARABEL(max_iter=1): user_limit" in r.status for r in failed)
    assert all(math.isnan(r.true_cost) for r in failed)
    # A failed trajectory solve still reports its trust radius; the other blocks have none.
    assert all(math.isnan(r.trust_radius_m) == (r.block != "trajectory") for r in failed)
    assert result.iterations == 1
    assert result.stop_reason.startswith("every subproblem of round 1 failed; failed: CLARABEL")
    assert result.evaluation.feasible
    assert result.cost <= result.start_cost


def test_rebuilding_every_subproblem_gives_a_feasible_plan_too():
    """The benchmark's comparison: no problem kept between solves (cvxpy canonicalises each)."""
    scenario = Scenario()
    result = optimize(scenario, "noma", SCASettings(max_iter=1, reuse_problems=False))
    assert result.evaluation.feasible
    assert result.timings.compile_s == 0.0  # nothing compiled once for reuse
    assert result.cost <= result.start_cost


def test_settings_are_checked():
    with pytest.raises(ValueError, match="window_slots"):
        SCASettings(window_slots=1)
    with pytest.raises(ValueError, match="solver_attempts"):
        SCASettings(solver_attempts=())
    with pytest.raises(ValueError, match="scheme"):
        optimize(Scenario(), "fdma")


def test_blocks_are_specs_swept_in_order_and_records_are_keyword_only(paper_runs):
    history = paper_runs["noma"].history
    swept = [r.block for r in history if r.iteration == 1 and r.block in BLOCKS]
    assert list(dict.fromkeys(swept)) == list(BLOCKS) == ["power", "cpu", "trajectory"]
    for record in history:  # the trust radius is recorded exactly for trust-region blocks
        spec = BLOCKS.get(record.block)
        assert math.isnan(record.trust_radius_m) != (spec is not None and spec.trust_region)
    power = BLOCKS["power"]
    with pytest.raises(ValueError, match="exactly one of trust_region and share"):
        BlockSpec(
            name="both",
            build=power.build,
            values=power.values,
            share=power.share,
            trust_region=True,
        )
    with pytest.raises(ValueError, match="exactly one of trust_region and share"):
        BlockSpec(name="neither", build=power.build, values=power.values)
    assert isinstance(power.share, Share)
    with pytest.raises(TypeError):
        IterationRecord(*(0 for _ in range(19)))  # keyword arguments only
