"""Simple plan generators: the all-local baseline and three feasible heuristics.

`fly_and_serve_plan` visits the users one by one; `shared_hover_plan` hovers where the users left
finish soonest together, which suits TDMA (every user transmits in its own share of each slot);
`serial_plan` serves one user at a time in a given completion order (the lower bound's, say),
nobody interfering with it, which suits NOMA as a start for SCA/BCD.
All return a `model.plan.Plan` and compute nothing of the physics themselves: whatever they need
to know about a slot they ask the model (`slot_flows`, `slot_transition`).

Each keeps one promise: the plan it returns is one `model.evaluate.evaluate` finds feasible
(every task finished, no constraint broken in any slot). A greedy rule can still end with data
left or a budget overrun in a scenario it was not made for, so every generator hands its plan to
the model before returning it (`_judged`) and raises `InfeasiblePlanError` otherwise, naming
what breaks; the plan and its evaluation come along for a caller that reports how far the
heuristic got.
"""

from __future__ import annotations

import math

import numpy as np

from model.computing import local_bits
from model.evaluate import Evaluation, evaluate
from model.geometry import horizontal_distance_m
from model.plan import Plan, PlanError
from model.propulsion import (
    cheapest_propulsion_power_w,
    economical_speed_mps,
    propulsion_power_w,
)
from model.scenario import MAX_LOCAL_SLOTS
from model.transition import (
    check_scheme,
    gains_to_uav,
    initial_state,
    positions_of,
    slot_flows,
    slot_transition,
    time_share,
)
from solvers.safety import safe_powers, shield_decision

__all__ = [
    "InfeasiblePlanError",
    "NoFeasiblePlanError",
    "fly_and_serve_plan",
    "local_plan",
    "loiter_offset_m",
    "serial_plan",
    "shared_hover_plan",
    "what_breaks",
]


class NoFeasiblePlanError(RuntimeError):
    """A generator found no plan that keeps every constraint; the message says which and where."""


class InfeasiblePlanError(NoFeasiblePlanError):
    """A heuristic built a plan that the model finds infeasible.

    Attributes
    ----------
    plan : Plan
        The plan it built, which must not be used as a feasible one.
    evaluation : Evaluation
        The model's verdict on it (which constraints break, the data left).
    """

    def __init__(self, message: str, plan: Plan, evaluation: Evaluation):
        super().__init__(message)
        self.plan = plan
        self.evaluation = evaluation

    def __reduce__(self):
        # The default would call __init__ with the message only (a study's worker pickles it).
        return type(self), (str(self), self.plan, self.evaluation)


def what_breaks(scenario, evaluation: Evaluation) -> str:
    """What makes an evaluated plan infeasible, as a clause: the users left with data, each
    broken constraint with its slot count and worst violation, and the UAV energy used."""
    e = evaluation
    left = [
        f"user {user + 1} with {e.user_unfinished_bits[user]:.4g} bit unfinished"
        for user in np.flatnonzero(e.user_unfinished_bits > 0.0)
    ]
    broken = [
        f"{kind} broken in {report.slots} slot(s) (worst {report.worst:.4g} {report.unit})"
        for kind, report in e.violations.items()
        if report.slots
    ]
    return (
        f"leaves {', '.join(left) or 'no data unfinished'}"
        + (f"; {', '.join(broken)}" if broken else "")
        + f" (UAV energy {e.uav_energy_j:.6g} J of {scenario.uav_energy_budget_j:g} J)"
    )


def _judged(scenario, plan: Plan, scheme: str | None, heuristic: str) -> Plan:
    """`plan` if the model finds it feasible with `scheme` (None: a plan that sends nothing,
    which either scheme judges the same); `InfeasiblePlanError` otherwise, the message naming
    the heuristic, the scheme and what breaks (`what_breaks`); `PlanError`, naming the
    heuristic, for a plan the model cannot judge (too large to evaluate, say)."""
    name = heuristic if scheme is None else f"{heuristic} (scheme {scheme})"
    try:
        evaluation = evaluate(scenario, plan, scheme or "noma")
    except PlanError as error:
        raise PlanError(
            f"{name}: its plan of {plan.num_slots} slots cannot be judged, so it is not "
            f"handed over: {error}"
        ) from None
    if evaluation.feasible:
        return plan
    raise InfeasiblePlanError(
        f"{name} found no feasible plan: its plan of {evaluation.num_slots} slots "
        f"{what_breaks(scenario, evaluation)}",
        plan,
        evaluation,
    )


