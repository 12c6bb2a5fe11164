"""The safety layer: a slot's decision projected onto what problem P1 allows in that slot.

A policy (or a heuristic) proposes where the UAV flies and each user's power and CPU frequency;
the layer returns the nearest decision, in the sense below, that breaks no constraint of P1 in
the slot, using the model's own rates and checks, so that the model then finds nothing to
report. This is the safety layer of safe RL (Dalal et al. 2018, "Safe exploration in continuous
action spaces"; shielding, Alshiekh et al. 2018), here exact because the model says in closed form
what each slot allows. It belongs to the decision side (docs/model.md rule 10): the environment
exports the decision the layer returned, and `evaluate` judges it like any other plan.

In order:

1. **Bounds**: powers into [0, P_max] and frequencies into [0, F_max]; a user with no data left
   is idle (rule 1), so its power and frequency are set to zero.
2. **Trajectory** (`safe_next_position`): the step is shortened to V_max delta_t (eq. (26a), eq:1a)
   and the end kept in the flight box (eq. (26d), eq:1d); a step whose straight flight comes closer
   than d_min to the eavesdropper's disk anywhere along it (eq. (26b), eq:1b) has its end pushed out
   along the disk's normal to d_min; where the flight there still dips below d_min (a chord past the
   keep-out region's rounded edge, or through it), the nearer of two allowed ends is taken: the
   nearest point farther out on that normal whose flight clears, and the end projected onto the
   half-space beyond the tangent plane at q_S(n)'s own nearest point (so a UAV on the boundary
   slides along it rather than stopping); where neither is in reach and in the box, the step is
   shortened to the farthest allowed point on it (every part of a clear flight is clear, and q_S(n)
   itself is allowed, so one exists).
3. **Secrecy** (`secure_powers`, eq. (13) (ratesec)): the transmitting user furthest below R_min^sec
   is raised to the least power that makes it secure (closed form,
   `model.rates.least_secure_power_w`) if that power is within P_max and no other secure
   transmitter loses its security by it; otherwise it is silenced. Repeated until every
   transmission is secure.
4. **UAV CPU** (eq. (17) (Lkoff)): while the credited bits need more than F_S^max, the smallest
   contributor is silenced and step 3 runs again.

A user the eavesdropper can sit on (z_E = 0 and the user in its disk: an unbounded worst-case
gain, `model.rates.EveChannels`) is silenced in step 3 before anything else: no power makes it
secure, and even with R_min^sec = 0 its secrecy rate is 0 at every power, so it could only
spend energy and interfere.

Why step 3 ends. A raise leaves every secure transmitter secure and makes one more secure, so
the number of secure transmitters grows by one; a silencing removes a transmitter for good
(the layer never turns a silent user on). So there are at most K silencings, and between two of
them at most K raises: at most K (K + 1) + K passes (`max_secrecy_passes`). Step 4 adds at most K
silencings, each followed by step 3.

The layer never raises a power above P_max nor a frequency above F_max, never moves the UAV
faster than V_max, and is idempotent: a decision it returned breaks nothing, so applying it again
changes nothing.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from model.computing import (
    FINISHED_BELOW_BITS,
    local_bits,
    local_energy_j,
    offloaded_bits,
    remaining_bits,
    uav_cpu_hz,
)
from model.cost import average_cost
from model.geometry import speed_mps
from model.rates import EveChannels, least_secure_power_w, sic_decoded_after
from model.transition import (
    Positions,
    SlotFlows,
    SlotRates,
    SlotState,
    excess_over,
    gains_to_uav,
    secrecy_shortfall_bps,
    slot_flows,
    slot_rates,
    time_share,
    uav_energy_overrun_j,
)

__all__ = [
    "LocalTail",
    "ShieldedDecision",
    "local_tail",
    "local_tail_cost",
    "max_secrecy_passes",
    "safe_next_position",
    "safe_powers",
    "secure_powers",
    "shield_decision",
]

# Points tried along a step when it has to be shortened, and along the normal beyond d_min when
# the pushed end's flight dips (step 2): the farthest allowed point of the step is kept, so it
# loses at most 1/256 of its length to the grid, and the nearest allowed point of the normal.
SHORTENING_POINTS = 257


class ShieldedDecision(NamedTuple):
    """A slot's decision after the safety layer, and what the layer changed."""

    next_position_m: np.ndarray  # (3,) q_S(n+1) [m]
    tx_power_w: np.ndarray  # (K,) p_k(n) [W]
    cpu_hz: np.ndarray  # (K,) f_k(n) [Hz]
    raised: np.ndarray  # (K,) bool: a transmitter whose power the layer raised to be secure
    silenced: np.ndarray  # (K,) bool: a transmitter the layer silenced
    moved: bool | np.ndarray  # the layer changed the UAV's step ((B,) for a batch)


