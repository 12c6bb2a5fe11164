"""A certified lower bound on the cost U_c of every feasible plan (issue 11).

`lower_bound(scenario, scheme)` returns a number that no plan P1 allows can beat: every plan
that `model.evaluate` finds feasible (every constraint met in every slot, no data left) costs
at least `Bound.value`, whatever its trajectory, powers, CPU frequencies and SIC order. It is
built from relaxations only; each step below says what it gives up. docs/lower-bound.md writes
the same argument out with its inequalities.

Units inside: bits per slot for rates (`offloaded_bits` of a rate), slots for delay, SI at the
boundary. K users, slot length delta, task L per user, L' = L - FINISHED_BELOW_BITS (a user
with less than a bit left has finished).

The argument
------------
(A1) **Positions.** q_S(0) is the scenario's start (within `START_TOLERANCE_M`); each step is at
     most V_max delta (eq. (26a), eq:1a, up to `FEASIBILITY_RTOL`), so in slot n the UAV is within n
     V_max delta of q_S(0); from slot 1 on its altitude is in [Z_min, Z_max] (eq. (26d), eq:1d) and
     it keeps d_min from the eavesdropper's disk (eq. (26b), eq:1b, docs/model.md rule 6). The
     horizontal plane is cut into the box B spanned by the users and q_S(0); a position outside B is
     worth no more than the point of B's rim it clamps to (that point is nearer every user
     horizontally and no farther from q_S(0), so it is reachable no later), which is why rim cells
     take their elevation bound down to 0 degrees. B x [Z_min, Z_max] is cut into cells; a cell is
     reachable from the first slot n at which its nearest point is within n V_max delta.
(A2) **Channel ceilings.** The gain of eq. (3) (ChannelGain) from a user to any point of a cell is
     at most the gain at the cell's least 3-D distance with the least excess path loss over the
     cell's elevations (free-space loss grows with distance, the excess is monotone in the
     elevation): `cell_gain_ceiling`. No position assumption about E or the SIC order is made
     here.
(A3) **Eavesdropper.** R^ub_{k,E} of the model is at least its value with every user that
     counts as interference at E (`weaker_everywhere`) sending at P_max: interference only
     lowers E's rate, and no other user is ever counted.
(A3') **R^sec_min.** A transmission below R^sec_min breaks eq. (13) (ratesec), so a user whose
     secrecy ceiling alone at P_max in a cell (A2's gain, no interference at the UAV, A3's E)
     is below R^sec_min delta never sends from that cell: its SNR ceiling there is 0 in
     everything below (`_secure_cells_only`).
(A4) **What a slot can deliver.** In one slot at one cell, for every set T of users,
     NOMA: sum_{k in T} L^off_k <= delta [B log2(1 + sum_{k in T'} h_k p_k / sigma^2)
     - sum_{k in T'} R^ub_{k,E}] for the subset T' of T with a positive secrecy rate (the SIC
     rates of any subset of the transmitters sum to at most their own multiple-access
     capacity, whatever the decoding order); with E's rates bounded by (A3) the right-hand
     side is a concave function of the powers minus a separable concave one, and its maximum
     over [0, P_max]^T' lies at a vertex (`vertex_sum_ceiling_bits`): sending at 0 or P_max.
     TDMA: each user has its own 1/K share, so sum_{k in T} L^off_k <= sum_{k in T} c_k with
     c_k the user's secrecy ceiling at P_max. Both: the UAV's CPU caps the credited bits,
     sum_k L^off_k <= F_S^max delta / C_S (eq. (17) (Lkoff)); local computing adds at most
     delta F_max / C_k per user (eq. (14a) (L_local)). Any vector x in this polytope satisfies
     sum_k w_k x_k <= sum_j (w_(j) - w_(j+1)) f(T_j) for weights w >= 0 sorted in decreasing
     order and T_j the j users of largest weight (`weighted_capacity`).
(A5) **Endurance.** Each serving slot costs at least delta min_v P_v(v) of flight energy
     (`least_propulsion_power_w`, certified on intervals of speed) and the mission may not
     spend more than E_S^max - E_S^min (eq. (20) (ESN)), so nothing is offloaded from slot
     M = floor(budget / (delta min P_v)) on.
(A6) **Makespans.** For a set S of users and weights w >= 0, the last of S to finish needs n
     slots with sum_{m<n} h_m(w) >= sum_{k in S} w_k L', h_m(w) the largest weighted delivery
     (A4) over the cells reachable in slot m (A1, A5): `makespan_slots`.
(A7) **Completion order.** With the users sorted by completion, the i-th completion is no
     earlier than the makespan of the first i users (A6) or of any subset of them:
     sum_k n_k >= sum_i T(P_i) for the prefixes P_i of the order (the chain bound).
     For a fixed order with suffix sets A_1 = all, ..., A_K = {last}, and any weights
     lambda >= 0, sum_k n_k = sum_m |A(m)| >= lambda . L' + sum_m (|A(m)| - h_m(lambda|A(m)))
     because every user receives L' while it is active; with lambda scaled so that every term
     is >= 0 once the whole box is reachable, each term is bounded below by the least over the
     sets that can be active in slot m (A_i only from slot T(P_i) on). The order is unknown:
     the bound is the least over all K! orders (or the chain bound alone, where K! exceeds
     `max_orders`); past `MAX_EXAMINED_ORDERS` orders examined by increasing chain sum, the
     rest are bounded by the next chain sum. Each order's lambda comes from a cutting-plane
     LP on a coarse grid (a heuristic: any lambda is valid) and is then certified on the fine
     grid.
(A8) **Whole slots.** Delay counts whole slots a user starts with data (docs/model.md rule 5), so
     each makespan is rounded up to an integer number of slots.
(A8') **Bit count.** Every user receives L' while it is active: each active user-slot computes
     at most l = delta F_max / C_k locally, and the UAV credits at most C bits a slot
     (F_S^max delta / C_S, and no more than the best cell's delivery to all users, A4) in at
     most min(M, T) slots (A5; T = max_k n_k <= sum_k n_k). So K L' <= l sum_k n_k +
     C min(M, sum_k n_k), which bounds sum_k n_k =: S from below (`count_slots`); the delay
     part is the larger of this and A7's, the value the larger of alpha S and A9's. It binds
     for tasks so large that most bits are computed locally.
(A9) **Energy.** A user can save energy by computing slowly and sending at low power, so
     energy alone has no useful lower bound; it is priced against delay instead. In units of
     K U_c, alpha = w_2 c_T delta per user-slot and beta = w_1 c_E per joule, A7 becomes
     alpha sum_k n_k + beta E_c >= lambda . L' + sum_m (alpha |A(m)| - g_m(lambda|A(m))) with
     g_m the largest value a slot can reach net of the energy it costs (`_energy_capacity`:
     closed-form optima of each user's rate less its transmit and computing energy, the NOMA
     sum rate's power, and their least). The delay-only weights are scaled up by the largest
     s that keeps every term >= 0; the excess over the delay-only bound is the energy part.

(R)  **Any K.** A4-A7 enumerate the 2^K sets of users; beyond `EXACT_MAX_USERS` users the
     relaxed bound of `relaxed_chain_slots` is used instead: A7's chain over set sizes, the
     i-th completion no earlier than the least makespan of any i users (sum rate of the i
     largest SNR ceilings less the i smallest E rates, the i largest single-user ceilings,
     weighted ceilings, the i-th least makespan alone); delay only.

Infinite gains: a user E can sit on (h^ub_{k,E} = inf) never has a positive secrecy rate and
is dropped from every set (`Bound.insecure_users`); a cell touching a user at altitude 0
(a tiny Z_min, within the altitude tolerance) has an infinite ceiling that only the UAV's
CPU caps, and energy is then not priced.

Parts: `Bound.delay_part` is a bound on the delay cost w_2 c_T T_c / K of every feasible plan
on its own; `Bound.energy_part` is what pricing energy adds to it, so the sum (`Bound.value`)
bounds U_c. Neither part is a bound on the energy cost on its own.

What limits tightness: the convexified slot (A4, A7): a slot's delivery is bounded by its best
cell and powers independently of the others, so the bound is in effect the best sequential
schedule, each user served at its ceiling, with no price for the powers and positions that
serve one user while hurting another (NOMA interference at the UAV) and almost none for
travel; see docs/lower-bound.md for the measured contributions.
"""

from __future__ import annotations

import heapq
import itertools
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linprog

from model.channel import channel_gain, distance_m, elevation_deg, mean_path_loss_db
from model.computing import (
    FINISHED_BELOW_BITS,
    local_bits,
    local_energy_j,
    offloaded_bits,
    transmit_energy_j,
)
from model.cost import delay_price, energy_price
from model.plan import START_TOLERANCE_M
from model.propulsion import blade_power_w, induced_power_w, parasite_power_w
from model.rates import eve_channels, eve_worst_case_sinr, rate_bps, secrecy_rate_bps, uav_sinr
from model.transition import FEASIBILITY_RTOL, check_scheme, time_share

__all__ = [
    "Bound",
    "cell_gain_ceiling",
    "certified_gap",
    "count_slots",
    "least_propulsion_power_w",
    "lower_bound",
    "vertex_sum_ceiling_bits",
    "weighted_capacity",
]

# Every tolerance the model grants a feasible plan (FEASIBILITY_RTOL on each bound,
# START_TOLERANCE_M on q_S(0)) is widened by these margins, and every ceiling is inflated by
# CEILING_RTOL, so that floating-point rounding can only loosen the bound, never break it.
RELAXED_RTOL = 10.0 * FEASIBILITY_RTOL
START_SLACK_M = 2.0 * math.sqrt(3.0) * START_TOLERANCE_M
CEILING_RTOL = 1e-9

