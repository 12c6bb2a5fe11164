"""One slot of the system: the transition that the environment and `evaluate` both call.

A slot n starts from a `SlotState` (UAV position q_S(n), remaining data L_k(n), UAV energy left)
and a decision (where the UAV flies, each user's power and CPU frequency, whether the UAV is still
on its mission). `slot_transition` returns the next state, every rate, bit and joule of the slot,
its cost U_c(n) and how far each constraint of P1 is broken. Everything broadcasts over leading
batch axes, so a batch of environments steps with one call.

The slot is two steps, each its own function. `slot_flows` is what happens in the slot once it is
known which users still hold data: it needs nothing else from the state, so `evaluate` runs it for
all slots of a plan in one call. `advance` is the recursion: the remaining data and the UAV's
energy carried into the next slot. `slot_transition` is the two in turn.

The rules of docs/model.md are applied here and nowhere else:

1. a user with no data left at the start of the slot is idle: it neither computes nor transmits;
2. a transmission (p > 0) below R^sec_min is a secrecy violation, is not credited, and still
   costs its energy and still interferes;
3. the remaining data follows eq. (23) (user data remain);
4. an active user is charged for the whole slot as planned (so is the UAV's CPU);
5. delay counts the slots a user starts with data.

The UAV's mission. A plan says per slot whether the UAV is still serving. While it serves it flies
from q_S(n) to q_S(n+1), receives and computes; once it has left (a plan's all-local baseline
never starts) it costs no energy and is not held to the trajectory constraints, and nothing the
users send is received. This is how a plan whose users finish locally is judged without charging
a UAV that is not there; the environment and the optimiser keep the UAV serving throughout.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from model.channel import ground_to_air_gain
from model.computing import (
    local_bits,
    local_energy_j,
    offloaded_bits,
    remaining_bits,
    transmit_energy_j,
    uav_computing_energy_j,
    uav_cpu_hz,
    uav_energy_left_j,
)
from model.constraints import SlotViolations
from model.cost import average_cost
from model.geometry import horizontal_distance_m, speed_mps
from model.propulsion import flight_energy_j, propulsion_power_w
from model.rates import (
    EveChannels,
    eve_channels,
    eve_worst_case_sinr,
    rate_bps,
    secrecy_rate_bps,
    uav_sinr,
)

SCHEMES = ("noma", "tdma")

# A constraint broken by at most this fraction of its bound is floating-point noise (a speed of
# 20.000000000000004 m/s from v delta_t recomputed as a norm), not a decision: the tolerance is
# inclusive. Bounds of zero stay strict.
FEASIBILITY_RTOL = 1e-9


def check_scheme(scheme: str) -> str:
    """The scheme name, or a ValueError naming the allowed ones."""
    if scheme not in SCHEMES:
        raise ValueError(f"scheme = {scheme!r} is not allowed; allowed: {', '.join(SCHEMES)}")
    return scheme


def time_share(scheme: str, num_users: int) -> float:
    """The share of a slot a user transmits in: all of it with NOMA, 1/K with TDMA."""
    return 1.0 if scheme == "noma" else 1.0 / num_users


class Positions(NamedTuple):
    """What follows from where the users are and nothing else: their positions and E's bounds.

    Build it once per layout of users with `positions_of`; stack several with `stack_positions`
    for a batch.
    """

    users_xy_m: np.ndarray  # (..., K, 2) [m]
    eve: EveChannels


def positions_of(scenario, users_xy_m=None) -> Positions:
    """The positions of a scenario's users (or of other user positions in the same system)."""
    users = scenario.users_xy if users_xy_m is None else np.asarray(users_xy_m, dtype=float)
    return Positions(users, eve_channels(scenario, users))


def stack_positions(many) -> Positions:
    """A batch of `Positions` with the same K along a new leading axis."""
    many = list(many)
    eves = [pos.eve for pos in many]
    return Positions(
        np.stack([pos.users_xy_m for pos in many]),
        EveChannels(*(np.stack(parts) for parts in zip(*eves, strict=True))),
    )


class SlotState(NamedTuple):
    """The system at the start of a slot."""

    position_m: np.ndarray  # (..., 3) q_S(n) [m]
    remaining_bits: np.ndarray  # (..., K) L_k(n) [bit]
    uav_energy_left_j: np.ndarray  # (...,) E_S(n) - E_S^min [J]