def local_plan(scenario) -> Plan:
    """Every user computes its whole task locally at F_max; nothing is offloaded.

    The UAV never starts its mission (``uav_serving`` is 0 throughout), so it uses no energy and
    its trajectory is not judged; the plan lasts the ceil(L_k C_k / (F_max delta_t)) slots the
    users need (2000 slots, 1000 s, at the defaults).

    Raises
    ------
    InfeasiblePlanError
        If the model finds the plan infeasible (see the module docstring).
    model.plan.PlanError
        If the plan is too large for `evaluate` to judge (`model.evaluate.MAX_EVALUATION_BYTES`).
    """
    bits_per_slot = local_bits(
        scenario.max_user_cpu_hz, scenario.slot_s, scenario.user_cycles_per_bit
    )
    num_slots = math.ceil(scenario.task_bits / bits_per_slot)
    k = scenario.num_users
    plan = Plan(
        positions_m=np.tile(scenario.uav_start, (num_slots + 1, 1)),
        tx_power_w=np.zeros((num_slots, k)),
        cpu_hz=np.full((num_slots, k), scenario.max_user_cpu_hz),
        uav_serving=np.zeros(num_slots, dtype=bool),
    )
    return _judged(scenario, plan, None, "all-local")


def fly_and_serve_plan(
    scenario, scheme: str = "noma", max_slots: int | None = None, *, loiter: bool = False
) -> Plan:
    """A feasible plan by a greedy heuristic: visit the users, let the secure ones transmit.

    The UAV cruises at the altitude in [Z_min, Z_max] farthest from the eavesdropper's, visits the
    users in nearest-neighbour order from q_S(0) at full speed and hovers above each until its
    task is done. In every slot each user computes at F_max and, of the users with data, the
    largest set found greedily transmits at full power (`_secure_transmitters`): start with all
    of them and silence, one at a time, the one furthest below R^sec_min (or, if the UAV's CPU
    is exceeded, the one offloading least) until every transmission is secure. The plan ends
    when all data is done.

    Parameters
    ----------
    scenario : Scenario
    scheme : {"noma", "tdma"}
        The scheme the plan is made for (it decides who can transmit securely together).
    max_slots : int, optional
        Give up after this many slots; by default the slots the energy budget lasts in hover.
    loiter : bool
        At a waypoint, fly back and forth at the economical speed instead of hovering (see
        `loiter_offset_m`); off by default.

    Raises
    ------
    NoFeasiblePlanError
        If a waypoint breaks collision avoidance, or the budget does not last one slot in hover.
    InfeasiblePlanError
        If the plan it builds is infeasible (data left when the slots run out, the UAV's energy
        overspent, ...); the message names what breaks.
    """
    check_scheme(scheme)
    s = scenario
    positions = positions_of(s)
    hover_power_w = float(propulsion_power_w(0.0, s))
    if max_slots is None:
        max_slots = _slots_of_budget(s, hover_power_w)
        if max_slots < 1:
            raise NoFeasiblePlanError(
                f"the UAV's energy budget of {s.uav_energy_budget_j:g} J does not last one "
                f"slot of {s.slot_s:g} s in hover ({hover_power_w:.6g} W); shorten slot_s"
            )
    cruise_z = max((s.min_altitude_m, s.max_altitude_m), key=lambda z: abs(z - s.eve_altitude_m))
    waypoints = [np.array([*s.users_xy[k], cruise_z]) for k in _visit_order(s)]
    for k, point in zip(_visit_order(s), waypoints, strict=True):
        gap = float(s.eve_disk.distance_m(point))
        if gap < s.min_eve_distance_m:
            raise NoFeasiblePlanError(
                f"user {k + 1}: hovering above it at {cruise_z} m is {gap:.3g} m from the "
                f"eavesdropper's disk, closer than d_min = {s.min_eve_distance_m} m"
            )

    state = initial_state(s)
    path = [state.position_m]
    powers, cpus = [], []
    max_step_m = s.max_speed_mps * s.slot_s
    cpu = np.full(s.num_users, s.max_user_cpu_hz)
    for k, target in zip(_visit_order(s), waypoints, strict=True):
        loiter_m = loiter_offset_m(s, target) if loiter else None
        while state.remaining_bits[k] > 0.0 and len(powers) < max_slots:
            there = _step_towards(state.position_m, target, max_step_m, loiter_m)
            power = _secure_transmitters(s, positions, state, scheme)
            state = slot_transition(s, positions, state, there, power, cpu, scheme=scheme).state
            path.append(state.position_m)
            powers.append(power)
            cpus.append(cpu)
        if not (state.remaining_bits > 0.0).any() or len(powers) >= max_slots:
            break
    plan = Plan(np.array(path), np.array(powers), np.array(cpus))
    return _judged(s, plan, scheme, "fly-and-serve" + (", loitering" if loiter else ""))