# The fine grid of the certificate and the coarse grid of the heuristic LPs. [m]
DEFAULT_CELL_M = 5.0
DEFAULT_LAYER_M = 2.5
COARSE_FACTOR = 2.0
# A grid holds at most this many (cell, subset) values; beyond it cells are made coarser.
MAX_TABLE_ENTRIES = 3_000_000
# Orders enumerated at most (K! for K users: K <= 8); beyond, the chain bound alone is used.
DEFAULT_MAX_ORDERS = 40_320
# Orders given their Lagrangian bound at most (A7): K <= 6 never reaches it (at most 221 of 720
# on the layouts measured); beyond, the rest keep their chain sums, and the bound stays valid.
MAX_EXAMINED_ORDERS = 400
# Intervals of speed in the certified minimum of the propulsion power.
SPEED_INTERVALS = 4000
# Cutting planes: rounds at most, cuts added per set and round, violation accepted.
CUT_ROUNDS = 40
CUTS_PER_ROUND = 3
CUT_TOLERANCE = 1e-4


@dataclass(frozen=True, eq=False)
class Bound:
    """A lower bound on U_c valid for every feasible plan, with its parts and its argument.

    ``value = delay_part + energy_part``, both in the cost's units: ``delay_part`` is
    w_2 c_T delay_s / K, itself a lower bound on the delay term of eq. (25) (AverCost) of every
    feasible plan; ``energy_part`` is what pricing energy against delay adds (step A9), so only
    the sum bounds U_c (no plan's energy term alone need exceed it).
    """

    value: float  # the bound on U_c
    delay_part: float  # w_2 c_T delay_s / K: a bound on the delay term alone
    energy_part: float  # what pricing energy adds (A9); value - delay_part
    delay_s: float  # lower bound on T_c, the users' delay summed over users [s]
    user_delay_s: np.ndarray  # (K,) each user's own least delay (alone, A6 with S = {k}) [s]
    scheme: str
    arguments: dict[str, tuple[str, ...]]  # part -> the steps it rests on
    # "orders" (A7 over every order), "chain" (A7's chain bound alone) or "relaxed" (step R)
    method: str
    order: tuple[int, ...]  # the completion order (users from 1) attaining it; () if relaxed
    chain_delay_s: float  # the chain bound on T_c (A7), <= delay_s
    serving_slots_max: int  # M of (A5)
    cells: int  # cells of the fine grid
    seconds: float  # wall time of the call [s]
    insecure_users: tuple[int, ...] = ()  # users (from 1) E can sit on: never a secure rate
    # Completion orders (users from 1) a plan might follow, most promising first: `order`, then
    # the others by their chain sum (A7); starts for SCA/BCD (`solvers.baselines.serial_plan`).
    ranked_orders: tuple[tuple[int, ...], ...] = ()
    details: dict = field(default_factory=dict, repr=False)

    def to_dict(self) -> dict:
        """Plain numbers for JSON; `lower_bound` at the top level."""
        return {
            "lower_bound": self.value,
            "scheme": self.scheme,
            "delay_part": self.delay_part,
            "energy_part": self.energy_part,
            "delay_s": self.delay_s,
            "user_delay_s": self.user_delay_s.tolist(),
            "method": self.method,
            "order": list(self.order),
            "chain_delay_s": self.chain_delay_s,
            "serving_slots_max": self.serving_slots_max,
            "cells": self.cells,
            "insecure_users": list(self.insecure_users),
            "ranked_orders": [list(order) for order in self.ranked_orders],
            "arguments": {part: list(steps) for part, steps in self.arguments.items()},
            "seconds": self.seconds,
        }