def initial_state(scenario, batch_shape=()) -> SlotState:
    """q_S(0) = q_S^I, L_k(0) = L_k and the whole energy budget, for a batch of any shape."""
    shape = tuple(batch_shape)
    budget = np.full(shape, scenario.uav_energy_budget_j)
    return SlotState(
        np.broadcast_to(scenario.uav_start, (*shape, 3)).copy(),
        np.full((*shape, scenario.num_users), scenario.task_bits),
        budget[()],  # a numpy scalar for one environment: its arithmetic is the cheapest
    )


class SlotFlows(NamedTuple):
    """What happens in one slot, given which users start it with data."""

    active: np.ndarray  # (..., K) T_k(n): the user starts the slot with data
    transmitting: np.ndarray  # (..., K) active and p_k(n) > 0
    tx_power_w: np.ndarray  # (..., K) the power sent: the plan's for active users, else 0 [W]
    rate_at_uav_bps: np.ndarray  # (..., K) R_{k,S}(n), zero once the UAV has left
    rate_at_eve_bps: np.ndarray  # (..., K) R^ub_{k,E}(n)
    secrecy_rate_bps: np.ndarray  # (..., K) R^sec_k(n)
    local_bits: np.ndarray  # (..., K) L^loc_k(n)
    offloaded_bits: np.ndarray  # (..., K) L^off_k(n), credited transmissions only
    user_energy_j: np.ndarray  # (..., K) E^loc_k(n) + E^off_k(n)
    speed_mps: np.ndarray  # (...,) v(n)
    flight_energy_j: np.ndarray  # (...,) E_S^fly(n), zero once the UAV has left
    uav_computing_energy_j: np.ndarray  # (...,) sum_k E^com_{S,k}(n)
    cost: np.ndarray  # (...,) U_c(n), the slot's share of eq. (25) (AverCost)
    violations: SlotViolations  # one field per constraint of `model.constraints.CONSTRAINTS`


class SlotOutcome(NamedTuple):
    """One slot: the next state, what happened, and the energy used beyond the budget so far."""

    state: SlotState  # at the start of slot n+1
    flows: SlotFlows
    # (...,) energy used beyond E_S^max - E_S^min, eq. (20) (ESN) [J]
    uav_energy_overrun_j: np.ndarray


class SlotRates(NamedTuple):
    """The rates of a slot's transmissions while the UAV serves. [bit/s]"""

    sinr_at_uav: np.ndarray  # (..., K) eq. (4) (SNRkS), or eq. (41) (tdmasc) with TDMA
    sinr_at_eve: np.ndarray  # (..., K) the eavesdropper's worst case gamma^ub_{k,E}
    at_uav_bps: np.ndarray  # (..., K) R_{k,S}
    at_eve_bps: np.ndarray  # (..., K) R^ub_{k,E}
    secrecy_bps: np.ndarray  # (..., K) R^sec_k, eq. (12); its floor is eq. (13) (ratesec)


def gains_to_uav(scenario, positions: Positions, position_m):
    """h_{k,S} from every user to the UAV at `position_m` (..., 3), eq. (3) (ChannelGain). [1]"""
    position = np.asarray(position_m, dtype=float)
    horizontal = horizontal_distance_m(positions.users_xy_m, position[..., None, :])
    return ground_to_air_gain(horizontal, position[..., None, 2], scenario)


def slot_rates(
    scenario, positions: Positions, gain_to_uav, tx_power_w, *, scheme: str, decoded_after=None
) -> SlotRates:
    """Every user's rate at the UAV and at the eavesdropper, and its secrecy rate, for the
    powers sent (zero for a silent or idle user) and the gains of `gains_to_uav`
    (`decoded_after`: their SIC order, `model.rates.sic_decoded_after`, where known)."""
    s = scenario
    noma = scheme == "noma"
    share = time_share(scheme, s.num_users)
    sinr_at_uav = uav_sinr(
        gain_to_uav, tx_power_w, s.noise_at_uav_w, noma=noma, decoded_after=decoded_after
    )
    sinr_at_eve = eve_worst_case_sinr(
        positions.eve, tx_power_w, s.jammer_power_w, s.noise_at_eve_w, noma=noma
    )
    at_uav = rate_bps(sinr_at_uav, s.bandwidth_hz, share)
    at_eve = rate_bps(sinr_at_eve, s.bandwidth_hz, share)
    return SlotRates(sinr_at_uav, sinr_at_eve, at_uav, at_eve, secrecy_rate_bps(at_uav, at_eve))


