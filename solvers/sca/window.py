"""Windows of slots, and the data each window's subproblem shares: remaining data and its future.

Every block is solved over a window of W slots [s, s + W) with the rest of the plan fixed.
Inside the window the remaining data follows eq. (23) (user data remain),
L_k(n+1) >= L_k(n) - L^loc_k(n) - L^off_k(n), L_k(n) >= 0, which is exact at the optimum because
the objective weighs remaining data positively. After the window the plan is fixed, so the
remaining data of slot n >= s + W is max(0, L_k(s+W) - D_k(n)), D_k(n) the data the fixed slots
deliver from s + W to n. Its weighted sum, the future part of the merit, is a convex piecewise
linear function of L_k(s+W); the subproblem holds its linear interpolation at a few nodes, an
upper bound of a convex function that is exact at the nodes and so at the iterate
(`future_cost_pieces`).

Completion (eq. (26g) (eq:1g)): a user that finishes inside the window in the iterate must still
finish by the same slot, L_k(n) - L^loc_k(n) - L^off_k(n) <= -margin in its last slot; one that
finishes later must leave at most what the fixed slots after the window deliver, less the
margin. Either way a user never finishes later than in the iterate, so the plan never grows.
The margin (`SCASettings.relative_margin` of the task) absorbs the solver's tolerance.
"""

from __future__ import annotations

from typing import NamedTuple

import cvxpy as cp
import numpy as np

from solvers.sca.margins import ROOM

__all__ = [
    "FUTURE_PIECES",
    "IDLE_DELIVERY",
    "ProgressParams",
    "ProgressVariables",
    "Window",
    "delivered_or_idle",
    "future_cost_pieces",
    "pad_rows",
    "progress_part",
    "progress_values",
    "window_starts",
]

# Pieces of the interpolated future cost: nodes at 0, x0/2, x0, (x0 + x_max)/2 and x_max.
FUTURE_PIECES = 4

# Data credited to a user in a slot where it is idle (it has finished; its remaining data is 0
# whatever it is credited). Any positive amount keeps L(n+1) >= L(n) - delivered(n) slack there:
# with 0, that constraint and L(n+1) >= 0 would both be tight in every idle slot, a degenerate
# optimum on which Clarabel stalls ("AlmostSolved" in about half the windows). [bit unit]
IDLE_DELIVERY = 1.0


class Window(NamedTuple):
    """Slots [start, start + size) of a plan of `plan_slots` slots; those past its end are dead."""

    start: int
    size: int
    plan_slots: int

    @property
    def stop(self) -> int:
        """One past the last live slot."""
        return min(self.start + self.size, self.plan_slots)

    @property
    def live(self) -> int:
        """Live slots, those inside the plan."""
        return self.stop - self.start


def window_starts(plan_slots: int, size: int, offset: int) -> list[int]:
    """Starts of windows of `size` slots covering a plan, the grid shifted by `offset`.

    Each start is clamped into [0, plan_slots - size] so every window is full where the plan is
    long enough; neighbouring windows then overlap, which only means some slots are optimised
    twice in a sweep.
    """
    last = max(plan_slots - size, 0)
    grid = [0, *range(offset % size or size, plan_slots, size)]
    return sorted({min(start, last) for start in grid})


class ProgressParams(NamedTuple):
    """Parameters of the remaining-data part of a window subproblem (data in `Units.bits`)."""

    start_remaining: cp.Parameter  # (1, K) L_k(s), with the completion margin
    finish_cap: cp.Parameter  # (W, K) bound of L_k(n) - delivered(n); -margin in a last slot
    end_cap: cp.Parameter  # (1, K) bound of L_k(s+W): what the slots after the window deliver
    weights: cp.Parameter  # (W-1, K) merit weights of L_k(s+1 .. s+W-1), per bit unit
    future_slope: cp.Parameter  # (FUTURE_PIECES, K) pieces of the future cost of L_k(s+W)
    future_intercept: cp.Parameter  # (FUTURE_PIECES, K)