def _slots_of_budget(scenario, power_w: float) -> int:
    """The whole slots the UAV's energy budget lasts at `power_w`; with no propulsion power at
    all, one more than all-local computing takes (every user computes at F_max in every slot,
    so the plan ends before)."""
    energy_j = power_w * scenario.slot_s
    if energy_j <= 0.0:
        return MAX_LOCAL_SLOTS + 1
    return int(scenario.uav_energy_budget_j / energy_j)


def _step_towards(here_m, target_m, max_step_m: float, loiter_m=None) -> np.ndarray:
    """The next position on the way to `target_m` at full speed; once there, `target_m` again
    (hover) or, with a loiter offset, `target_m + loiter_m`, from where the next step returns."""
    offset = target_m - here_m
    distance = float(np.sqrt(offset @ offset))
    if distance == 0.0 and loiter_m is not None:
        return target_m + loiter_m
    if distance <= max_step_m:
        return target_m
    return here_m + offset * (max_step_m / distance)


def loiter_offset_m(scenario, point_m) -> np.ndarray | None:
    """The back-and-forth step that replaces hovering at `point_m`, or None if none fits.

    Rotary-wing propulsion is cheapest near `economical_speed_mps` (126 W against 168.5 W in
    hover with Table I's constants), and the model charges a slot by its straight-line speed,
    so flying one slot out at that speed and one slot back costs a quarter less than hovering
    while the UAV stays within a few metres of the point. The step is horizontal, away from the
    eavesdropper's centre, else the other way or vertical: the first that stays in the area and
    the altitude range and keeps d_min from the disk.
    """
    s = scenario
    step = economical_speed_mps(s) * s.slot_s
    away = np.asarray(point_m[:2], dtype=float) - s.eve_centre
    norm = float(np.linalg.norm(away))
    horizontal = np.array([*(away / norm), 0.0]) if norm > 0.0 else np.array([1.0, 0.0, 0.0])
    for direction in (horizontal, -horizontal, np.array([0.0, 0.0, 1.0]), np.array([0, 0, -1.0])):
        moved = point_m + step * direction
        inside = (0.0 <= moved[0] <= s.area_m[0]) and (0.0 <= moved[1] <= s.area_m[1])
        altitude_ok = s.min_altitude_m <= moved[2] <= s.max_altitude_m
        gap = float(s.eve_disk.distance_m(moved))
        if inside and altitude_ok and gap >= s.min_eve_distance_m:
            return step * direction
    return None


def _visit_order(scenario) -> list[int]:
    """Users in nearest-neighbour order from the UAV's start (horizontal distances)."""
    unvisited = list(range(scenario.num_users))
    here = scenario.uav_start[:2]
    order = []
    while unvisited:
        distances = horizontal_distance_m(scenario.users_xy[unvisited], here)
        nearest = unvisited.pop(int(np.argmin(distances)))
        order.append(nearest)
        here = scenario.users_xy[nearest]
    return order