def _sum_users(values):
    """Sum over the users' axis; `np.add.reduce` skips the Python layer of `ndarray.sum`."""
    return np.add.reduce(values, axis=-1)


def excess_over(value, limit: float):
    """How far `value` exceeds `limit` (a "<=" constraint), zero within `FEASIBILITY_RTOL`."""
    over = value - limit
    return over * (over > FEASIBILITY_RTOL * abs(limit))


def secrecy_shortfall_bps(secrecy_rate_bps, scenario):
    """How far a secrecy rate falls below R_min^sec, zero within `FEASIBILITY_RTOL`: a
    transmission with a positive shortfall breaks eq. (13) (ratesec). [bit/s]"""
    return excess_over(-secrecy_rate_bps, -scenario.min_secrecy_rate_bps)


def _outside(value, low: float, high: float):
    """How far `value` lies outside [low, high], zero within `FEASIBILITY_RTOL` of the range."""
    over = np.maximum(value - high, low - value)
    return over * (over > FEASIBILITY_RTOL * max(abs(low), abs(high)))


def slot_flows(
    scenario,
    positions: Positions,
    position_m,
    next_position_m,
    tx_power_w,
    cpu_hz,
    uav_serving,
    active,
    *,
    scheme: str = "noma",
) -> SlotFlows:
    """Rates, bits, energies, cost and constraint terms of a slot, given who is active.

    Parameters
    ----------
    scenario : Scenario
        The system's parameters.
    positions : Positions
        User positions and the eavesdropper's bounds (`positions_of`); batch axes allowed.
    position_m, next_position_m : array_like
        (..., 3) q_S(n) and q_S(n+1). [m]
    tx_power_w : array_like
        (..., K) planned p_k(n). [W]
    cpu_hz : array_like
        (..., K) planned f_k(n). [Hz]
    uav_serving : bool or array_like
        (...,) whether the UAV is still on its mission in this slot (see the module docstring).
    active : array_like of bool
        (..., K) which users start the slot with data, T_k(n).
    scheme : {"noma", "tdma"}
        NOMA at S, or the TDMA benchmark with the slot shared equally by the K users.
    """
    noma = scheme == "noma"
    if not noma and scheme != "tdma":
        check_scheme(scheme)
    s = scenario
    share = time_share(scheme, s.num_users)
    position = np.asarray(position_m, dtype=float)
    next_position = np.asarray(next_position_m, dtype=float)
    # A plain bool stays one: numpy's 0-d arrays cost far more per operation.
    serving = uav_serving if isinstance(uav_serving, bool) else np.asarray(uav_serving, bool)
    planned_power = np.asarray(tx_power_w, dtype=float)
    planned_cpu = np.asarray(cpu_hz, dtype=float)

    # Rule 1: an idle user is silent and does not compute, whatever the plan says.
    power = np.maximum(planned_power, 0.0) * active
    cpu = np.maximum(planned_cpu, 0.0) * active
    transmitting = power > 0.0

    # Rates at q_S(n): the UAV receives only while it serves.
    gain_to_uav = gains_to_uav(s, positions, position)
    rates = slot_rates(s, positions, gain_to_uav, power, scheme=scheme)
    at_uav, at_eve = rates.at_uav_bps, rates.at_eve_bps
    secrecy = rates.secrecy_bps
    if serving is not True:
        at_uav = at_uav * np.asarray(serving)[..., None]
        secrecy = secrecy_rate_bps(at_uav, at_eve)

    # Rule 2: only secure transmissions are credited.
    secrecy_shortfall = secrecy_shortfall_bps(secrecy, s) * transmitting
    credited = transmitting & (secrecy_shortfall == 0.0)
    off_bits = offloaded_bits(secrecy * credited, s.slot_s)

    # Energy: the users' (rule 4), the UAV's computing and its flight while it serves.
    user_energy = local_energy_j(cpu, s.slot_s, s.user_capacitance) + transmit_energy_j(
        power, s.slot_s, share
    )
    server_cpu = uav_cpu_hz(off_bits, s.slot_s, s.uav_cycles_per_bit)
    speed = speed_mps(position, next_position, s.slot_s)
    # The whole flight q_S(n) -> q_S(n+1) keeps d_min, not only its end (docs/model.md rule 6); the
    # distance is needed exactly only below d_min, where it is a violation.
    disk_gap = s.eve_disk.segment_distance_m(
        position, next_position, exact_below_m=s.min_eve_distance_m
    )
    return SlotFlows(
        active=active,
        transmitting=transmitting,
        tx_power_w=power,
        rate_at_uav_bps=at_uav,
        rate_at_eve_bps=at_eve,
        secrecy_rate_bps=secrecy,
        local_bits=local_bits(cpu, s.slot_s, s.user_cycles_per_bit),
        offloaded_bits=off_bits,
        user_energy_j=user_energy,
        speed_mps=speed,
        flight_energy_j=flight_energy_j(propulsion_power_w(speed, s), s.slot_s) * serving,
        uav_computing_energy_j=_sum_users(
            uav_computing_energy_j(server_cpu, s.slot_s, s.uav_capacitance)
        ),
        # Rule 5: an active user's slot is delta_t of delay.
        cost=average_cost(_sum_users(user_energy), s.slot_s * _sum_users(active), s),
        # One keyword per constraint of `model.constraints.CONSTRAINTS` whose amount is the
        # slot's own; the UAV's energy budget, eq. (20) (ESN), is the state's, in `advance`.
        violations=SlotViolations(
            # eq. (26a) (eq:1a): v(n) above V_S^max [m/s]
            speed=excess_over(speed, s.max_speed_mps) * serving,
            # eq. (26d) (eq:1d): z_S(n+1) outside [Z_min, Z_max] [m]
            altitude=_outside(next_position[..., 2], s.min_altitude_m, s.max_altitude_m) * serving,
            # eq. (26b) (eq:1b): d_min minus the distance from the slot's flight to E's disk [m]
            collision=excess_over(-disk_gap, -s.min_eve_distance_m) * serving,
            # eq. (13) (ratesec): R^sec_min minus R^sec_k of a transmission, per user [bit/s]
            secrecy=secrecy_shortfall,
            # eq. (17) (Lkoff): sum_k f_Sk above F_S^max [Hz]
            uav_cpu=excess_over(_sum_users(server_cpu), s.max_uav_cpu_hz),
            # eq. (26e) (eq:1e): p_k outside [0, P_k^max] for an active user [W]
            power=_outside(planned_power, 0.0, s.max_tx_power_w) * active,
            # eq. (26f) (eq:1f): f_k outside [0, F_k^max] for an active user [Hz]
            frequency=_outside(planned_cpu, 0.0, s.max_user_cpu_hz) * active,
        ),
    )


