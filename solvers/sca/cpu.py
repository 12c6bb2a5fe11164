"""The CPU block: the users' local CPU frequencies over a window, powers and trajectory fixed.

Exact, no surrogate: with the offloaded data fixed, local computing enters the model linearly
(eq. (14a) (L_local), delta_t f_k / C_k bits) and its energy is the convex delta_t phi_k f_k^3
(eq. (14b) (E_local)), both restated here as cvxpy expressions (`tests/test_sca_cpu.py` checks them
against `model.computing`). The subproblem minimises the users' energy plus the delay surrogate
of the window (`solvers.sca.window`).
"""

from __future__ import annotations

from typing import NamedTuple

import cvxpy as cp
import numpy as np

from model.computing import local_bits, local_energy_j
from solvers.sca.window import (
    ProgressParams,
    ProgressVariables,
    delivered_or_idle,
    pad_rows,
    progress_part,
    progress_values,
)

__all__ = ["CpuParams", "CpuWindowProblem", "build_cpu_problem", "cpu_values"]


class CpuParams(NamedTuple):
    bits_per_cpu: cp.Parameter  # (W, K) local bits of a slot at F_max, 0 where a user is idle
    offloaded_bits: cp.Parameter  # (W, K) the model's offloaded bits, fixed [bit unit]
    # (where a user is idle: `window.IDLE_DELIVERY`)
    energy_cost_per_cpu: cp.Parameter  # () energy of a slot at F_max, in objective units
    progress: ProgressParams


class CpuVariables(NamedTuple):
    cpu: cp.Variable  # (W, K) f_k(n) / F_max
    progress: ProgressVariables


class CpuWindowProblem(NamedTuple):
    problem: cp.Problem
    params: CpuParams
    variables: CpuVariables


def build_cpu_problem(size: int, num_users: int) -> CpuWindowProblem:
    """The CPU subproblem of a window of `size` slots, with every datum a parameter (DPP).

    An idle user's frequency has no effect here (its coefficient is 0) and only costs energy, so
    the optimum sets it to 0 without a bound pinning it there.
    """
    shape = (size, num_users)
    cpu = cp.Variable(shape, nonneg=True, name="cpu")
    params = CpuParams(
        bits_per_cpu=cp.Parameter(shape, nonneg=True, name="bits_per_cpu"),
        offloaded_bits=cp.Parameter(shape, nonneg=True, name="offloaded_bits"),
        energy_cost_per_cpu=cp.Parameter(nonneg=True, name="energy_cost_per_cpu"),
        progress=None,
    )
    delivered = cp.multiply(params.bits_per_cpu, cpu) + params.offloaded_bits  # eq. (14a) (L_local)
    progress, progress_variables, progress_constraints, progress_objective = progress_part(
        delivered, size, num_users
    )
    params = params._replace(progress=progress)
    energy = params.energy_cost_per_cpu * cp.sum(cp.power(cpu, 3))  # eq. (14b) (E_local)
    problem = cp.Problem(
        cp.Minimize(energy + progress_objective), [cpu <= 1.0, *progress_constraints]
    )
    return CpuWindowProblem(problem, params, CpuVariables(cpu, progress_variables))


def cpu_values(context, iterate, window, params: CpuParams) -> dict:
    """Every parameter's value for the window at the iterate."""
    s = context.scenario
    units = context.units
    live = slice(window.start, window.stop)
    active = pad_rows(iterate.active[live], window.size)
    full_speed_bits = local_bits(s.max_user_cpu_hz, s.slot_s, s.user_cycles_per_bit)
    values = {
        params.bits_per_cpu: np.where(active, full_speed_bits / units.bits, 0.0),
        params.offloaded_bits: delivered_or_idle(
            pad_rows(iterate.flows.offloaded_bits[live], window.size) / units.bits, active
        ),
        params.energy_cost_per_cpu: context.energy_weight_per_j
        * local_energy_j(units.cpu_hz, s.slot_s, s.user_capacitance),
    }
    values.update(progress_values(context, iterate, window, params.progress))
    return values