def max_secrecy_passes(num_users: int) -> int:
    """The passes `secure_powers` may need at most (see the module docstring)."""
    return num_users * (num_users + 1) + num_users + 1


def _clears(scenario, position_m, next_position_m) -> np.ndarray:
    """Whether each flight from `position_m` to `next_position_m` keeps d_min from the
    eavesdropper's disk along its whole length, by the model's own check (with its tolerance)."""
    s = scenario
    gap = s.eve_disk.segment_distance_m(
        position_m, next_position_m, exact_below_m=s.min_eve_distance_m
    )
    return excess_over(-gap, -s.min_eve_distance_m) == 0.0


def _allowed(scenario, position_m, next_position_m) -> np.ndarray:
    """Whether each step breaks neither the speed bound, the box (at its end) nor collision
    avoidance (along it), by the model's own checks (with its tolerance)."""
    s = scenario
    z = next_position_m[..., 2]
    xy = next_position_m[..., :2]
    return (
        _clears(s, position_m, next_position_m)
        & (excess_over(speed_mps(position_m, next_position_m, s.slot_s), s.max_speed_mps) == 0.0)
        & (z >= s.min_altitude_m)
        & (z <= s.max_altitude_m)
        & (xy >= 0.0).all(axis=-1)
        & (xy <= np.asarray(s.area_m)).all(axis=-1)
    )


def safe_next_position(scenario, position_m, next_position_m) -> tuple[np.ndarray, bool]:
    """The allowed end of the UAV's step nearest the proposed one (step 2 of the module
    docstring), and whether it differs. `position_m` must itself be allowed. [m]

    Both positions may carry leading batch axes (..., 3); the ends and the flags (...,) then
    come back for each step, exactly as one call per step would give them.
    """
    here = np.asarray(position_m, dtype=float)
    proposed = np.asarray(next_position_m, dtype=float)
    if here.ndim == 1 and proposed.ndim == 1:
        end = _allowed_end(scenario, here, proposed)
        return end, bool((end != proposed).any())
    here, proposed = np.broadcast_arrays(here, proposed)
    end = _allowed_ends(scenario, here.reshape(-1, 3), proposed.reshape(-1, 3))
    end = end.reshape(proposed.shape)
    return end, (end != proposed).any(axis=-1)


def _shortened_and_boxed(scenario, here, proposed) -> np.ndarray:
    """The step shortened to V_max delta_t and its end kept in the flight box (3,)."""
    s = scenario
    step = proposed - here
    longest = s.max_speed_mps * s.slot_s
    length = float(np.sqrt(step @ step))
    # Within the model's tolerance a step is left as it is, so that the layer is idempotent.
    end = here + step * (longest / length) if excess_over(length, longest) > 0.0 else proposed
    # Into the box: q_S(n) is in it, so this never lengthens the step, and speed and box hold.
    return np.minimum(np.maximum(end, _box_low(s)), _box_high(s))


def _box_low(scenario) -> np.ndarray:
    return np.array([0.0, 0.0, scenario.min_altitude_m])


def _box_high(scenario) -> np.ndarray:
    return np.array([scenario.area_m[0], scenario.area_m[1], scenario.max_altitude_m])


def _allowed_end(scenario, here, proposed) -> np.ndarray:
    end = _shortened_and_boxed(scenario, here, proposed)
    if _clears(scenario, here, end):
        return end
    return _end_clear_of_disk(scenario, here, end)


