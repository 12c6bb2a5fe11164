"""The CPU block's subproblem (solvers/sca/cpu): exact, so its expressions are the model's."""

import cvxpy as cp
import numpy as np
import pytest
from numpy.testing import assert_allclose

from model.computing import local_bits, local_energy_j
from model.scenario import Scenario
from solvers.sca.context import Context, make_iterate
from solvers.sca.cpu import build_cpu_problem, cpu_values
from solvers.sca.settings import SCASettings
from solvers.sca.start import starting_plan
from solvers.sca.window import Window


@pytest.fixture(scope="module")
def start():
    context = Context.build(Scenario(), "tdma", SCASettings())
    return context, make_iterate(context, starting_plan(context).plan)


def test_cpu_problem_is_dpp():
    assert build_cpu_problem(8, 3).problem.is_dcp(dpp=True)


def test_cpu_block_restates_the_model_exactly(start):
    """Its local bits and energy are model.computing's at any frequency (no surrogate)."""
    context, iterate = start
    s = context.scenario
    built = build_cpu_problem(16, 5)
    values = cpu_values(context, iterate, Window(0, 16, iterate.num_slots), built.params)
    for parameter, value in values.items():
        parameter.value = value
    frequency = np.random.default_rng(0).uniform(0.0, s.max_user_cpu_hz, (16, 5))
    built.variables.cpu.value = frequency / context.units.cpu_hz
    bits = cp.multiply(built.params.bits_per_cpu, built.variables.cpu).value
    assert_allclose(
        bits * context.units.bits,
        local_bits(frequency, s.slot_s, s.user_cycles_per_bit),
        rtol=1e-12,
    )
    energy = (built.params.energy_cost_per_cpu * cp.sum(cp.power(built.variables.cpu, 3))).value
    assert_allclose(
        energy / context.energy_weight_per_j,
        local_energy_j(frequency, s.slot_s, s.user_capacitance).sum(),
        rtol=1e-12,
    )


def test_cpu_step_is_feasible(start):
    context, iterate = start
    built = build_cpu_problem(32, 5)
    window = Window(0, 32, iterate.num_slots)
    for parameter, value in cpu_values(context, iterate, window, built.params).items():
        parameter.value = value
    built.problem.solve(solver=cp.CLARABEL)
    assert built.problem.status == cp.OPTIMAL
    cpu = iterate.plan.cpu_hz.copy()
    active = iterate.active[: window.stop]
    solution = np.clip(built.variables.cpu.value, 0.0, 1.0) * context.units.cpu_hz
    cpu[: window.stop] = np.where(active, solution, 0.0)
    candidate = make_iterate(context, iterate.plan.with_changes(cpu_hz=cpu))
    assert candidate.feasible
    # Exact and tight at the iterate: the merit cannot rise beyond the solver's accuracy.
    assert candidate.merit <= iterate.merit * (1.0 + 1e-9)