def advance(state: SlotState, flows: SlotFlows, next_position_m) -> SlotOutcome:
    """Carry the state into the next slot: rule 3's remaining data and the UAV's energy."""
    energy_left = uav_energy_left_j(
        state.uav_energy_left_j, flows.flight_energy_j, flows.uav_computing_energy_j
    )
    return SlotOutcome(
        state=SlotState(
            np.asarray(next_position_m, dtype=float),
            remaining_bits(state.remaining_bits, flows.local_bits, flows.offloaded_bits),
            energy_left,
        ),
        flows=flows,
        uav_energy_overrun_j=uav_energy_overrun_j(energy_left),
    )


def uav_energy_overrun_j(energy_left_j):
    """Energy used beyond the budget E_S^max - E_S^min, from the energy left; eq. (20) (ESN). [J]"""
    return excess_over(-energy_left_j, 0.0)


def slot_transition(
    scenario,
    positions: Positions,
    state: SlotState,
    next_position_m,
    tx_power_w,
    cpu_hz,
    uav_serving=True,
    *,
    scheme: str = "noma",
) -> SlotOutcome:
    """Advance the system by one slot: `slot_flows` for the users active in `state`, then
    `advance`.

    Parameters are those of `slot_flows`, with the slot's start taken from `state`.
    """
    flows = slot_flows(
        scenario,
        positions,
        state.position_m,
        next_position_m,
        tx_power_w,
        cpu_hz,
        uav_serving,
        state.remaining_bits > 0.0,
        scheme=scheme,
    )
    return advance(state, flows, next_position_m)