def _secure_transmitters(scenario, positions, state, scheme) -> np.ndarray:
    """Full power for the largest set of users with data found greedily whose transmissions are
    all secure and fit the UAV's CPU: the safety layer's power step
    (`solvers.safety.safe_powers`) from everyone at full power, which drops the user furthest
    below R_min^sec (or, past F_S^max, the smallest contributor) until every transmission holds.

    Full power is P_max, or less where P_max alone would overfill the UAV's CPU
    (`_cpu_filling_power_w`): else, with a quiet channel (a low sigma_S^2), the layer silences a
    user whose rate alone exceeds F_S^max / C_S in every slot, and the user is never served.
    """
    s = scenario
    gain_to_uav = gains_to_uav(s, positions, state.position_m)
    full = np.minimum(s.max_tx_power_w, _cpu_filling_power_w(s, gain_to_uav, scheme))
    everyone = np.where(state.remaining_bits > 0.0, full, 0.0)
    return safe_powers(s, positions, state.position_m, everyone, scheme=scheme)


# The share of F_S^max a user alone at `_cpu_filling_power_w` fills: a hair below all of it, so
# that rounding in the rate never puts its bits over the CPU. [1]
CPU_FILL = 1.0 - 1e-9


def _uav_cpu_bits_per_slot(scenario) -> float:
    """The bits the UAV computes in a slot at F_S^max, eq. (16a) (fsk) solved for L^off. [bit]"""
    return scenario.max_uav_cpu_hz * scenario.slot_s / scenario.uav_cycles_per_bit


def _cpu_filling_power_w(scenario, gain_to_uav, scheme: str) -> np.ndarray:
    """(K,) the power at which each user alone fills `CPU_FILL` of the UAV's CPU. [W]

    The rate at S that fills it is F_S^max / C_S (eq. (16a) (fsk)); with nobody interfering the SINR
    at S is h_{k,S} p_k / sigma_S^2 (eq. (4) (SNRkS), the first term of eq. (41) (tdmasc)), so the
    rate B s log2(1 + SINR) reaches it at p_k = (2^(R / (B s)) - 1) sigma_S^2 / h_{k,S}. A user's
    credited bits come from its secrecy rate, below its rate at S, which interference only
    lowers: at this power or less a user alone never overfills the CPU. inf where no power
    could (the exponent beyond float range).
    """
    s = scenario
    rate_bps = CPU_FILL * _uav_cpu_bits_per_slot(s) / s.slot_s
    exponent = rate_bps * math.log(2.0) / (s.bandwidth_hz * time_share(scheme, s.num_users))
    with np.errstate(over="ignore", divide="ignore"):  # beyond float range is no limit: inf
        return np.expm1(exponent) * s.noise_at_uav_w / np.asarray(gain_to_uav)


# Hover candidates of `shared_hover_plan` lie on a grid of this spacing, at Z_min and Z_max. [m]
GRID_SPACING_M = 25.0