def _allowed_ends(scenario, here, proposed) -> np.ndarray:
    """`_allowed_end` of each row of (B, 3) steps, batched where it is arithmetic.

    The length of a step is taken, as in `_allowed_end`, by a dot product, whose rounding may
    differ from a batched sum of squares by an ulp: only steps that the batched length puts
    within a relative 1e-10 of V_max delta_t or beyond (the tolerance is 1e-9) go through
    `_shortened_and_boxed` one by one, so every row ends exactly as `_allowed_end` ends it.
    """
    s = scenario
    step = proposed - here
    longest = s.max_speed_mps * s.slot_s
    near_limit = np.add.reduce(step * step, axis=-1) > (longest * (1.0 + 1e-10)) ** 2
    end = np.minimum(np.maximum(proposed, _box_low(s)), _box_high(s))
    for row in np.flatnonzero(near_limit):
        end[row] = _shortened_and_boxed(s, here[row], proposed[row])
    for row in np.flatnonzero(~_clears(s, here, end)):
        end[row] = _end_clear_of_disk(s, here[row], end[row])
    return end


def _end_clear_of_disk(scenario, here, end) -> np.ndarray:
    """The allowed end nearest `end` (3,), a step end within reach and in the box whose
    flight from `here` comes closer than d_min to the eavesdropper's disk."""
    s = scenario
    # An end closer than d_min is pushed out along the normal from the disk's nearest point to
    # d_min: the nearest point at that distance, so the nearest allowed end if its flight clears.
    nearest, normal = _nearest_and_normal(s, end)
    out_m = max(s.min_eve_distance_m, float(np.sqrt((end - nearest) @ (end - nearest))))
    if out_m == s.min_eve_distance_m:
        pushed = nearest + s.min_eve_distance_m * normal
        if _allowed(s, here, pushed):
            return pushed
    # The flight dips below d_min on the way (a chord past the keep-out region's rounded edge,
    # or through it): of the two allowed ends sought, the one nearer the step's end is kept.
    found = (_across_tangent(s, here, end), _farther_out(s, here, nearest, normal, out_m))
    allowed_ends = [c for c in found if c is not None]
    if allowed_ends:
        return min(allowed_ends, key=lambda c: float((c - end) @ (c - end)))
    # Shortened: the farthest allowed point of the step. Every part of a clear flight is clear,
    # so the allowed points form a prefix of the step, and t = 0 (q_S(n), allowed) is in it.
    t = np.linspace(0.0, 1.0, SHORTENING_POINTS)[:, None]
    candidates = here + t * (end - here)
    allowed = np.flatnonzero(_allowed(s, here, candidates))
    return candidates[allowed[-1] if allowed.size else 0]


def _nearest_and_normal(scenario, point_m) -> tuple[np.ndarray, np.ndarray]:
    """The disk's point nearest `point_m` (3,) and the unit normal from it to the point (up
    where the point is on the disk). [m, 1]"""
    disk = scenario.eve_disk
    centre = disk.centre_xy_m
    offset = point_m[:2] - centre
    radial = float(np.sqrt(offset @ offset))
    nearest = np.empty(3)
    nearest[:2] = (
        centre + offset * (disk.radius_m / radial) if radial > disk.radius_m else point_m[:2]
    )
    nearest[2] = disk.altitude_m
    normal = point_m - nearest
    norm = float(np.sqrt(normal @ normal))
    return nearest, (normal / norm if norm > 0.0 else np.array([0.0, 0.0, 1.0]))


def _across_tangent(scenario, here, end):
    """`end` projected onto the half-space g . (q - y) >= d_min of q_S(n)'s own nearest disk
    point y and normal g, if that end is allowed, else None.

    q_S(n) lies in that half-space (its distance is g . (q_S(n) - y) >= d_min) and the keep-out
    region does not meet it, so the whole flight clears; the projection onto a convex set holding
    q_S(n) is no farther from it than `end`, so it is in reach. Where q_S(n) is on the keep-out
    region's boundary this is the tangent plane there, and the projection is the nearest end
    whose flight clears: the UAV slides along the boundary instead of stopping on it.
    """
    s = scenario
    nearest, normal = _nearest_and_normal(s, here)
    short = s.min_eve_distance_m - float(normal @ (end - nearest))
    across = end + max(short, 0.0) * normal
    return across if _allowed(s, here, across) else None


