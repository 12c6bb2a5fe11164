"""A feasible starting plan, and the early "no feasible plan" verdicts that name user and bound.

The optimiser starts from the best (lowest true cost) feasible plan of these heuristics:

- `fly_and_serve_plan` (solvers.baselines): visit the users one by one and hover above each;
- `shared_hover_plan` (solvers.baselines): hover where the users still holding data finish
  soonest together, all of them transmitting at once (in their own shares with TDMA, where
  nobody interferes), and move on as they finish. Fly-and-serve often runs out of UAV energy
  with TDMA on random layouts, as one user's 1/K share makes every hover long; a shared hover
  point serves all K shares at once;
- with NOMA (and `SCASettings.serial_start`), `serial_plan` (solvers.baselines) of the lower
  bound's completion order: one user at a time, nobody interfering with it. SCA/BCD from it
  ends cheaper than from the other two on every NOMA layout measured (the paper's and random
  layouts 1-8: 14.02 against 15.45 on the paper's) and in fewer rounds; with TDMA its plans
  overspend the UAV's energy on the layouts measured (every user waits for the UAV in turn),
  so it is not tried there (a multi-start solve, `SCASettings.starts`, tries it in both).

If neither is feasible, both again with ``loiter=True`` (back and forth at the economical speed
instead of hovering, a quarter less propulsion power) and as many slots as the budget lasts at
that speed: this rescues scenarios where hovering alone overspends the UAV's energy (many users,
a small budget).

Before either, `check_secrecy_reachable` rules out a user whose secrecy rate cannot reach
R_min^sec anywhere (and whose task local computing cannot finish while the UAV flies).

A caller's own plan (a learner's greedy plan, a plan file) replaces the heuristics:
`given_start` checks that it fits the scenario and is feasible, and refuses it otherwise, naming
the constraints it breaks and the data it leaves; the optimiser has no repair for an infeasible
start (its every step must keep the model's constraints).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from model.channel import ground_to_air_gain
from model.computing import local_bits
from model.evaluate import Evaluation, evaluate
from model.plan import Plan
from model.propulsion import cheapest_propulsion_power_w
from model.rates import eve_worst_case_sinr, rate_bps, secrecy_rate_bps, uav_sinr
from model.transition import time_share
from solvers.baselines import (
    InfeasiblePlanError,
    NoFeasiblePlanError,
    fly_and_serve_plan,
    serial_plan,
    shared_hover_plan,
    what_breaks,
)
from solvers.bound import lower_bound

__all__ = [
    "GIVEN_PLAN",
    "StartingPlan",
    "check_secrecy_reachable",
    "given_start",
    "serial_start",
    "starting_plan",
]


# The method name of a start the caller gives (`given_start`).
GIVEN_PLAN = "given plan"


class StartingPlan(NamedTuple):
    method: str  # "fly-and-serve" or "shared-hover", ", loitering" if it loiters; or GIVEN_PLAN
    plan: Plan
    evaluation: Evaluation


def check_secrecy_reachable(scenario, positions, scheme: str) -> None:
    """Raise NoFeasiblePlanError for a user that can never transmit securely nor finish locally.

    An upper bound of user k's secrecy rate anywhere: the UAV straight above it at Z_min (the
    largest gain the model's channel gives), nobody interfering at S, and every other user at
    P_max jamming the eavesdropper wherever the model lets it count (`eve_worst_case_sinr`).
    If that bound is below R_min^sec no plan can offload any of k's data; the plan is then
    infeasible unless k computes its task locally before the UAV, which serves throughout the
    mission, runs out of energy (at most the budget over the lowest propulsion power).
    """
    s = scenario
    noma = scheme == "noma"
    share = time_share(scheme, s.num_users)
    best_gain = ground_to_air_gain(0.0, s.min_altitude_m, s)
    all_on = np.full(s.num_users, s.max_tx_power_w)
    at_eve = rate_bps(
        eve_worst_case_sinr(positions.eve, all_on, s.jammer_power_w, s.noise_at_eve_w, noma=noma),
        s.bandwidth_hz,
        share,
    )
    alone = rate_bps(
        uav_sinr(best_gain, s.max_tx_power_w, s.noise_at_uav_w, noma=False), s.bandwidth_hz, share
    )
    best_secrecy = secrecy_rate_bps(alone, at_eve)
    endurance_s = s.uav_energy_budget_j / cheapest_propulsion_power_w(s)
    local_s = (
        s.slot_s * s.task_bits / local_bits(s.max_user_cpu_hz, s.slot_s, s.user_cycles_per_bit)
    )
    unreachable = np.flatnonzero(best_secrecy < s.min_secrecy_rate_bps)
    if local_s <= endurance_s or unreachable.size == 0:
        return
    user = int(unreachable[0])
    others = ", ".join(str(u + 1) for u in unreachable[1:])
    why = (
        "the eavesdropper can sit on it (its disk at z_E = 0 covers the user): the worst-case "
        "rate at the eavesdropper is unbounded"
        if np.isposinf(at_eve[user])
        else "with the UAV straight above it at Z_min and every other user jamming the eavesdropper"
    )
    raise NoFeasiblePlanError(
        f"user {user + 1}: its secrecy rate cannot reach R_min^sec = "
        f"{s.min_secrecy_rate_bps:.4g} bit/s anywhere (at most {best_secrecy[user]:.4g} bit/s, "
        f"{why}), so the secrecy constraint (ratesec) forbids every transmission; and "
        f"computing its {s.task_bits:.4g} bit locally takes {local_s:.4g} s, longer than the "
        f"UAV's energy lasts ({endurance_s:.4g} s at best): no plan with the UAV serving "
        f"throughout finishes its task (scheme {scheme})"
        + (f"; the same holds for user(s) {others}" if others else "")
    )


def starting_plan(context, serial_order=None) -> StartingPlan:
    """The cheapest feasible plan of the heuristics (module docstring), hovering or, if none is
    feasible so, loitering; NoFeasiblePlanError if none is. `serial_order`: the bound's
    completion order where the caller already has it (None: the serial start computes it)."""
    s, scheme = context.scenario, context.scheme
    check_secrecy_reachable(s, context.positions, scheme)
    candidates = []
    # Loitering saves a quarter of the propulsion energy but moves the UAV: only where hovering
    # breaks the budget, so starts that are feasible hovering stay as they are.
    longest = int(s.uav_energy_budget_j / (cheapest_propulsion_power_w(s) * s.slot_s))
    for loiter in (False, True):
        for method, make in (
            ("shared-hover", shared_hover_plan),
            ("fly-and-serve", fly_and_serve_plan),
        ):
            name = f"{method}, loitering" if loiter else method
            try:
                plan = make(s, scheme, longest if loiter else None, loiter=loiter)
            except InfeasiblePlanError as error:  # kept: the message names the best of these
                candidates.append(StartingPlan(name, error.plan, error.evaluation))
                continue
            except NoFeasiblePlanError:
                continue
            candidates.append(StartingPlan(name, plan, evaluate(s, plan, scheme)))
        if not loiter and scheme == "noma" and context.settings.serial_start:
            serial = serial_start(s, scheme, serial_order)
            if serial is not None:
                candidates.append(serial)
        feasible = [c for c in candidates if c.evaluation.feasible]
        if feasible:
            return min(feasible, key=lambda c: c.evaluation.cost)
    if not candidates:
        raise NoFeasiblePlanError(
            f"no starting plan: every hover point is closer than d_min = {s.min_eve_distance_m} m "
            "to the eavesdropper's disk"
        )
    raise NoFeasiblePlanError(_why_infeasible(s, min(candidates, key=_shortfall)))


def serial_start(scenario, scheme: str, order=None) -> StartingPlan | None:
    """`serial_plan` of `order` (by default the lower bound's completion order) as a start,
    named by its order; None where it is infeasible."""
    if order is None:
        order = lower_bound(scenario, scheme).order
    if not order:  # the relaxed bound (large K) ranks no order
        return None
    try:
        plan = serial_plan(scenario, order, scheme)
    except InfeasiblePlanError:
        return None
    return StartingPlan(f"serial {tuple(order)}", plan, evaluate(scenario, plan, scheme))


def _shortfall(candidate: StartingPlan) -> tuple[float, int]:
    e = candidate.evaluation
    return e.unfinished_bits, e.violation_slots


def given_start(context, plan: Plan) -> StartingPlan:
    """The caller's plan as the start, judged by the model; refused unless it is feasible.

    Raises
    ------
    PlanError
        If the plan does not fit the scenario (its K or its q_S(0)).
    NoFeasiblePlanError
        If the model finds it infeasible; the message names each broken constraint with its
        slot count and each user left with data.
    """
    s = context.scenario
    plan.check_fits(s)
    evaluation = evaluate(s, plan, context.scheme)
    if not evaluation.feasible:
        raise NoFeasiblePlanError(
            f"the start plan is infeasible ({evaluation.num_slots} slots, scheme "
            f"{context.scheme}): it {what_breaks(s, evaluation)}; SCA/BCD needs a feasible "
            "start (every constraint kept, every task finished)"
        )
    return StartingPlan(GIVEN_PLAN, plan, evaluation)


def _why_infeasible(scenario, candidate: StartingPlan) -> str:
    e = candidate.evaluation
    return (
        f"no feasible starting plan: the best heuristic ({candidate.method}, {e.num_slots} "
        f"slots) {what_breaks(scenario, e)}"
    )