def certified_gap(cost, bound_value):
    """How far a feasible plan of `cost` can be above the best plan, at most: cost / bound - 1.

    Broadcasts over arrays; NaN where the bound is not positive (no ratio to speak of) or the
    cost is not finite (no feasible plan). The cost must be a feasible plan's: an infeasible
    plan may be cheaper than the bound and has no gap."""
    cost = np.asarray(cost, dtype=float)
    bound_value = np.asarray(bound_value, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        gap = np.where((bound_value > 0.0) & np.isfinite(cost), cost / bound_value - 1.0, np.nan)
    return gap if gap.ndim else float(gap)


ARGUMENTS = {
    "delay": (
        "A1 reach: slot n within n V_max delta of q_S(0), altitude box, d_min from the disk",
        "A2 gain ceiling per cell: least distance, least excess loss over its elevations",
        "A3 eavesdropper rate at least its value with every counted interferer at P_max",
        "A3' a user whose secrecy ceiling in a cell is below R^sec_min never sends from it",
        "A4 per slot: NOMA multiple-access sum rate at vertex powers / TDMA time shares, "
        "UAV CPU cap, local computing at F_max",
        "A5 endurance: no offloading after budget / (delta min P_v) slots",
        "A6 makespan of each set of users by weighted capacity",
        "A7 completion order: chain of prefix makespans; Lagrangian bound per order, "
        "least over all orders",
        "A8 whole slots: makespans rounded up",
        "A8' bit count: K L' <= local bits per active user-slot x sum_k n_k + the UAV's "
        "bits per slot x min(endurance, sum_k n_k)",
    ),
    "energy": (
        "A9 energy priced against delay: weights scaled while each slot's value net of its "
        "least energy (closed-form power and CPU optima) stays below its delay cost",
    ),
}

RELAXED_ARGUMENTS = {
    "delay": (
        *ARGUMENTS["delay"][:4],
        "A4 per slot and set size i: the i largest SNR ceilings' sum rate less the i smallest "
        "eavesdropper rates (NOMA), the i largest single-user ceilings, UAV CPU cap, local "
        "computing at F_max",
        ARGUMENTS["delay"][5],
        "R chain over set sizes: the i-th completion no earlier than the least makespan of "
        "any i users (unweighted, weighted, and the i-th least makespan alone)",
        *ARGUMENTS["delay"][8:10],
    ),
}


# --- physics helpers (the model's functions, evaluated at the bounds of a cell) ------------------
def cell_gain_ceiling(scenario, users_xy_m, low_m, high_m, rim=None):
    """Upper bound of the ground-to-air gain h_{k,S} over each cell of a grid. [1]

    A helper of the bound, not of the model: the model's eq. (2) (Avepthloss) evaluated at the
    cell's least 3-D distance and at the elevation of least excess loss. The free-space term grows
    with the distance, and the excess P_LoS (eta_LoS - eta_NLoS) + eta_NLoS is monotone in the
    elevation (P_LoS is), so its least value over the cell's elevation range is at one end of
    it. A rim cell (`rim`) stands for every point outside the box that clamps into it (step
    A1), whose elevation may be anything down to 0.

    Parameters
    ----------
    scenario : Scenario
    users_xy_m : array_like
        (K, 2) user positions. [m]
    low_m, high_m : array_like
        (M, 3) lower and upper corners of the cells. [m]
    rim : array_like of bool, optional
        (M,) cells on the rim of the box.

    Returns
    -------
    numpy.ndarray
        (M, K) gain ceilings. [1]
    """
    users = np.asarray(users_xy_m, dtype=float)
    low = np.asarray(low_m, dtype=float)
    high = np.asarray(high_m, dtype=float)
    ux, uy = users[:, 0], users[:, 1]
    x0, x1 = low[:, 0:1], high[:, 0:1]
    y0, y1 = low[:, 1:2], high[:, 1:2]
    near_x = np.maximum(np.maximum(x0 - ux, ux - x1), 0.0)
    near_y = np.maximum(np.maximum(y0 - uy, uy - y1), 0.0)
    far_x = np.maximum(np.abs(ux - x0), np.abs(ux - x1))
    far_y = np.maximum(np.abs(uy - y0), np.abs(uy - y1))
    near_m, far_m = np.hypot(near_x, near_y), np.hypot(far_x, far_y)
    z_low, z_high = np.maximum(low[:, 2:3], 0.0), high[:, 2:3]
    least_distance = distance_m(near_m, z_low)
    low_elevation = elevation_deg(far_m, z_low)
    if rim is not None:
        low_elevation = np.where(np.asarray(rim)[:, None], 0.0, low_elevation)
    high_elevation = elevation_deg(near_m, z_high)
    s = scenario
    constants = (
        s.carrier_hz,
        s.los_excess_loss_db,
        s.nlos_excess_loss_db,
        s.los_env_a,
        s.los_env_b,
    )
    with np.errstate(divide="ignore"):  # a cell touching a user at altitude 0: loss -inf
        least_loss_db = np.minimum(
            mean_path_loss_db(least_distance, low_elevation, *constants),
            mean_path_loss_db(least_distance, high_elevation, *constants),
        )
    return channel_gain(least_loss_db) * (1.0 + CEILING_RTOL)


def vertex_sum_ceiling_bits(snr_at_uav, rate_at_eve_bps, bandwidth_hz, slot_s):
    """Bits a set of NOMA users can offload together in a slot, for every set (step A4).

    For a set T, the largest over powers in [0, P_max]^T of delta [B log2(1 + sum_T snr_k t_k)
    - sum_T R_{k,E}(t_k)] with R_{k,E} concave in t_k: along a direction that keeps
    sum snr_k t_k fixed the first term is constant and minus the second is convex, so the
    maximum is where all but one t_k are 0 or 1, and along the last one the derivative has a
    constant sign; hence the maximum is at a vertex, every user at 0 or P_max. Then the
    largest over the subsets of T (a user with no positive secrecy rate offloads nothing).

    Parameters
    ----------
    snr_at_uav : array_like
        (..., K) received SNR h_k P_max / sigma_S^2 of each user (ceilings). [1]
    rate_at_eve_bps : array_like
        (K,) lower bound of R^ub_{k,E} at P_max (step A3). [bit/s]
    bandwidth_hz, slot_s : float

    Returns
    -------
    numpy.ndarray
        (..., 2^K) the ceiling for each set, indexed by its bit mask (bit k = user k). [bit]
    """
    snr = np.asarray(snr_at_uav, dtype=float)
    k = snr.shape[-1]
    member = _subset_masks(k).astype(float)
    infinite = np.isinf(snr)
    if infinite.any():  # inf x 0 would make a NaN of every set without the user
        total_snr = np.where(infinite, 0.0, snr) @ member.T
        total_snr[(infinite @ member.T) > 0.0] = np.inf
    else:
        total_snr = snr @ member.T
    total_rate = rate_bps(total_snr, bandwidth_hz)
    value = offloaded_bits(total_rate - member @ np.asarray(rate_at_eve_bps), slot_s)
    return _subset_max(np.maximum(value, 0.0), k)


def least_propulsion_power_w(scenario, intervals: int = SPEED_INTERVALS) -> float:
    """A certified lower bound of min_v P_v(v) over [0, V_max] (step A5). [W]

    On each interval [v_i, v_{i+1}], P_v >= blade(v_i) + induced(v_{i+1}) + parasite(v_i):
    the blade and parasite terms grow with v and the induced term falls.
    """
    top = scenario.max_speed_mps * (1.0 + RELAXED_RTOL)
    v = np.linspace(0.0, top, intervals + 1)
    low = (
        blade_power_w(v[:-1], scenario)
        + induced_power_w(v[1:], scenario)
        + parasite_power_w(v[:-1], scenario)
    )
    return float(max(low.min(), 0.0))


def weighted_capacity(set_bits, weights, members):
    """Largest weighted delivery sum_k w_k x_k over a slot's polytope, for every cell (step A4).

    With the users of `members` sorted by decreasing weight and T_j the first j of them, any
    x with sum_{k in T} x_k <= f(T) for every T has sum_k w_k x_k = sum_j (w_(j) - w_(j+1))
    x(T_j) <= sum_j (w_(j) - w_(j+1)) f(T_j) (Abel summation; the weight differences are >= 0).

    Parameters
    ----------
    set_bits : numpy.ndarray
        (2^K, M) f(T) of every set and cell, a set's row contiguous (gathering the prefixes'
        rows is several times faster than gathering columns of the cells' rows). [bit]
    weights : numpy.ndarray
        (K,) weights w >= 0 (only those of `members` count).
    members : sequence of int
        The users the weights apply to.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray, numpy.ndarray)
        (M,) the bound per cell; (n,) the members in decreasing order of weight; (M, n) the
        f(T_j) of the prefixes (their increments are a maximising x).
    """
    members = np.asarray(members, dtype=int)
    order = members[np.argsort(-weights[members], kind="stable")]
    prefixes = np.cumsum(1 << order)
    sorted_w = weights[order]
    steps = sorted_w - np.append(sorted_w[1:], 0.0)
    prefix_bits = set_bits[prefixes]
    return steps @ prefix_bits, order, prefix_bits.T


# --- the bound ----------------------------------------------------------------------------------
METHODS = ("auto", "exact", "relaxed")
# The most users the exact argument (subsets of users, steps A4-A7) takes: its time and memory
# grow as 2^K (and K! orders up to K = 5). Measured on a 2-core machine without AVX-512
# (random layout 0, NOMA, `benchmarks/bench_bound.py`): K = 5 2.4 s, 8 3.3 s, 10 6.5 s,
# 12 34 s, 13 91 s, 14 > 200 s; beyond 10 the grid is also coarsened so much (47 m cells at
# K = 10, 142 m at 13) that the relaxed bound on the default grid is as tight or tighter.
EXACT_MAX_USERS = 10
# The relaxed bound's grid is made coarser beyond this many cells (its time grows as cells x K
# log K: about 20 s at K = 100 on the default grid's 2e5 cells); its (cell, user) values are
# computed in chunks of `RELAXED_CHUNK_CELLS` cells, so memory stays at a few hundred MB.
MAX_RELAXED_CELLS = 400_000
RELAXED_CHUNK_CELLS = 8192


def lower_bound(
    scenario,
    scheme: str = "noma",
    *,
    cell_m: float = DEFAULT_CELL_M,
    layer_m: float = DEFAULT_LAYER_M,
    max_orders: int = DEFAULT_MAX_ORDERS,
    max_examined: int = MAX_EXAMINED_ORDERS,
    method: str = "auto",
) -> Bound:
    """A lower bound on the cost U_c of every feasible plan (see the module docstring).

    Parameters
    ----------
    scenario : Scenario
    scheme : {"noma", "tdma"}
    cell_m : float
        Horizontal size of the certificate's cells; finer is tighter and slower (any size is
        valid). It is made coarser where the table would exceed `MAX_TABLE_ENTRIES` (exact) or
        `MAX_RELAXED_CELLS` cells (relaxed). [m]
    layer_m : float
        Thickness of the altitude layers. [m]
    max_orders : int
        Enumerate the K! completion orders (step A7) when there are at most this many;
        otherwise use the chain bound alone (exact method only).
    max_examined : int
        Orders given their own Lagrangian bound at most, by increasing chain sum; the rest are
        bounded by the next one's chain sum (any value >= 0 gives a valid bound).
    method : {"auto", "exact", "relaxed"}
        "exact": the argument over every set of users (A4-A9), exponential in K and so
        refused beyond `EXACT_MAX_USERS` users; "relaxed": the bound over set sizes instead of
        sets (`relaxed_chain_slots`, step R), polynomial in K, delay only; "auto": exact up to
        `EXACT_MAX_USERS` users, relaxed beyond.

    Returns
    -------
    Bound

    Raises
    ------
    ValueError
        For an unknown scheme or method (naming it and the allowed ones), a non-positive cell
        size, or "exact" with more than `EXACT_MAX_USERS` users (naming K and the limit).
    """
    started = time.perf_counter()
    check_scheme(scheme)
    for name, value in (("cell_m", cell_m), ("layer_m", layer_m)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
            raise ValueError(f"{name} = {value!r} is not allowed; allowed: a number > 0 [m]")
    if method not in METHODS:
        raise ValueError(f"method = {method!r} is not allowed; allowed: {', '.join(METHODS)}")
    if not (isinstance(max_examined, int) and max_examined >= 0):
        raise ValueError(
            f"max_examined = {max_examined!r} is not allowed; allowed: an integer >= 0"
        )
    s = scenario
    k = s.num_users
    if method == "exact" and k > EXACT_MAX_USERS:
        raise ValueError(
            f"method = 'exact' with num_users = {k} is not allowed; allowed: num_users in "
            f"[1, {EXACT_MAX_USERS}] (its time and memory grow as 2^K); use method 'relaxed' "
            "or 'auto'"
        )
    exact = method == "exact" or (method == "auto" and k <= EXACT_MAX_USERS)
    need_bits = max(s.task_bits - FINISHED_BELOW_BITS, 0.0)
    least_power_w = least_propulsion_power_w(s)
    if least_power_w > 0.0:
        serving_max = math.floor(
            s.uav_energy_budget_j / (least_power_w * s.slot_s) * (1.0 + RELAXED_RTOL)
        )
    else:
        serving_max = math.inf
    # Units of K U_c: alpha per user-slot of delay, beta per joule (eq. (25) (AverCost)).
    alpha = delay_price(s) * s.slot_s
    beta = energy_price(s)
    insecure = _eve(s, scheme).insecure
    if not exact:
        relaxed = relaxed_chain_slots(s, scheme, cell_m, layer_m, serving_max, need_bits)
        slots = max(
            relaxed.slots,
            count_slots(k, need_bits, _local_bits_per_slot(s), _cpu_cap_bits(s), serving_max),
        )
        delay_part = alpha * slots / k
        return Bound(
            value=delay_part,
            delay_part=delay_part,
            energy_part=0.0,
            delay_s=s.slot_s * slots,
            user_delay_s=relaxed.user_slots * s.slot_s,
            scheme=scheme,
            arguments=dict(RELAXED_ARGUMENTS),
            method="relaxed",
            order=(),
            chain_delay_s=s.slot_s * relaxed.slots,
            serving_slots_max=int(min(serving_max, np.iinfo(np.int64).max)),
            cells=relaxed.cells,
            seconds=time.perf_counter() - started,
            insecure_users=tuple(int(user) + 1 for user in np.flatnonzero(insecure)),
            details={"orders_examined": 0, "cell_m": relaxed.cell_m},
        )
    fine = _capacity_tables(s, scheme, cell_m, layer_m, serving_max)
    coarse = _capacity_tables(s, scheme, COARSE_FACTOR * cell_m, layer_m, serving_max)
    if not np.isfinite(fine.snr_per_w).all() or not np.isfinite(coarse.snr_per_w).all():
        # A cell touching a user at altitude 0 has an infinite gain ceiling: the energy steps'
        # closed forms (A9) have no finite optimum there, so energy is not priced (a part of 0
        # is valid: U_c is at least its delay term).
        beta = 0.0

    makespans = _chain_makespans(fine, coarse, need_bits)
    chain_slots, chain_order = _best_chain(makespans, k)
    method, order, examined = "chain", chain_order, 0
    total = delay_only = alpha * chain_slots
    if math.factorial(k) <= max_orders and alpha > 0.0:
        total, delay_only, order, examined = _least_over_orders(
            fine, coarse, need_bits, makespans, (alpha, beta), max_examined
        )
        total, delay_only = max(total, alpha * chain_slots), max(delay_only, alpha * chain_slots)
        method = "orders"
    # A8': the bits counted, the UAV's per slot no more than the best cell delivers to everyone.
    uav_bits = min(_cpu_cap_bits(s), float(fine.set_bits[-1].max(initial=0.0)))
    counted = alpha * count_slots(k, need_bits, fine.local_bits, uav_bits, serving_max)
    total, delay_only = max(total, counted), max(delay_only, counted)
    delay_s = s.slot_s * (delay_only / alpha if alpha > 0.0 else chain_slots)
    delay_part = delay_only / k
    energy_part = max(total - delay_only, 0.0) / k
    alone = np.array([makespans[1 << user] for user in range(k)]) * s.slot_s
    return Bound(
        value=delay_part + energy_part,
        delay_part=delay_part,
        energy_part=energy_part,
        delay_s=delay_s,
        user_delay_s=alone,
        scheme=scheme,
        arguments=dict(ARGUMENTS),
        method=method,
        order=tuple(int(user) + 1 for user in order),
        chain_delay_s=s.slot_s * chain_slots,
        serving_slots_max=int(min(serving_max, np.iinfo(np.int64).max)),
        cells=fine.cells,
        seconds=time.perf_counter() - started,
        insecure_users=tuple(int(user) + 1 for user in np.flatnonzero(insecure)),
        ranked_orders=_ranked_orders(order, makespans, k, max_orders),
        details={"orders_examined": examined, "cell_m": fine.cell_m},
    )


# How many completion orders `Bound.ranked_orders` lists at most.
RANKED_ORDERS = 5


def _ranked_orders(order, makespans, k: int, max_orders: int) -> tuple[tuple[int, ...], ...]:
    """`order` first, then the other orders by increasing chain sum (those K! orders where
    there are at most `max_orders`), `RANKED_ORDERS` in all, users from 1."""
    ranked = [tuple(order)]
    if math.factorial(k) <= max_orders:
        orders = list(itertools.permutations(range(k)))
        sums = [sum(makespans[mask] for mask in np.cumsum([1 << u for u in o])) for o in orders]
        for index in np.argsort(sums, kind="stable"):
            if len(ranked) >= RANKED_ORDERS:
                break
            if orders[index] != ranked[0]:
                ranked.append(orders[index])
    return tuple(tuple(int(user) + 1 for user in one) for one in ranked)


@dataclass(frozen=True, eq=False)
class RelaxedChain:
    """What `relaxed_chain_slots` returns: the bound on sum_k n_k and its parts."""

    slots: float  # lower bound on sum_k n_k, user-slots
    completion_slots: np.ndarray  # (K,) lower bound on the i-th completion n_(i), slots
    user_slots: np.ndarray  # (K,) each user's least makespan alone (A6 with S = {k}), slots
    cells: int
    cell_m: float


def relaxed_chain_slots(scenario, scheme, cell_m, layer_m, serving_max, need_bits) -> RelaxedChain:
    """Step R: the chain bound of A7 over set sizes instead of sets; time and memory
    polynomial in K (K log K per cell).

    With the users sorted by completion and P_i the first i of them, n_(i) is at least
    T(P_i) (A6), and T(P_i) is at least the least makespan over every set of i users. For
    that, the largest delivery over the sets of i users is bounded at each cell, in three ways
    (each a true bound for every set of i users; any of them is valid, their largest is used):

    (R1) unweighted: a set T of i users gets at most
         F(i) = min(C_S, max_{j<=i} delta [B s log2(1 + S_j) - R_j]^+, sum of the i largest
         c_k) + i l, with S_j the sum of the j largest SNR ceilings at the cell, R_j the sum of
         the j smallest eavesdropper rates (A3), c_k the user's secrecy ceiling alone, C_S the
         UAV's CPU cap and l the local bits: A4's vertex bound of a subset T' of j users
         replaced by its largest SNRs and smallest E rates, and the multiple-access sum rate
         is at most the sum of the single-user rates (log2(1 + x) is subadditive). With TDMA,
         only the second and last terms (a user's share is its own). Every user of P_i
         receives L', so the first n slots must deliver i L' (the least n is T_i^(1)).
    (R2) weighted: with fixed weights w_k > 0 (1 / the user's ceiling straight above it at
         Z_min, plus l), sum_{k in T} w_k x_k <= the sum of the i largest w_k (c_k + l) at the
         cell, and sum_{k in P_i} w_k L' >= L' times the sum of the i smallest w_k (T_i^(2)).
    (R3) alone: P_i holds i users, so its last one needs at least the i-th least makespan
         alone, T({k}) of A6 (the same number as the exact method's on the same grid).

    Each slot's bound is the largest over the cells reachable in it (A1) until M (A5), local
    computing alone after; each makespan is rounded up (A8). n_(i) >= n_(i-1), so the running
    maximum over i is taken, and sum_k n_k >= sum_i max(T_i^(1), T_i^(2), T_i^(3)). Energy is
    not priced (U_c is at least its delay term). What it gives up against the exact method:
    the structure of the sets (the i users of a prefix are not all the best ones at every
    cell) and the Lagrangian of A7 per order.

    Parameters
    ----------
    scenario : Scenario
    scheme : {"noma", "tdma"}
    cell_m, layer_m : float
        The grid of A1 (made coarser beyond `MAX_RELAXED_CELLS` cells). [m]
    serving_max : float
        M of step A5, slots.
    need_bits : float
        L', bits.

    Returns
    -------
    RelaxedChain
    """
    s = scenario
    k = s.num_users
    grid = _grid(s, cell_m, layer_m, serving_max, 1, MAX_RELAXED_CELLS)
    eve = _eve(s, scheme)
    cap = _cpu_cap_bits(s)
    local = _local_bits_per_slot(s)
    per_bit = s.slot_s * s.bandwidth_hz * eve.share  # bits per unit of log2(1 + SNR)
    least_eve_bits = np.cumsum(np.sort(eve.rate_bps)) * s.slot_s  # delta R_j, (K,)
    weights = _relaxed_weights(s, eve, cap, local)
    full_slot = int(grid.reach.max()) if grid.reach.size else 0
    sizes = np.arange(1, k + 1)
    smallest_weights = np.cumsum(np.sort(weights))
    largest_weights = np.cumsum(-np.sort(-weights))
    # Per reach slot r: the largest per-set-size delivery over the cells first reachable in r,
    # at least what local computing alone delivers (a slot with no cell reachable still has it).
    unweighted = np.tile(sizes * local, (full_slot + 1, 1))
    weighted = np.tile(largest_weights * local, (full_slot + 1, 1))
    alone = np.full((full_slot + 1, k), local)
    for first in range(0, grid.reach.size, RELAXED_CHUNK_CELLS):
        part = slice(first, first + RELAXED_CHUNK_CELLS)
        snr = _secure_cells_only(
            s, _uav_snr(s, grid.low[part], grid.high[part], grid.rim[part], eve), eve
        )
        user_bits = _secrecy_bits(s, snr, eve, cap)  # (c, K), capped
        best_sum = np.cumsum(-np.sort(-user_bits, axis=1), axis=1)  # sum of the i largest c_k
        if scheme == "noma":
            top_snr = np.cumsum(-np.sort(-snr, axis=1), axis=1)
            vertex = np.maximum(per_bit * np.log2(1.0 + top_snr) - least_eve_bits, 0.0)
            vertex = np.maximum.accumulate(vertex * (1.0 + CEILING_RTOL), axis=1)
            best_sum = np.minimum(best_sum, vertex)
        cell_unweighted = np.minimum(best_sum, cap) + sizes * local
        cell_weighted = np.cumsum(-np.sort(-(weights * (user_bits + local)), axis=1), axis=1)
        reach = grid.reach[part]
        for table, values in (
            (unweighted, cell_unweighted),
            (weighted, cell_weighted),
            (alone, user_bits + local),
        ):
            np.maximum.at(table, reach, values)
    # Slot m may use every cell first reachable by m: running maxima over the reach slots.
    for table in (unweighted, weighted, alone):
        np.maximum.accumulate(table, axis=0, out=table)
    user_slots = np.array(
        [
            _slots_needed(
                alone[:full_slot, user], alone[full_slot, user], local, need_bits, serving_max
            )
            for user in range(k)
        ],
        dtype=float,
    )
    completion = np.sort(user_slots)
    for i in range(k):
        by_bits = _slots_needed(
            unweighted[:full_slot, i],
            unweighted[full_slot, i],
            sizes[i] * local,
            sizes[i] * need_bits,
            serving_max,
        )
        by_weights = _slots_needed(
            weighted[:full_slot, i],
            weighted[full_slot, i],
            local * largest_weights[i],
            need_bits * smallest_weights[i],
            serving_max,
        )
        completion[i] = max(completion[i], by_bits, by_weights)
    completion = np.maximum.accumulate(completion)
    return RelaxedChain(
        slots=float(completion.sum()),
        completion_slots=completion,
        user_slots=user_slots,
        cells=int(grid.reach.size),
        cell_m=grid.cell_m,
    )


def _relaxed_weights(s, eve: _Eve, cap, local):
    """Weights of (R2): 1 / (the user's secrecy ceiling at the point straight above it at
    Z_min, plus its local bits), a cheap stand-in for its best slot (any w > 0 is valid)."""
    above = np.column_stack([s.users_xy, np.full(s.num_users, s.min_altitude_m)])
    snr = _uav_snr(s, above, above, np.zeros(s.num_users, dtype=bool), eve)
    bits = np.diagonal(_secrecy_bits(s, snr, eve, cap)) + local
    finite = np.isfinite(bits) & (bits > 0.0)
    return np.where(finite, 1.0 / np.where(finite, bits, 1.0), 1.0 / max(local, 1e-30))


@dataclass(frozen=True, eq=False)
class _Tables:
    """What a grid says about every slot: for each kept cell, the slot from which it is
    reachable and f(T) for every set T (steps A1-A5); cells sorted by that slot."""

    set_bits: np.ndarray  # (2^K, M) f(T), bits per slot, the UAV's CPU cap included
    user_bits: np.ndarray  # (M, K) each user's secrecy ceiling alone, bits per slot
    reach_slot: np.ndarray  # (M,) first slot the cell can be occupied, sorted
    reachable_upto: np.ndarray  # (R,) cells reachable by slot m: reachable_upto[m] of them
    full_slot: int  # first slot from which every kept cell is reachable (R = full_slot)
    serving_max: float  # M of (A5)
    local_bits: float  # bits a user computes locally per slot at F_max
    cells: int
    cell_m: float
    snr_per_w: np.ndarray  # (M, K) gain ceiling / sigma_S^2 of each cell [1/W]
    eve_sinr_per_w: np.ndarray  # (K,) E's SINR per watt of the user, interferers at P_max [1/W]
    power_w: float  # P_max, widened by the tolerance [W]
    share: float  # the share of a slot a user transmits in
    scenario: object


@dataclass(frozen=True, eq=False)
class _Grid:
    """The cells of step A1: corners, rim flags and the first slot each can be occupied, for
    the kept cells only (not wholly within d_min of the disk, reachable before M)."""

    low: np.ndarray  # (M, 3) lower corners [m]
    high: np.ndarray  # (M, 3) upper corners [m]
    rim: np.ndarray  # (M,) on the rim of the box (stands for every point outside it)
    reach: np.ndarray  # (M,) first slot the cell can be occupied (int64)
    cell_m: float  # the horizontal cell size used [m]


def _grid(s, cell_m, layer_m, serving_max, entries_per_cell, max_entries) -> _Grid:
    """Step A1 on a grid of `cell_m` x `cell_m` x `layer_m` cells, made coarser while the
    cells times `entries_per_cell` exceed `max_entries` (what a table over them may hold)."""
    corners = np.vstack([s.users_xy, s.uav_start[None, :2]])
    box_low, box_high = corners.min(axis=0), corners.max(axis=0)
    z_nominal = s.max_altitude_m - s.min_altitude_m
    layers = max(1, math.ceil(z_nominal / layer_m - 1e-9))
    while True:
        nx = max(1, math.ceil((box_high[0] - box_low[0]) / cell_m - 1e-9))
        ny = max(1, math.ceil((box_high[1] - box_low[1]) / cell_m - 1e-9))
        if nx * ny * layers * entries_per_cell <= max_entries or (nx == 1 and ny == 1):
            break
        cell_m *= 1.25
    z_slack = max(RELAXED_RTOL * max(abs(s.min_altitude_m), abs(s.max_altitude_m)), 2e-6)
    x_edges = np.linspace(box_low[0], box_high[0], nx + 1)
    y_edges = np.linspace(box_low[1], box_high[1], ny + 1)
    z_edges = np.linspace(s.min_altitude_m - z_slack, s.max_altitude_m + z_slack, layers + 1)
    ix, iy, iz = (a.ravel() for a in np.meshgrid(np.arange(nx), np.arange(ny), np.arange(layers)))
    low = np.column_stack([x_edges[ix], y_edges[iy], z_edges[iz]])
    high = np.column_stack([x_edges[ix + 1], y_edges[iy + 1], z_edges[iz + 1]])
    rim = (ix == 0) | (ix == nx - 1) | (iy == 0) | (iy == ny - 1)

    # A1: the first slot a cell can be occupied.
    start = s.uav_start
    gap = np.maximum(np.maximum(low - start, start - high), 0.0)
    start_distance = np.sqrt(np.add.reduce(gap * gap, axis=1))
    step_m = s.max_speed_mps * s.slot_s * (1.0 + RELAXED_RTOL)
    reach = np.ceil(np.maximum(start_distance - START_SLACK_M, 0.0) / step_m * (1.0 - 1e-12))
    # A1: cells wholly closer than d_min to the disk (never a rim cell: a point outside the box
    # is judged by the rim cell it clamps to). Distance to a convex set is convex: its maximum
    # over a cell is at a corner.
    corner_points = np.stack(
        [np.where([(c >> b) & 1 for b in range(3)], high, low) for c in range(8)], axis=1
    )
    widest = s.eve_disk.distance_m(corner_points).max(axis=1)
    colliding = ~rim & (reach > 0) & (widest < s.min_eve_distance_m * (1.0 - RELAXED_RTOL))
    keep = ~colliding & (reach < serving_max)
    return _Grid(low[keep], high[keep], rim[keep], reach[keep].astype(np.int64), float(cell_m))


@dataclass(frozen=True, eq=False)
class _Eve:
    """Step A3 for each user: E's least rate at P_max and its SINR per watt, and the users E
    can sit on (an infinite worst-case gain: no power gives them a positive secrecy rate)."""

    rate_bps: np.ndarray  # (K,) lower bound of R^ub_{k,E} at P_max; 0 for an insecure user
    sinr_per_w: np.ndarray  # (K,) E's SINR per watt, interferers at P_max; 0 if insecure [1/W]
    insecure: np.ndarray  # (K,) bool: the user never transmits securely
    power_w: np.ndarray  # (K,) P_max widened by the tolerance [W]
    share: float  # the share of a slot a user transmits in


def _eve(s, scheme) -> _Eve:
    k = s.num_users
    share = time_share(scheme, k)
    power_w = np.full(k, s.max_tx_power_w * (1.0 + RELAXED_RTOL))
    eve = eve_channels(s)
    with np.errstate(divide="ignore", invalid="ignore"):
        sinr_at_eve = eve_worst_case_sinr(
            eve, power_w, s.jammer_power_w, s.noise_at_eve_w, noma=scheme == "noma"
        )
    # A user the eavesdropper can sit on (E at altitude 0 inside the user's reach of the
    # disk: h^ub_{k,E} = inf) has R^ub_{k,E} = inf at every power > 0, so it offloads nothing;
    # it is dropped from every set (rate and SNR 0), which every step below reads as "adds no
    # bits". Another user's SINR at E may be 0 then (an infinite interferer): still a lower
    # bound of its rate, as A3 needs.
    insecure = ~np.isfinite(eve.user_gain_ub) | ~np.isfinite(sinr_at_eve)
    sinr_at_eve = np.where(insecure, 0.0, sinr_at_eve)
    rate_at_eve = rate_bps(sinr_at_eve, s.bandwidth_hz, share) * (1.0 - CEILING_RTOL)
    return _Eve(
        rate_bps=rate_at_eve,
        sinr_per_w=sinr_at_eve / power_w * (1.0 - CEILING_RTOL),
        insecure=insecure,
        power_w=power_w,
        share=share,
    )


def _uav_snr(s, grid_low, grid_high, grid_rim, eve: _Eve):
    """(M, K) SNR ceilings h_k P_max / sigma_S^2 at the cells (step A2), 0 for an insecure user;
    inf where a cell touches a user at altitude 0 (allowed within the altitude tolerance when
    Z_min is tiny): only the UAV's CPU cap bounds such a cell."""
    gain = cell_gain_ceiling(s, s.users_xy, grid_low, grid_high, grid_rim)
    snr = uav_sinr(gain, eve.power_w, s.noise_at_uav_w, noma=False)
    return np.where(eve.insecure, 0.0, snr)


def _secure_cells_only(s, snr_at_uav, eve: _Eve):
    """(M, K) the SNR ceilings with 0 where a user cannot transmit at all (step A3'): a
    transmission below R^sec_min breaks eq. (13) (ratesec), so in a feasible plan a user whose
    secrecy ceiling alone at P_max in a cell (the most any power, any interference and any SIC
    order give it there) is below R^sec_min delta never sends from that cell, neither
    offloading nor interfering."""
    ceiling_bits = offloaded_bits(
        secrecy_rate_bps(rate_bps(snr_at_uav, s.bandwidth_hz, eve.share), eve.rate_bps), s.slot_s
    ) * (1.0 + CEILING_RTOL)
    least_bits = s.min_secrecy_rate_bps * s.slot_s * (1.0 - RELAXED_RTOL)
    return np.where(ceiling_bits < least_bits, 0.0, snr_at_uav)


def _secrecy_bits(s, snr_at_uav, eve: _Eve, cpu_cap_bits):
    """(M, K) each user's secrecy ceiling alone at P_max, bits per slot, capped by the CPU."""
    user_bits = offloaded_bits(
        secrecy_rate_bps(rate_bps(snr_at_uav, s.bandwidth_hz, eve.share), eve.rate_bps), s.slot_s
    ) * (1.0 + CEILING_RTOL)
    return np.minimum(user_bits, cpu_cap_bits)


def _cpu_cap_bits(s) -> float:
    """Bits the UAV's CPU credits in a slot at most, F_S^max delta / C_S (eq. (17) (Lkoff))."""
    return s.max_uav_cpu_hz * (1.0 + RELAXED_RTOL) * s.slot_s / s.uav_cycles_per_bit


def _local_bits_per_slot(s) -> float:
    """Bits a user computes locally in a slot at most, at F_max (eq. (14a) (L_local))."""
    return float(
        local_bits(s.max_user_cpu_hz * (1.0 + RELAXED_RTOL), s.slot_s, s.user_cycles_per_bit)
    )


def count_slots(num_users, need_bits, local_bits_per_slot, uav_bits_per_slot, serving_max):
    """Step A8': the least S = sum_k n_k (whole user-slots of delay) with
    K L' <= l S + C min(M, S), l the local bits of an active user-slot, C the UAV's bits a slot,
    M the serving slots at most (inf: no endurance limit)."""
    total = num_users * need_bits * (1.0 - CEILING_RTOL)
    if total <= 0.0:
        return 0
    per_slot_both = local_bits_per_slot + uav_bits_per_slot
    both = math.ceil(total / per_slot_both) if per_slot_both > 0.0 else math.inf
    if both <= serving_max:
        return both
    if local_bits_per_slot <= 0.0:
        return math.inf
    return max(math.ceil((total - uav_bits_per_slot * serving_max) / local_bits_per_slot), 0)


def _capacity_tables(s, scheme, cell_m, layer_m, serving_max) -> _Tables:
    k = s.num_users
    grid = _grid(s, cell_m, layer_m, serving_max, 1 << k, MAX_TABLE_ENTRIES)
    # A2-A4: ceilings per cell.
    eve = _eve(s, scheme)
    snr_at_uav = _secure_cells_only(s, _uav_snr(s, grid.low, grid.high, grid.rim, eve), eve)
    cpu_cap_bits = _cpu_cap_bits(s)
    user_bits = _secrecy_bits(s, snr_at_uav, eve, cpu_cap_bits)
    if scheme == "noma":
        subset_bits = vertex_sum_ceiling_bits(snr_at_uav, eve.rate_bps, s.bandwidth_hz, s.slot_s)
    else:
        # Capped before the sum (the same numbers, as a set's f(T) is capped anyway), so that
        # an infinite ceiling never meets a 0 of the masks.
        subset_bits = user_bits @ _subset_masks(k).T.astype(float)
    subset_bits = np.minimum(subset_bits * (1.0 + CEILING_RTOL), cpu_cap_bits)

    reach_kept = grid.reach
    order = np.argsort(reach_kept, kind="stable")
    reach_kept = reach_kept[order]
    full_slot = int(reach_kept[-1]) if reach_kept.size else 0
    upto = np.searchsorted(reach_kept, np.arange(full_slot), side="right")
    return _Tables(
        set_bits=np.ascontiguousarray(subset_bits[order].T),
        user_bits=user_bits[order],
        reach_slot=reach_kept,
        reachable_upto=upto,
        full_slot=full_slot,
        serving_max=serving_max,
        local_bits=_local_bits_per_slot(s),
        cells=int(reach_kept.size),
        cell_m=grid.cell_m,
        snr_per_w=(snr_at_uav / eve.power_w)[order],
        eve_sinr_per_w=eve.sinr_per_w,
        power_w=float(eve.power_w[0]),
        share=eve.share,
        scenario=s,
    )


def _subset_masks(k: int) -> np.ndarray:
    """(2^K, K) membership of every set, indexed by its bit mask."""
    return ((np.arange(1 << k)[:, None] >> np.arange(k)[None, :]) & 1).astype(bool)


def _subset_max(values, k: int):
    """values[..., T] replaced by the largest over the subsets of T (in place)."""
    index = np.arange(1 << k)
    for user in range(k):
        bit = 1 << user
        with_user = index[(index & bit) != 0]
        values[..., with_user] = np.maximum(values[..., with_user], values[..., with_user ^ bit])
    return values


def _slot_capacity(tables: _Tables, weights, members):
    """h_m(w) of step A6 for the ramp slots m < full_slot, and from full_slot on (serving)."""
    capacity, _, _ = weighted_capacity(tables.set_bits, weights, members)
    local = tables.local_bits * float(weights[list(members)].sum())
    if capacity.size == 0:
        return np.zeros(0), local
    ramp = np.maximum.accumulate(capacity)[tables.reachable_upto - 1] + local
    return ramp, float(capacity.max()) + local


def _makespan_slots(tables: _Tables, weights, members, need_bits: float) -> int:
    """Step A6: the least n with sum_{m<n} h_m(w) >= sum_S w_k L' (at least 1)."""
    weights = np.asarray(weights, dtype=float)
    need = need_bits * float(weights[list(members)].sum())
    if need <= 0.0:
        return 1
    ramp, steady = _slot_capacity(tables, weights, members)
    local = tables.local_bits * float(weights[list(members)].sum())
    return _slots_needed(ramp, steady, local, need, tables.serving_max)


def _slots_needed(ramp, steady, local, need, horizon) -> int:
    """The least n (at least 1) with sum_{m<n} h_m >= need, for h_m = ramp[m] in the first
    slots, `steady` from then on up to slot `horizon` (A5) and `local` after it (A6, A8)."""
    if need <= 0.0:
        return 1
    ramp = ramp[: int(min(ramp.size, horizon))]
    done = np.cumsum(ramp)
    target = need * (1.0 - 1e-12)
    if done.size and done[-1] >= target:
        return max(1, int(np.searchsorted(done, target)) + 1)
    slots, delivered = ramp.size, float(done[-1]) if done.size else 0.0
    steady_slots = horizon - slots
    if steady > 0.0 and delivered + steady * steady_slots >= target:
        return max(1, slots + math.ceil((target - delivered) / steady))
    if math.isinf(steady_slots):
        return max(1, slots)  # unreachable: steady > 0 with infinite horizon
    delivered += steady * steady_slots
    if local <= 0.0:
        return np.iinfo(np.int64).max // 4
    return max(1, int(horizon) + math.ceil((target - delivered) / local))


def _cutting_plane_weights(coarse: _Tables, members, budget_of, pool=None):
    """Weights maximising sum_k w_k L' subject to weighted capacity (+ local) <= budget_of(set)
    for the sets given, by cutting planes on the coarse grid (a heuristic: any weights are
    valid, they are certified afterwards). `budget_of` maps each set (a tuple of users) to its
    right-hand side; `pool` caches cuts per set. Returns (K,) weights, 0 off `members`."""
    k = coarse.user_bits.shape[1]
    members = list(members)
    column = {user: i for i, user in enumerate(members)}
    sets = list(budget_of)
    pool = {} if pool is None else pool
    rows, rhs = [], []
    for group in sets:
        for row in pool.get(group, ()):
            rows.append(row[members])
            rhs.append(budget_of[group])
    # Boundedness: each user alone at its best cell.
    best = coarse.user_bits.max(axis=0, initial=0.0) + coarse.local_bits
    for user in members:
        row = np.zeros(len(members))
        row[column[user]] = max(best[user], 1e-30)
        rows.append(row)
        rhs.append(max(budget_of.values()))
    weights = np.zeros(k)
    for _ in range(CUT_ROUNDS):
        result = linprog(
            -np.ones(len(members)),
            A_ub=np.array(rows),
            b_ub=np.array(rhs, dtype=float),
            bounds=(0.0, None),
            method="highs",
        )
        if result.status != 0:
            break
        weights[members] = np.maximum(result.x, 0.0)
        added = False
        for group in sets:
            capacity, order, prefix_bits = weighted_capacity(coarse.set_bits, weights, group)
            capacity = capacity + coarse.local_bits * float(weights[list(group)].sum())
            limit = budget_of[group] * (1.0 + CUT_TOLERANCE)
            worst = _largest(capacity, CUTS_PER_ROUND)
            for cell in worst[capacity[worst] > limit]:
                row = np.zeros(k)
                row[order] = np.diff(np.append(0.0, prefix_bits[cell])) + coarse.local_bits
                pool.setdefault(group, []).append(row)
                rows.append(row[members])
                rhs.append(budget_of[group])
                added = True
        if not added:
            break
    return weights


def _largest(values, count: int):
    """Indices of the `count` largest of `values`, in increasing order of value: the tail of a
    full argsort without sorting the whole grid (the cutting planes take a few cells of
    thousands, each round)."""
    if values.size <= count:
        return np.argsort(values, kind="stable")
    top = np.argpartition(values, values.size - count)[-count:]
    return top[np.argsort(values[top], kind="stable")]


def _chain_makespans(fine: _Tables, coarse: _Tables, need_bits: float) -> np.ndarray:
    """T(S) of step A6 for every set S, closed under subsets (T(S) >= T(S') for S' in S).

    Every set first gets the weights w_k = 1 / (best ceiling of k), each user's best slot
    worth 1; the sets on the best chain (step A7) are then refined with the cutting-plane
    weights, keeping the larger makespan (both are valid), until the best chain's sets are
    all refined.
    """
    k = fine.user_bits.shape[1]
    plain = 1.0 / np.maximum(fine.user_bits.max(axis=0, initial=0.0) + fine.local_bits, 1e-30)
    raw = np.zeros(1 << k)
    for mask in range(1, 1 << k):
        members = tuple(user for user in range(k) if mask >> user & 1)
        raw[mask] = _makespan_slots(fine, plain, members, need_bits)
    refined = {mask for mask in range(1, 1 << k) if mask & (mask - 1) == 0}  # singletons
    pool: dict = {}
    while True:
        makespans = _subset_max(raw.copy(), k)
        _, order = _best_chain(makespans, k)
        chain = [int(mask) for mask in np.cumsum([1 << u for u in order])]
        todo = [mask for mask in chain if mask not in refined]
        if not todo:
            return makespans
        for mask in todo:
            members = tuple(user for user in range(k) if mask >> user & 1)
            weights = _cutting_plane_weights(coarse, members, {members: 1.0}, pool=pool)
            if (weights[list(members)] > 0.0).any():
                raw[mask] = max(raw[mask], _makespan_slots(fine, weights, members, need_bits))
            refined.add(mask)


def _best_chain(makespans, k):
    """min over orders of sum_i T(P_i), by dynamic programming over sets (step A7)."""
    total = np.full(1 << k, np.inf)
    total[0] = 0.0
    last = np.zeros(1 << k, dtype=int)
    for mask in range(1, 1 << k):
        options = [(total[mask ^ (1 << u)], u) for u in range(k) if mask >> u & 1]
        value, user = min(options)
        total[mask] = makespans[mask] + value
        last[mask] = user
    order, mask = [], (1 << k) - 1
    while mask:
        order.append(last[mask])
        mask ^= 1 << last[mask]
    return float(total[-1]), tuple(reversed(order))


def transmit_profit(tables: _Tables, value_per_bit, energy_cost_per_j, members, cells=None):
    """max over p in [0, P_max] of v g_k(p) - c delta s p, for each cell and user (step A9).

    g_k(p) = delta B s [log2(1 + a p) - log2(1 + b p)] is the user's secrecy ceiling at power p
    (a: the cell's gain ceiling over sigma_S^2, b: E's SINR per watt with every counted
    interferer at P_max), concave and increasing where a > b. Its stationary point solves
    a / (1 + a p) - b / (1 + b p) = kappa with kappa = c ln 2 / (v B), the quadratic
    kappa a b p^2 + kappa (a + b) p + kappa - (a - b) = 0; its positive root, clipped to
    [0, P_max], is the maximiser.

    Parameters
    ----------
    tables : _Tables
    value_per_bit : array_like
        (n,) v >= 0 of each user of `members`. [1/bit]
    energy_cost_per_j : float
        c >= 0. [1/J]
    members : sequence of int
        The n users.
    cells : array_like of int, optional
        The cells to evaluate; all by default.

    Returns
    -------
    numpy.ndarray
        (M, n) the largest profit, >= 0.
    """
    members = list(members)
    a = (tables.snr_per_w if cells is None else tables.snr_per_w[cells])[:, members]
    b = tables.eve_sinr_per_w[members]
    v = np.asarray(value_per_bit, dtype=float)
    bandwidth, slot, share = tables.scenario.bandwidth_hz, tables.scenario.slot_s, tables.share
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        kappa = energy_cost_per_j * math.log(2.0) / (v * bandwidth)
        excess = a - b - kappa
        root = (
            2.0
            * excess
            / (kappa * (a + b) + np.sqrt((kappa * (a + b)) ** 2 + 4.0 * kappa * a * b * excess))
        )
    top = tables.power_w
    power = np.where(excess > 0.0, np.nan_to_num(root, nan=top, posinf=top), 0.0)
    power = np.clip(power, 0.0, top)
    bits = offloaded_bits(
        secrecy_rate_bps(
            rate_bps(a * power, bandwidth, share), rate_bps(b * power, bandwidth, share)
        ),
        slot,
    )
    profit = v * bits - energy_cost_per_j * transmit_energy_j(power, slot, share)
    # The closed form is the maximiser up to rounding, which is second order at a maximum.
    return np.maximum(profit, 0.0) * (1.0 + 1e-9)


def local_profit(tables: _Tables, value_per_bit, energy_cost_per_j):
    """max over f in [0, F_max] of v delta f / C - c delta phi f^3 (step A9): the stationary
    point f = sqrt(v / (3 c phi C)) clipped to [0, F_max]. (K,)"""
    v = np.asarray(value_per_bit, dtype=float)
    s = tables.scenario
    top = s.max_user_cpu_hz * (1.0 + RELAXED_RTOL)
    rate = energy_cost_per_j * s.user_capacitance * s.user_cycles_per_bit
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        cpu = np.where(rate > 0.0, np.sqrt(np.maximum(v, 0.0) / (3.0 * rate)), top)
    cpu = np.minimum(np.nan_to_num(cpu, nan=top, posinf=top), top)
    profit = v * local_bits(cpu, s.slot_s, s.user_cycles_per_bit) - energy_cost_per_j * (
        local_energy_j(cpu, s.slot_s, s.user_capacitance)
    )
    return np.maximum(profit, 0.0) * (1.0 + 1e-9)


# Shares theta in min(h0, G) <= theta h0 + (1 - theta) G (step A9, NOMA).
ENERGY_THETAS = (0.0, 0.25, 0.5, 0.75)


def _energy_capacity(
    tables: _Tables, weights, members, energy_cost_per_j, cells, thetas=ENERGY_THETAS
):
    """Upper bound, at the given cells, of max over a slot's decisions of
    sum_{k in members} w_k (L^off_k + L^loc_k) - c E_k (step A9).

    Local computing adds `local_profit`. The offloaded value is at most h0, the weighted
    capacity of step A4 (energy ignored), and at most G = sum_k w_k g_k(p_k), each user's
    ceiling at its own power; so the value less the energy is at most
    theta h0 + sum_k max_p ((1 - theta) w_k g_k(p) - c delta s p) for every theta in [0, 1]
    (`transmit_profit`; TDMA takes theta = 0 and the least with h0). Besides, for NOMA:
    the slot's X offloaded bits need sum_k h_k p_k / sigma^2 >= 2^(X / (delta B)) - 1
      (the multiple-access sum rate of step A4 with E's rates dropped), so at least
      (2^(X / (delta B)) - 1) / a_max of power, a_max the largest gain ceiling over sigma^2
      among the members; and the weighted value of X bits is at most
      sum_j (w_(j) - w_(j+1)) min(f(T_j), X). The largest difference over X is a
      one-dimensional concave maximisation, solved on each linear piece.
    """
    members = list(members)
    h0, order, prefix_bits = weighted_capacity(tables.set_bits[:, cells], weights, members)
    offload = h0
    for theta in thetas if tables.share == 1.0 else (0.0,):
        profit = transmit_profit(
            tables, (1.0 - theta) * weights[members], energy_cost_per_j, members, cells
        )
        offload = np.minimum(offload, theta * h0 + profit.sum(axis=1))
    if tables.share == 1.0:
        for bound_of in (_sum_rate_profit, _secrecy_sum_profit):
            sum_rate = bound_of(tables, weights, order, prefix_bits, cells, energy_cost_per_j)
            offload = np.minimum(offload, sum_rate)
    local = float(local_profit(tables, weights[members], energy_cost_per_j).sum())
    return offload * (1.0 + 1e-9) + local


def _sum_rate_profit(tables: _Tables, weights, order, prefix_bits, cells, energy_cost_per_j):
    """The NOMA bound of `_energy_capacity`: max over X of
    sum_j (w_(j) - w_(j+1)) min(b_j, X) - c delta (2^(X / (delta B)) - 1) / a_max, b_j = f(T_j).
    On the piece [b_(j-1), b_j] the slope is w_(j), and the stationary point is
    X = delta B log2(w_(j) a_max B / (c ln 2))."""
    s = tables.scenario
    per_bit = s.slot_s * s.bandwidth_hz  # bits per unit of log2(1 + SNR) in a slot
    a_max = tables.snr_per_w[cells][:, order].max(axis=1)  # [1/W]
    sorted_w = weights[order]
    steps = sorted_w - np.append(sorted_w[1:], 0.0)
    ends = prefix_bits  # (m, n) b_j, nondecreasing in j
    starts = np.concatenate([np.zeros((ends.shape[0], 1)), ends[:, :-1]], axis=1)
    # A tiny energy price makes the ratio overflow to inf: its stationary point is then the
    # piece's end (below).
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        ratio = (
            sorted_w[None, :]
            * a_max[:, None]
            * s.bandwidth_hz
            / (energy_cost_per_j * math.log(2.0))
        )
        stationary = per_bit * np.log2(np.maximum(ratio, 1.0))
    stationary = np.where(np.isfinite(stationary), stationary, ends)
    x = np.clip(stationary, starts, ends)  # (m, n) candidates, one per piece
    value = np.minimum(ends[:, None, :], x[:, :, None]) @ steps  # (m, n)
    # a_max = 0 (only users with no secure rate) leaves X = 0 and needs no power.
    power_w = np.divide(
        np.expm1(x / per_bit * math.log(2.0)),
        a_max[:, None],
        out=np.zeros_like(x),
        where=a_max[:, None] > 0.0,
    )
    value = value - energy_cost_per_j * transmit_energy_j(power_w, s.slot_s)
    return np.maximum(value.max(axis=1), 0.0)


def _secrecy_sum_profit(tables: _Tables, weights, order, prefix_bits, cells, energy_cost_per_j):
    """A second NOMA bound of `_energy_capacity`, keeping E's rates.

    E's rate of user k is at least the chord (p_k / P_max) log2(1 + b_k P_max) of its concave
    rate (step A3), so X <= delta B [log2(1 + a_max Pi) - beta Pi / P_max] =: X(Pi) for a total
    power Pi, beta the least chord slope among the members. The weighted value
    V(X) = sum_j (w_(j) - w_(j+1)) min(b_j, X) is concave, so below each of its pieces extended,
    V(b_(j-1)) + w_(j) (X - b_(j-1)); so value less energy <= min over pieces of
    max_Pi [V(b_(j-1)) + w_(j) (X(Pi) - b_(j-1)) - c delta Pi], whose maximiser solves
    a_max / (1 + a_max Pi) = ln 2 (c / (w_(j) B) + beta / P_max).
    """
    s = tables.scenario
    per_bit = s.slot_s * s.bandwidth_hz
    a_max = tables.snr_per_w[cells][:, order].max(axis=1)[:, None]  # (m, 1) [1/W]
    chord = np.log2(1.0 + tables.eve_sinr_per_w[order] * tables.power_w) / tables.power_w
    slope_e = float(chord.min())  # [1/W]
    sorted_w = weights[order]
    steps = sorted_w - np.append(sorted_w[1:], 0.0)
    ends = prefix_bits
    starts = np.concatenate([np.zeros((ends.shape[0], 1)), ends[:, :-1]], axis=1)
    at_starts = np.minimum(ends[:, None, :], starts[:, :, None]) @ steps  # (m, n) V(b_(j-1))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        kappa = math.log(2.0) * (energy_cost_per_j / (sorted_w[None, :] * s.bandwidth_hz) + slope_e)
        power_w = np.maximum(1.0 / kappa - 1.0 / a_max, 0.0)
    power_w = np.where(np.isfinite(power_w), power_w, 0.0)
    reach_bits = per_bit * (np.log2(1.0 + a_max * power_w) - slope_e * power_w)
    value = at_starts + sorted_w[None, :] * (reach_bits - starts)
    value = value - energy_cost_per_j * transmit_energy_j(power_w, s.slot_s)
    return np.maximum(value.min(axis=1), 0.0)


def _order_bound(fine: _Tables, coarse: _Tables, order, need_bits, makespans, pool, costs):
    """Step A7 (and A9) for one completion order, in units of K U_c.

    With alpha = w_2 c_T delta (cost of a user-slot) and beta = w_1 c_E (cost of a joule):
    alpha sum_k n_k + beta E_c >= lambda . L' + sum_m (alpha |A(m)| - g_m(lambda|A(m))),
    g_m the largest value sum w_k x_k - beta E a slot can reach (h_m with beta = 0). lambda is
    s alpha lambda0, lambda0 the delay-only weights scaled so that h(lambda0|A_i) <= |A_i|
    once the box is reachable; s = 1 is valid with beta = 0, and s > 1 where the energy-aware
    g (`_energy_capacity`) stays <= alpha |A_i|. Every term is then >= 0; each slot's is
    bounded below by the least over the sets that can be active in it (their makespans say
    which), using h >= g. The order's chain sum alpha sum_i T(P_i) is a bound too.

    Returns the delay-only bound (s = 1, at least the chain sum) and a function computing the
    bound with energy priced (`_energy_scale`), which costs more and is called lazily.
    """
    alpha, beta = costs
    k = len(order)
    suffixes = [tuple(sorted(order[i:])) for i in range(k)]
    budget = {group: float(len(group)) for group in suffixes}
    prefix_masks = np.cumsum([0] + [1 << u for u in order])
    chain_sum = alpha * float(sum(makespans[mask] for mask in prefix_masks[1:]))
    weights = _cutting_plane_weights(coarse, tuple(range(k)), budget, pool=pool)
    if alpha <= 0.0 or not (weights > 0.0).any():
        return chain_sum, lambda: chain_sum
    ramps, steadies = [], []
    for group in suffixes:
        ramp, steady = _slot_capacity(fine, weights, group)
        ramps.append(ramp)
        steadies.append(steady)
    sizes = np.array([len(g) for g in suffixes], dtype=float)
    scale = float(np.max(np.array(steadies) / sizes))
    if scale <= 0.0:
        return chain_sum, lambda: chain_sum
    weights = weights / scale
    ramps = np.array(ramps) / scale if fine.full_slot else np.zeros((k, 0))
    steadies = np.array(steadies) / scale
    locals_ = fine.local_bits * np.array([weights[list(g)].sum() for g in suffixes])
    possible_from = makespans[prefix_masks[:-1]]
    horizon = int(makespans[prefix_masks[-1]])

    def bound_at(s):
        """lambda . L' + the slots' terms for lambda = s alpha lambda0 (valid where s is)."""
        total = 0.0
        ramp_end = min(fine.full_slot, horizon)
        if ramp_end > 0:
            m = np.arange(ramp_end)
            terms = np.maximum(sizes[:, None] - s * ramps[:, :ramp_end], 0.0)
            allowed = possible_from[:, None] <= m[None, :]
            total += float(np.where(allowed, terms, np.inf).min(axis=0).sum())
        steady_terms = np.maximum(sizes - s * steadies, 0.0)
        local_terms = np.maximum(sizes - s * locals_, 0.0)
        inner = [int(t) for t in possible_from if ramp_end < t < horizon]
        cuts = sorted({ramp_end, horizon, *inner})
        for a, b in itertools.pairwise(cuts):
            allowed = possible_from <= a
            for lo, hi, terms in (
                (a, min(b, fine.serving_max), steady_terms),
                (max(a, fine.serving_max), b, local_terms),
            ):
                if hi > lo:
                    total += float(hi - lo) * float(np.min(terms[allowed]))
        return alpha * (s * need_bits * float(weights.sum()) + total)

    delay_only = max(bound_at(1.0), chain_sum)

    def priced():
        if beta <= 0.0:
            return delay_only
        return max(delay_only, bound_at(_energy_scale(fine, weights, suffixes, alpha, beta)))

    return delay_only, priced


# Multipliers of the delay-only weights tried once energy is priced (step A9): from 1 + first,
# doubling the excess up to `ENERGY_SCALE_MAX`, then bisection.
ENERGY_SCALE_FIRST = 0.01
ENERGY_SCALE_MAX = 4.0
ENERGY_SCALE_STEPS = 6
# Orders whose energy-priced bound is computed at most; the others keep their delay-only one.
MAX_PRICED_ORDERS = 12


def _energy_scale(tables: _Tables, weights, suffixes, alpha, beta) -> float:
    """A large s >= 1 with the energy-aware value of s alpha weights at most alpha |A| at every
    cell, for every suffix set. Cells whose energy-blind value (an upper bound) already
    satisfies this are not evaluated."""
    blind = [
        weighted_capacity(tables.set_bits, weights, group)[0]
        + tables.local_bits * float(weights[list(group)].sum())
        for group in suffixes
    ]

    def holds(s):
        for group, value in zip(suffixes, blind, strict=True):
            limit = float(len(group))
            cells = np.flatnonzero(s * value > limit)
            for thetas in ((0.0,), ENERGY_THETAS):  # a cheap bound first, then the full one
                if cells.size == 0:
                    break
                aware = _energy_capacity(tables, s * alpha * weights, group, beta, cells, thetas)
                cells = cells[aware > alpha * limit]
            if cells.size:
                return False
        return True

    low, high = 1.0, 1.0 + ENERGY_SCALE_FIRST
    while holds(high):
        low = high
        if high >= ENERGY_SCALE_MAX:
            return low
        high = min(1.0 + 2.0 * (high - 1.0), ENERGY_SCALE_MAX)
    for _ in range(ENERGY_SCALE_STEPS):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if holds(middle) else (low, middle)
    return low


def _least_over_orders(fine, coarse, need_bits, makespans, costs, max_examined):
    """min over every completion order of `_order_bound`, with and without energy.

    Orders are visited by increasing chain sum; the energy-priced bound, which costs more, is
    computed for the visited orders by increasing delay-only bound. An order's priced bound is
    at least its delay-only bound, which is at least alpha times its chain sum; so once the
    least priced bound found is below both the next chain sum and the next delay-only bound,
    no other order can be lower. Returns both least bounds in units of K U_c, the order
    attaining the first and how many orders were examined.
    """
    alpha, _ = costs
    k = fine.user_bits.shape[1]
    orders = list(itertools.permutations(range(k)))
    chain_sums = alpha * np.array(
        [sum(makespans[mask] for mask in np.cumsum([1 << u for u in order])) for order in orders]
    )
    visit = iter(np.argsort(chain_sums, kind="stable"))
    upcoming = next(visit, None)
    pending: list = []  # heap of (delay-only bound, serial, order, priced)
    best, delay_best, best_order, examined, priced_left = math.inf, math.inf, orders[0], 0, 0
    priced_left = MAX_PRICED_ORDERS
    # Past `max_examined` no order is examined: those left are bounded by their chain sums,
    # the least of which is the next one's.
    unexamined = math.inf
    pool: dict = {}
    while True:
        while (
            upcoming is not None
            and chain_sums[upcoming] < best
            and (not pending or chain_sums[upcoming] < pending[0][0])
        ):
            if examined >= max_examined:
                unexamined = chain_sums[upcoming]
                break
            delay_only, priced = _order_bound(
                fine, coarse, orders[upcoming], need_bits, makespans, pool, costs
            )
            examined += 1
            delay_best = min(delay_best, delay_only)
            heapq.heappush(pending, (delay_only, examined, orders[upcoming], priced))
            upcoming = next(visit, None)
        least = min(best, unexamined)
        if not pending or pending[0][0] >= least:
            return least, min(delay_best, unexamined), best_order, examined
        delay_only, _, order, priced = heapq.heappop(pending)
        # Past the budget an order keeps its delay-only bound, which is valid too.
        value = priced() if priced_left > 0 else delay_only
        priced_left -= 1
        if value < best:
            best, best_order = value, order