def _farther_out(scenario, here, nearest, normal, out_m: float):
    """The first allowed point beyond `out_m` on the ray `nearest` + r `normal` (r up to the
    reach V_max delta_t from q_S(n)), on a grid of `SHORTENING_POINTS`, or None.

    Seen from q_S(n), the points whose flight meets the (convex) keep-out region form a convex
    shadow, and the ray starts on the disk, inside it: the ray's clear points lie beyond one
    distance, as do (within reach, in the box) its allowed ones, so the first allowed point of
    the grid is the nearest one.
    """
    s = scenario
    longest = s.max_speed_mps * s.slot_s
    b = float(normal @ (nearest - here))
    c = float((nearest - here) @ (nearest - here)) - longest * longest
    if b * b < c:
        return None
    reach = -b + np.sqrt(b * b - c)  # |nearest + r normal - q_S(n)| <= V_max delta_t
    if not reach > out_m:
        return None
    r = np.linspace(out_m, reach, SHORTENING_POINTS)[1:, None]
    farther = nearest + r * normal
    allowed = np.flatnonzero(_allowed(s, here, farther))
    return farther[allowed[0]] if allowed.size else None


def _as_rows(positions: Positions, batch: int) -> Positions:
    """`Positions` for `batch` rows: stacked ones as they are (B rows, or one that numpy
    broadcasts), unstacked ones as a batch of one that every row shares."""
    if positions.users_xy_m.ndim == 3:
        if positions.users_xy_m.shape[0] not in (1, batch):
            raise ValueError(
                f"a batch of {positions.users_xy_m.shape[0]} user positions for {batch} decisions; "
                "allowed: one, or one per decision"
            )
        return positions
    return Positions(
        positions.users_xy_m[None],
        EveChannels(*(np.asarray(part)[None] for part in positions.eve)),
    )


def secure_powers(
    scenario, positions: Positions, gain_to_uav, tx_power_w, *, scheme: str
) -> tuple[np.ndarray, SlotRates]:
    """Powers with every transmission secure (step 3 of the module docstring), and their rates.

    A raise can cost another user its security only at S, where the raised user interferes with
    the users decoded before it (NOMA); at E its power only adds interference. So the raise is
    checked against the model's rates only where such a secure user exists.

    Batched, the rows run their passes side by side (one pass of each row per round); a row at
    its fixed point stays there, so each row ends exactly where a call for it alone would.

    Parameters
    ----------
    positions : Positions
        The users' positions and E's bounds: one `Positions`, or (B rows) one per decision
        (`model.transition.stack_positions`).
    gain_to_uav : numpy.ndarray
        (K,) or (B, K) h_{k,S} at q_S(n) (`model.transition.gains_to_uav`).
    tx_power_w : numpy.ndarray
        (K,) or (B, K) the proposed powers, within [0, P_max], zero for idle users. [W]
    """
    s = scenario
    share = time_share(scheme, s.num_users)
    power = np.array(tx_power_w, dtype=float)
    single = power.ndim == 1
    power = power.reshape(-1, s.num_users)
    gain = np.asarray(gain_to_uav, dtype=float).reshape(power.shape)
    rows = _as_rows(positions, power.shape[0])
    # [b, l, k]: k is decoded after l at S, so k's power interferes with l's signal.
    interferes = sic_decoded_after(gain) if scheme == "noma" else None
    # Users E can sit on first (module docstring): silencings, within the pass bound.
    power[np.isposinf(rows.eve.user_gain_ub) & (power != 0.0)] = 0.0
    each = np.arange(power.shape[0])
    for _ in range(max_secrecy_passes(s.num_users)):
        rates = slot_rates(s, rows, gain, power, scheme=scheme, decoded_after=interferes)
        sending = power > 0.0
        shortfall = secrecy_shortfall_bps(rates.secrecy_bps, s) * sending
        going = shortfall.any(axis=-1)
        if not going.any():
            if single:
                return power[0], SlotRates(*(part[0] for part in rates))
            return power, rates
        user = shortfall.argmax(axis=-1)  # the user furthest below, the first of equals
        now = power[each, user]
        # The user's own least power only: the closed form is elementwise.
        least = least_secure_power_w(
            rates.sinr_at_uav[each, user], rates.sinr_at_eve[each, user], now,
            s.min_secrecy_rate_bps, s.bandwidth_hz, share,
        )  # fmt: skip
        # A raise must raise: were a user insecure at its own least power by rounding, it is
        # silenced rather than raised again (which keeps the pass bound).
        raised = (now < least) & (least <= s.max_tx_power_w)
        exposed = sending & (shortfall == 0.0)
        if interferes is not None:
            exposed &= interferes[each, :, user]
        checked = going & raised & exposed.any(axis=-1)
        if checked.any():
            trial = power.copy()
            trial[each, user] = np.where(checked, least, now)
            trial_rates = slot_rates(s, rows, gain, trial, scheme=scheme, decoded_after=interferes)
            kept_secure = secrecy_shortfall_bps(trial_rates.secrecy_bps, s) == 0.0
            raised &= ~checked | (kept_secure | ~exposed).all(axis=-1)
        power[each, user] = np.where(going, np.where(raised, least, 0.0), now)
    raise AssertionError("secure_powers: no fixed point within the proven number of passes")