class ProgressVariables(NamedTuple):
    remaining: cp.Variable  # (W+1, K) L_k(s .. s+W)
    future_cost: cp.Variable  # (1, K) epigraph of the future cost


def progress_part(delivered, size: int, num_users: int):
    """Variables, parameters, constraints and objective of the remaining data of a window.

    Parameters
    ----------
    delivered : cvxpy expression
        (W, K) data each slot delivers (local and offloaded), concave in the block's variables.
    size, num_users : int
        W and K.

    Returns
    -------
    (ProgressParams, ProgressVariables, list, cvxpy expression)
    """
    params = ProgressParams(
        start_remaining=cp.Parameter((1, num_users), nonneg=True, name="start_remaining"),
        finish_cap=cp.Parameter((size, num_users), name="finish_cap"),
        end_cap=cp.Parameter((1, num_users), nonneg=True, name="end_cap"),
        weights=cp.Parameter((size - 1, num_users), nonneg=True, name="weights"),
        future_slope=cp.Parameter((FUTURE_PIECES, num_users), nonneg=True, name="future_slope"),
        future_intercept=cp.Parameter((FUTURE_PIECES, num_users), name="future_intercept"),
    )
    variables = ProgressVariables(
        remaining=cp.Variable((size + 1, num_users), nonneg=True, name="remaining"),
        future_cost=cp.Variable((1, num_users), name="future_cost"),
    )
    remaining = variables.remaining
    constraints = [
        remaining[:1] == params.start_remaining,
        remaining[1:] >= remaining[:-1] - delivered,  # eq. (23) (user data remain)
        remaining[:-1] - delivered <= params.finish_cap,  # eq. (26g) (eq:1g)
        remaining[size:] <= params.end_cap,
        variables.future_cost
        >= cp.multiply(params.future_slope, remaining[size:]) + params.future_intercept,
    ]
    objective = cp.sum(cp.multiply(params.weights, remaining[1:size])) + cp.sum(
        variables.future_cost
    )
    return params, variables, constraints, objective


def future_cost_pieces(weights, deliveries, x_max, x_now):
    """Chords of the interpolated future cost G_k(x) = sum_n w_k(n) max(0, x - D_k(n)).

    D_k(n) is the data delivered from the window's end up to slot n (D_k of the first future slot
    is 0). G_k is convex, piecewise linear and nondecreasing, so its linear interpolation at the
    nodes 0, x0/2, x0, (x0 + x_max)/2, x_max is an upper bound on [0, x_max], exact at the nodes,
    and equal to the maximum of its chords. Unused pieces repeat the last chord lowered by one
    unit: never the maximum, and never a duplicate constraint (duplicates make the KKT system
    singular, which interior-point solvers handle only inaccurately).

    Parameters
    ----------
    weights : numpy.ndarray
        (F, K) merit weights of the F future slots, per unit of data.
    deliveries : numpy.ndarray
        (F, K) data each future slot delivers.
    x_max : numpy.ndarray
        (K,) the most data that can be left at the window's end.
    x_now : numpy.ndarray
        (K,) what the iterate leaves there.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        (FUTURE_PIECES, K) slopes and intercepts.
    """
    k = np.shape(x_max)[0]
    slopes = np.zeros((FUTURE_PIECES, k))
    intercepts = np.zeros((FUTURE_PIECES, k))
    reached = np.cumsum(deliveries, axis=0) - deliveries  # D_k(n), zero for the first
    for user in range(k):
        high = max(float(x_max[user]), 0.0)
        now = min(max(float(x_now[user]), 0.0), high)
        nodes = np.array([0.0, 0.5 * now, now, 0.5 * (now + high), high])
        values = np.array(
            [float(weights[:, user] @ np.maximum(x - reached[:, user], 0.0)) for x in nodes]
        )
        lengths = np.diff(nodes)
        useful = lengths > 1e-12 * max(high, 1.0)
        if useful.any():
            chord_slopes = np.diff(values)[useful] / lengths[useful]
            chord_intercepts = values[:-1][useful] - chord_slopes * nodes[:-1][useful]
        else:  # nothing can be left at the window's end: the cost is 0
            chord_slopes, chord_intercepts = np.zeros(1), np.zeros(1)
        count = chord_slopes.size
        slopes[:count, user], slopes[count:, user] = chord_slopes, chord_slopes[-1]
        intercepts[:count, user] = chord_intercepts
        intercepts[count:, user] = chord_intercepts[-1] - 1.0 - np.arange(FUTURE_PIECES - count)
    return slopes, intercepts