def shared_hover_plan(
    scenario, scheme: str = "noma", max_slots: int | None = None, *, loiter: bool = False
) -> Plan:
    """Hover where the users still holding data finish soonest together; move on as they finish.

    Each time the set of users with data changes, the UAV picks, among grid points at Z_min and
    Z_max that keep d_min from the eavesdropper's disk, the one minimising the slots to fly there
    plus the slots the slowest remaining user then needs (alone at P_max and F_max, by the
    model's rates, offloading at most what the UAV's CPU computes), and flies there at full
    speed. In every slot the largest set of users found greedily transmits at full power (drop
    the one furthest below R_min^sec, or the smallest offloader when the UAV's CPU is exceeded;
    `_secure_transmitters`) and everyone computes at F_max.

    Parameters
    ----------
    scenario : Scenario
    scheme : {"noma", "tdma"}
    max_slots : int, optional
        Give up after this many slots; by default the slots the energy budget lasts at the most
        economical speed.
    loiter : bool
        At a hover point, fly back and forth at the economical speed instead of hovering (see
        `loiter_offset_m`); off by default.

    Raises
    ------
    NoFeasiblePlanError
        If no grid point keeps d_min from the eavesdropper's disk, or the budget does not last
        one slot at the economical speed.
    InfeasiblePlanError
        If the plan it builds is infeasible; the message names what breaks.
    """
    s = scenario
    positions = positions_of(s)
    points = _hover_candidates(s)
    if points.shape[0] == 0:
        raise NoFeasiblePlanError(
            f"no hover point on the {GRID_SPACING_M:g} m grid keeps d_min = "
            f"{s.min_eve_distance_m} m from the eavesdropper's disk"
        )
    if max_slots is None:
        cheapest_w = cheapest_propulsion_power_w(s)
        max_slots = _slots_of_budget(s, cheapest_w)
        if max_slots < 1:
            raise NoFeasiblePlanError(
                f"the UAV's energy budget of {s.uav_energy_budget_j:g} J does not last one "
                f"slot of {s.slot_s:g} s at its cheapest speed ({cheapest_w:.6g} W); shorten "
                "slot_s"
            )
    bits_alone = _bits_alone_per_slot(s, positions, points, scheme)
    bits_locally = local_bits(s.max_user_cpu_hz, s.slot_s, s.user_cycles_per_bit)
    max_step = s.max_speed_mps * s.slot_s
    cpu = np.full(s.num_users, s.max_user_cpu_hz)

    state = initial_state(s)
    path, powers, cpus = [state.position_m], [], []
    target, served = None, None
    while (state.remaining_bits > 0.0).any() and len(powers) < max_slots:
        holding = state.remaining_bits > 0.0
        if served is None or not np.array_equal(holding, served):
            served = holding
            fly_slots = np.ceil(np.linalg.norm(points - state.position_m, axis=1) / max_step)
            finish_slots = np.where(
                holding, state.remaining_bits / (bits_alone + bits_locally), 0.0
            ).max(axis=1)
            target = points[int(np.argmin(fly_slots + finish_slots))]
            loiter_m = loiter_offset_m(s, target) if loiter else None
        there = _step_towards(state.position_m, target, max_step, loiter_m)
        power = _secure_transmitters(s, positions, state, scheme)
        state = slot_transition(s, positions, state, there, power, cpu, scheme=scheme).state
        path.append(state.position_m)
        powers.append(power)
        cpus.append(cpu)
    plan = Plan(np.array(path), np.array(powers), np.array(cpus))
    return _judged(s, plan, scheme, "shared-hover" + (", loitering" if loiter else ""))


# How many slots of its last offloading rate before the user served finishes the UAV already
# heads for the next one (`serial_plan`); each is tried and the cheapest feasible plan kept.
SERIAL_LEAD_SLOTS = (0, 2, 4, 6, 8)


def serial_plan(scenario, order, scheme: str = "noma", lead_slots: int | None = None) -> Plan:
    """One user at a time in the completion `order` (users from 1): the UAV flies at full speed
    to above the user served at Z_min, or on to the next once the user served has less left
    than `lead_slots` slots of its last offloaded bits; with NOMA the user served sends at P_max
    and the others are silent, with TDMA every user with data sends at P_max in its own share
    (nobody interferes there); every user with data computes at F_max. Each slot goes through the
    safety layer (`solvers.safety.shield_decision`: d_min along the flight, the box, a power
    raised or silenced to be secure), so only the UAV's energy can break.

    Nobody interferes with the user served, which is how the lower bound's completion order
    (`solvers.bound.Bound.ranked_orders`) is met fastest; from this start SCA/BCD finds cheaper
    NOMA plans than from the other heuristics on most layouts measured (docs/sca.md, "The SCA/BCD
    optimiser").

    Parameters
    ----------
    scenario : Scenario
    order : sequence of int
        Every user once, from 1 (the bound's numbering).
    scheme : {"noma", "tdma"}
    lead_slots : int, optional
        As above; by default each of `SERIAL_LEAD_SLOTS` is tried and the cheapest feasible plan
        returned.

    Raises
    ------
    ValueError
        If `order` is not a permutation of the users 1 .. K.
    InfeasiblePlanError
        If no plan so built is feasible (the UAV's energy runs out); the message names what
        breaks in the last one tried.
    """
    s = scenario
    check_scheme(scheme)
    users = [int(user) - 1 for user in order]
    if sorted(users) != list(range(s.num_users)):
        raise ValueError(
            f"order = {tuple(order)!r}; allowed: each of the users 1 .. {s.num_users} once"
        )
    if lead_slots is not None:
        return _judged(s, _serial_slots(s, users, scheme, lead_slots), scheme, "serial")
    best, last_error = None, None
    for lead in SERIAL_LEAD_SLOTS:
        try:
            plan = serial_plan(s, order, scheme, lead)
        except InfeasiblePlanError as error:
            last_error = error
            continue
        cost = evaluate(s, plan, scheme).cost
        if best is None or cost < best[0]:
            best = (cost, plan)
    if best is None:
        raise last_error
    return best[1]