def safe_powers(
    scenario, positions: Positions, position_m, tx_power_w, *, scheme: str
) -> np.ndarray:
    """Powers with every transmission secure and the UAV's CPU within F_S^max (steps 3 and 4
    of the module docstring), the UAV at `position_m` (3,) [m]. [W]

    `tx_power_w` (K,) must lie in [0, P_max] and be zero for idle users: heuristics pass P_max
    for every user with data and get the transmitters they can keep. Batched: `position_m`
    (B, 3), `tx_power_w` (B, K) and one `Positions` or B (as `secure_powers`), each row exactly as a
    call of its own.
    """
    s = scenario
    power = np.array(tx_power_w, dtype=float)
    single = power.ndim == 1
    power = power.reshape(-1, s.num_users)
    rows = _as_rows(positions, power.shape[0])
    gain_to_uav = gains_to_uav(s, rows, np.asarray(position_m, dtype=float).reshape(-1, 3))
    each = np.arange(power.shape[0])
    for _ in range(s.num_users + 1):
        # A row within F_S^max is at a fixed point of step 3: a further call leaves it.
        power, rates = secure_powers(s, rows, gain_to_uav, power, scheme=scheme)
        credited_bits = offloaded_bits(rates.secrecy_bps * (power > 0.0), s.slot_s)
        server_cpu = uav_cpu_hz(credited_bits, s.slot_s, s.uav_cycles_per_bit)
        over = excess_over(np.add.reduce(server_cpu, axis=-1), s.max_uav_cpu_hz) > 0.0
        if not over.any():
            break
        # The smallest contributor of each row over F_S^max, the first of equals.
        smallest = np.where(power > 0.0, server_cpu, np.inf).argmin(axis=-1)
        power[each[over], smallest[over]] = 0.0
    return power[0] if single else power


def shield_decision(
    scenario,
    positions: Positions,
    position_m,
    remaining_bits,
    next_position_m,
    tx_power_w,
    cpu_hz,
    *,
    scheme: str,
) -> ShieldedDecision:
    """The safety layer for one slot (every step of the module docstring), or for a batch of
    slots side by side (each row as a call of its own: a vectorised environment's slot).

    Parameters
    ----------
    scenario : Scenario
    positions : Positions
        The users' positions and the eavesdropper's bounds (`model.transition.positions_of`);
        for a batch, one shared `Positions` or one per row (`model.transition.stack_positions`).
    position_m : array_like
        (3,) or (B, 3) q_S(n), allowed itself. [m]
    remaining_bits : array_like
        (K,) or (B, K) L_k(n): who holds data. [bit]
    next_position_m, tx_power_w, cpu_hz : array_like
        The proposed q_S(n+1) (3,) [m], p_k(n) (K,) [W] and f_k(n) (K,) [Hz], or (B, ...).
    scheme : {"noma", "tdma"}
    """
    s = scenario
    for name, value in (
        ("next_position_m", next_position_m), ("tx_power_w", tx_power_w), ("cpu_hz", cpu_hz)
    ):  # fmt: skip
        if not np.isfinite(value).all():
            raise ValueError(f"shield_decision: {name} = {value!r} has non-finite entries")
    active = np.asarray(remaining_bits) > 0.0
    # np.minimum/np.maximum: np.clip's Python layer costs more than the arithmetic here.
    power = np.minimum(np.maximum(np.asarray(tx_power_w, dtype=float), 0.0), s.max_tx_power_w)
    proposed_power = power * active
    cpu = np.minimum(np.maximum(np.asarray(cpu_hz, dtype=float), 0.0), s.max_user_cpu_hz) * active
    position = np.asarray(position_m, dtype=float)
    next_position, moved = safe_next_position(s, position, next_position_m)

    power = safe_powers(s, positions, position, proposed_power, scheme=scheme)
    sent = proposed_power > 0.0
    return ShieldedDecision(
        next_position_m=next_position,
        tx_power_w=power,
        cpu_hz=cpu,
        raised=sent & (power > proposed_power),
        silenced=sent & (power == 0.0),
        moved=moved,
    )