def progress_values(context, iterate, window: Window, params: ProgressParams) -> dict:
    """Values of the remaining-data parameters of a window at the iterate (data in bit units).

    The start is the model's L_k(s). Completion is imposed in the slot where the iterate
    finishes the user, or, if that is after the window, on what the window leaves (see the
    module docstring), with a margin of less than what the iterate over-delivers, so the
    iterate itself stays strictly feasible.
    """
    unit = context.units.bits
    s, w, plan_slots, stop = window.start, window.size, window.plan_slots, window.stop
    remaining = iterate.remaining_bits  # (N+1, K)
    delivered = iterate.delivered_bits  # (N, K)
    k = remaining.shape[1]
    start = remaining[s] / unit
    spare = delivered[s:].sum(axis=0) / unit - start
    # At most what the iterate over-delivers, less some room: with the margin equal to it, a
    # user already at full power would be pinned to the iterate's data (no interior point).
    margin = np.clip(
        context.settings.relative_margin * context.scenario.task_bits / unit,
        0.0,
        (1.0 - ROOM) * spare,
    )

    # Never binding where nothing is imposed: L_k(n) <= L_k(s) + n, as delivered(n) >= -1.
    loose = start + w + 2.0
    finish_cap = np.broadcast_to(loose, (w, k)).copy()
    end_cap = loose.copy()
    finish_slot = iterate.active.sum(axis=0)  # the first slot that starts with nothing left
    for user in np.flatnonzero(start > 0.0):
        if finish_slot[user] <= stop:
            finish_cap[finish_slot[user] - 1 - s, user] = -margin[user]
        else:
            future = delivered[stop:plan_slots, user].sum() / unit
            end_cap[user] = max(future - margin[user], 0.0)

    future_weights = context.delay_weight_per_bit(remaining[stop:plan_slots]) * unit
    future_deliveries = delivered[stop:plan_slots] / unit
    # Interpolate over what L_k(s+W) can be: at most L_k(s), and at most what the end allows;
    # beyond that the chords would be steep where no solution goes, and ill-conditioned.
    slopes, intercepts = future_cost_pieces(
        future_weights, future_deliveries, np.minimum(start, end_cap), remaining[stop] / unit
    )
    weights = np.zeros((w - 1, k))
    inside = context.delay_weight_per_bit(remaining[s + 1 : stop]) * unit
    weights[: inside.shape[0]] = inside
    return {
        params.start_remaining: start[None, :],
        params.finish_cap: finish_cap,
        params.end_cap: end_cap[None, :],
        params.weights: weights,
        params.future_slope: slopes,
        params.future_intercept: intercepts,
    }


def delivered_or_idle(bits, active) -> np.ndarray:
    """Per-slot data of a window's fixed part: the model's where active, `IDLE_DELIVERY` where
    the user is idle (see its comment)."""
    return np.where(active, bits, IDLE_DELIVERY)


def pad_rows(array, rows: int, *, edge: bool = False) -> np.ndarray:
    """The array extended to `rows` rows for a window's dead slots: zeros, or the last row."""
    array = np.asarray(array)
    missing = rows - array.shape[0]
    if missing <= 0:
        return array
    fill = (
        np.repeat(array[-1:], missing, axis=0)
        if edge
        else np.zeros_like(array[:1]).repeat(missing, axis=0)
    )
    return np.concatenate([array, fill])
