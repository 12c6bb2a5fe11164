"""Simple plan generators: the all-local baseline and a feasible fly-and-serve heuristic.

Both return a `model.plan.Plan` and compute nothing of the physics themselves: whatever they need
to know about a slot they ask the model (`slot_flows`, `slot_transition`).
"""

from __future__ import annotations

import math

import numpy as np

from model.geometry import distance_to_disk_m, horizontal_distance_m
from model.plan import Plan
from model.transition import check_scheme, initial_state, layout, slot_flows, slot_transition

__all__ = ["NoFeasiblePlanError", "fly_and_serve_plan", "local_plan"]


class NoFeasiblePlanError(RuntimeError):
    """A generator found no plan that keeps every constraint; the message says which and where."""


def local_plan(scenario) -> Plan:
    """Every user computes its whole task locally at F_max; nothing is offloaded.

    The UAV never starts its mission (``uav_serving`` is 0 throughout), so it uses no energy and
    its trajectory is not judged; the plan lasts the ceil(L_k C_k / (F_max delta_t)) slots the
    users need (2000 slots, 1000 s, at the defaults).
    """
    bits_per_slot = scenario.max_user_cpu_hz * scenario.slot_s / scenario.user_cycles_per_bit
    num_slots = math.ceil(scenario.task_bits / bits_per_slot)
    k = scenario.num_users
    return Plan(
        positions_m=np.tile(scenario.uav_start, (num_slots + 1, 1)),
        tx_power_w=np.zeros((num_slots, k)),
        cpu_hz=np.full((num_slots, k), scenario.max_user_cpu_hz),
        uav_serving=np.zeros(num_slots, dtype=bool),
    )


def fly_and_serve_plan(scenario, scheme: str = "noma", max_slots: int | None = None) -> Plan:
    """A feasible plan by a greedy heuristic: visit the users, let the secure ones transmit.

    The UAV cruises at the altitude in [Z_min, Z_max] farthest from the eavesdropper's, visits the
    users in nearest-neighbour order from q_S(0) at full speed and hovers above each until its
    task is done. In every slot each user computes at F_max and, of the users with data, the
    largest set found greedily transmits at P_max: start with all of them and silence, one at a
    time, the one furthest below R^sec_min (or, if the UAV's CPU is exceeded, the one offloading
    least) until every transmission is secure. The plan ends when all data is done.

    Parameters
    ----------
    scenario : Scenario
    scheme : {"noma", "tdma"}
        The scheme the plan is made for (it decides who can transmit securely together).
    max_slots : int, optional
        Give up after this many slots; by default the slots the energy budget lasts in hover.

    Raises
    ------
    NoFeasiblePlanError
        If a waypoint breaks collision avoidance.
    """
    check_scheme(scheme)
    s = scenario
    layout_ = layout(s)
    hover_power_w = s.blade_profile_power_w + s.induced_power_w
    if max_slots is None:
        max_slots = int(s.uav_energy_budget_j / (hover_power_w * s.slot_s))
    cruise_z = max((s.min_altitude_m, s.max_altitude_m), key=lambda z: abs(z - s.eve_altitude_m))
    waypoints = [np.array([*s.users_xy[k], cruise_z]) for k in _visit_order(s)]
    for k, point in zip(_visit_order(s), waypoints, strict=True):
        gap = float(distance_to_disk_m(point, s.eve_centre, s.eve_radius_m, s.eve_altitude_m))
        if gap < s.min_eve_distance_m:
            raise NoFeasiblePlanError(
                f"user {k + 1}: hovering above it at {cruise_z} m is {gap:.3g} m from the "
                f"eavesdropper's disk, closer than d_min = {s.min_eve_distance_m} m"
            )

    state = initial_state(s)
    positions = [state.position_m]
    powers, cpus = [], []
    max_step_m = s.max_speed_mps * s.slot_s
    cpu = np.full(s.num_users, s.max_user_cpu_hz)
    for k, target in zip(_visit_order(s), waypoints, strict=True):
        while state.remaining_bits[k] > 0.0 and len(powers) < max_slots:
            here = state.position_m
            offset = target - here
            distance = float(np.sqrt(offset @ offset))
            there = target if distance <= max_step_m else here + offset * (max_step_m / distance)
            power = _secure_transmitters(s, layout_, state, there, cpu, scheme)
            state = slot_transition(s, layout_, state, there, power, cpu, scheme=scheme).state
            positions.append(state.position_m)
            powers.append(power)
            cpus.append(cpu)
        if not (state.remaining_bits > 0.0).any() or len(powers) >= max_slots:
            break
    return Plan(np.array(positions), np.array(powers), np.array(cpus))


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


def _secure_transmitters(scenario, layout_, state, next_position, cpu, scheme) -> np.ndarray:
    """P_max for the largest greedily found set of users whose transmissions are all secure."""
    s = scenario
    active = state.remaining_bits > 0.0
    power = np.where(active, s.max_tx_power_w, 0.0)
    while power.any():
        flows = slot_flows(
            s, layout_, state.position_m, next_position, power, cpu, True, active, scheme=scheme
        )
        shortfall = flows.violations.secrecy
        if shortfall.any():
            power[int(np.argmax(shortfall))] = 0.0
        elif flows.violations.uav_cpu > 0.0:
            sending = np.flatnonzero(power)
            power[sending[int(np.argmin(flows.offloaded_bits[sending]))]] = 0.0
        else:
            break
    return power