def _serial_slots(scenario, users: list[int], scheme: str, lead_slots: int) -> Plan:
    """The slots of `serial_plan` for one lead, until every task is done or the budget's
    slots at the cheapest speed are flown."""
    s = scenario
    positions = positions_of(s)
    state = initial_state(s)
    path, powers, cpus = [state.position_m], [], []
    step_m = s.max_speed_mps * s.slot_s
    last_bits = np.zeros(s.num_users)
    cpu = np.full(s.num_users, s.max_user_cpu_hz)
    max_slots = _slots_of_budget(s, cheapest_propulsion_power_w(s))
    while (state.remaining_bits > 0.0).any() and len(powers) < max_slots:
        waiting = [user for user in users if state.remaining_bits[user] > 0.0]
        served = waiting[0]
        heading = served
        if len(waiting) > 1 and state.remaining_bits[served] < lead_slots * last_bits[served]:
            heading = waiting[1]
        target = np.array([*s.users_xy[heading], s.min_altitude_m])
        there = _step_towards(state.position_m, target, step_m)
        if scheme == "tdma":  # own time shares: the others send too, interfering with nobody
            power = np.where(state.remaining_bits > 0.0, s.max_tx_power_w, 0.0)
        else:
            power = np.zeros(s.num_users)
            power[served] = s.max_tx_power_w
        decision = shield_decision(
            s, positions, state.position_m, state.remaining_bits, there, power, cpu, scheme=scheme
        )
        outcome = slot_transition(
            s, positions, state, decision.next_position_m, decision.tx_power_w, decision.cpu_hz,
            scheme=scheme,
        )  # fmt: skip
        sent = outcome.flows.offloaded_bits
        last_bits = np.where(sent > 0.0, sent, last_bits)
        state = outcome.state
        path.append(state.position_m)
        powers.append(decision.tx_power_w)
        cpus.append(decision.cpu_hz)
    return Plan(np.array(path), np.array(powers), np.array(cpus))


def _hover_candidates(scenario) -> np.ndarray:
    """Grid points at Z_min and Z_max (distinct) that keep d_min from the disk, (M, 3). [m]"""
    s = scenario
    xs = np.arange(0.0, s.area_m[0] + 1e-9, GRID_SPACING_M)
    ys = np.arange(0.0, s.area_m[1] + 1e-9, GRID_SPACING_M)
    grid_x, grid_y = np.meshgrid(xs, ys)
    layers = []
    for altitude in sorted({s.min_altitude_m, s.max_altitude_m}):
        points = np.column_stack([grid_x.ravel(), grid_y.ravel(), np.full(grid_x.size, altitude)])
        gap = s.eve_disk.distance_m(points)
        # A little more than d_min, so a hover point is never on the bound itself.
        layers.append(points[gap >= s.min_eve_distance_m * (1.0 + 1e-3)])
    return np.vstack(layers)


def _bits_alone_per_slot(scenario, positions, points, scheme) -> np.ndarray:
    """(M, K) bits each user offloads in a slot at each point alone at P_max (0 if insecure),
    at most what the UAV computes in a slot (`_secure_transmitters` keeps a user within it)."""
    s = scenario
    k, m = s.num_users, points.shape[0]
    alone_at = np.repeat(points[:, None, :], k, axis=1)  # (M, K, 3): one slot per user alone
    alone = np.broadcast_to(np.eye(k) * s.max_tx_power_w, (m, k, k))
    flows = slot_flows(
        s,
        positions,
        alone_at,
        alone_at,
        alone,
        np.zeros((m, k, k)),
        True,
        alone > 0.0,
        scheme=scheme,
    )
    return np.minimum(
        flows.offloaded_bits[:, np.arange(k), np.arange(k)], _uav_cpu_bits_per_slot(s)
    )