class LocalTail(NamedTuple):
    """The slots after the UAV's mission ended, each with a leading slot axis of length M."""

    next_position_m: np.ndarray  # (M, 3) the UAV stays where its mission ended [m]
    tx_power_w: np.ndarray  # (M, K) zeros: nobody offloads without a server
    cpu_hz: np.ndarray  # (M, K) F_max for a user with data, else 0 [Hz]
    flows: SlotFlows  # the model's flows of the M slots
    remaining_bits: np.ndarray  # (M, K) L_k at the end of each slot [bit]
    uav_energy_left_j: np.ndarray  # (M,) unchanged: the UAV uses nothing once it has left [J]
    uav_energy_overrun_j: np.ndarray  # (M,) [J]

    @property
    def num_slots(self) -> int:
        return self.tx_power_w.shape[0]


def local_tail(scenario, positions: Positions, state: SlotState, *, scheme: str) -> LocalTail:
    """The slots after the UAV's mission ends at `state`: every user with data computes locally
    at F_max until its task is done (docs/model.md rule 9). No slots if no data is left.

    The UAV no longer serves (`uav_serving` False), so it uses no energy and receives nothing.
    Who holds data in each slot follows from eq. (23) (user data remain) with the local bits of
    F_max alone; the slots are then one vectorised `slot_flows` call, which gives slot for slot the
    numbers of `slot_transition` (as `evaluate` does), so a plan ending with these slots is
    judged exactly as it was played.
    """
    s = scenario
    per_slot = local_bits(s.max_user_cpu_hz, s.slot_s, s.user_cycles_per_bit)
    left = np.asarray(state.remaining_bits, dtype=float)
    remaining = [left]
    while left.any():
        left = remaining_bits(left, per_slot * (left > 0.0), 0.0)
        remaining.append(left)
    carried = np.array(remaining)  # (M + 1, K)
    active = carried[:-1] > 0.0
    m = active.shape[0]
    hover = np.broadcast_to(state.position_m, (m, 3)).copy()
    silent = np.zeros(active.shape)
    cpu = np.where(active, s.max_user_cpu_hz, 0.0)
    flows = slot_flows(s, positions, hover, hover, silent, cpu, False, active, scheme=scheme)
    energy_left = np.full(m, state.uav_energy_left_j)
    return LocalTail(
        next_position_m=hover,
        tx_power_w=silent,
        cpu_hz=cpu,
        flows=flows,
        remaining_bits=carried[1:],
        uav_energy_left_j=energy_left,
        uav_energy_overrun_j=uav_energy_overrun_j(energy_left),
    )


def local_tail_cost(scenario, remaining_bits) -> np.ndarray:
    """The cost U_c of the local tail that `local_tail` plays from `remaining_bits` (..., K), in
    closed form: user k computes at F_max for the slots its L_k needs, n_k = floor((L_k - 1 bit)
    / b) + 1 with b the bits of a slot at F_max (a remainder under a bit is finished, as in
    `model.computing.remaining_bits`), each slot delta_t of delay and its energy at F_max. The
    cost is linear (eq. (25) (AverCost)), so the sum over users is the tail's. (...,)

    The environment's reward shaping uses it as the potential of a state: what finishing from
    there without the UAV would cost.
    """
    s = scenario
    left = np.asarray(remaining_bits, dtype=float)
    per_slot = local_bits(s.max_user_cpu_hz, s.slot_s, s.user_cycles_per_bit)
    slots = np.where(left > 0.0, np.floor((left - FINISHED_BELOW_BITS) / per_slot) + 1.0, 0.0)
    energy = local_energy_j(s.max_user_cpu_hz, s.slot_s, s.user_capacitance)
    total_slots = np.add.reduce(slots, axis=-1)
    return average_cost(total_slots * energy, total_slots * s.slot_s, s)
