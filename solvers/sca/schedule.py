"""Which users transmit in which slot: the schedule, fixed within a solve, updated between.

Rule 2 of docs/model.md makes secrecy a condition on transmitting, so the power block keeps the set
of transmitting (user, slot) pairs fixed: a pair in it must be secure, a pair outside is silent.
The schedule changes between solves in two ways:

- it shrinks by itself when a user finishes earlier: the model idles it afterwards, and the
  next iterate's schedule is the model's set of transmitting pairs;
- it keeps its pairs when a trajectory step leaves some of them insecure: `restore_secrecy`
  raises each such power to the least secure one, where P_max allows;
- it grows here (`add_transmissions`), once per round: for each user, every slot where it is
  active but silent and the UAV serves gets the least power that makes it secure (the model's
  closed form, `model.rates.least_secure_power_w`), provided no other user of the slot loses
  rate (with NOMA: the user is decoded before every other transmitting one, or nobody else
  transmits; with TDMA always) and the UAV's CPU holds; the model then judges the whole plan,
  and the additions are kept only if it stays feasible and the merit falls.
"""

from __future__ import annotations

import numpy as np

from model.rates import least_secure_power_w as closed_form_least_power_w
from model.transition import gains_to_uav, slot_flows, slot_rates
from solvers.sca.context import make_iterate

__all__ = ["add_transmissions", "least_secure_power_w", "restore_secrecy"]

# The secrecy a power found here must reach, in margins above R_min^sec: well above the
# subproblems' own floor (one margin), so the pair starts strictly feasible for them.
FLOOR_MARGINS = 100.0

# Passes of `restore_secrecy`: with NOMA, raising one user's power can cost a stronger user at S
# some of its rate, so each pass repairs what the previous one broke.
RESTORE_PASSES = 3


def least_secure_power_w(context, positions_m, power_w, active, user, floor_bps):
    """The least power of `user` that makes its transmission secure in each slot, or NaN.

    With the other users' powers fixed, both SINRs of user k are linear in its own power (the
    SIC orders depend on the gains only), so the model's closed form
    `model.rates.least_secure_power_w` gives the least p with R^sec_k(p) >= `floor_bps`; it is
    read off the SINRs at 1 W. The safety layer (`solvers.safety`) uses the same closed form.

    Parameters
    ----------
    positions_m : numpy.ndarray
        (M, 3) q_S(n) of the slots. [m]
    power_w : numpy.ndarray
        (M, K) the others' powers (the user's own entry is ignored). [W]
    active : numpy.ndarray
        (M, K) who holds data.
    user : int
    floor_bps : float
        The secrecy rate to reach. [bit/s]

    Returns
    -------
    numpy.ndarray
        (M,) the least secure power, NaN where even P_max is not secure. [W]
    """
    s = context.scenario
    at_one_watt = np.array(power_w, dtype=float)
    at_one_watt[:, user] = 1.0
    at_one_watt *= active  # rule 1: an idle user sends nothing, so its own entry is 0 -> NaN
    gains = gains_to_uav(s, context.positions, positions_m)
    rates = slot_rates(s, context.positions, gains, at_one_watt, scheme=context.scheme)
    least = closed_form_least_power_w(
        rates.sinr_at_uav[:, user],
        rates.sinr_at_eve[:, user],
        at_one_watt[:, user],
        floor_bps,
        s.bandwidth_hz,
        context.time_share,
    )
    return np.where(least <= s.max_tx_power_w, least, np.nan)


def add_transmissions(context, iterate):
    """The iterate with silent active users made to transmit where that is secure (see above).

    Returns
    -------
    (Iterate, int)
        The new iterate (the old one if nothing was kept) and the number of pairs added.
    """
    s = context.scenario
    floor = s.min_secrecy_rate_bps * (1.0 + FLOOR_MARGINS * context.settings.relative_margin)
    current, added = iterate, 0
    for user in range(s.num_users):
        # Where the UAV serves: nothing sent after its mission ends is received.
        silent = current.active[:, user] & ~current.transmitting[:, user]
        candidates = np.flatnonzero(silent & current.plan.uav_serving)
        if candidates.size == 0:
            continue
        positions = current.plan.positions_m[candidates]
        power = current.effective_power_w[candidates]
        active = current.active[candidates]
        least = least_secure_power_w(context, positions, power, active, user, floor)
        trial = power.copy()
        trial[:, user] = np.where(np.isnan(least), 0.0, least)
        flows = slot_flows(
            s,
            context.positions,
            positions,
            current.plan.positions_m[candidates + 1],
            trial,
            current.plan.cpu_hz[candidates],
            True,
            active,
            scheme=context.scheme,
        )
        # Only where no one else loses rate: the others' data are what the last solve needed.
        before = current.flows.secrecy_rate_bps[candidates]
        others = np.arange(s.num_users) != user
        unharmed = (flows.secrecy_rate_bps[:, others] >= before[:, others]).all(axis=1)
        keep = ~np.isnan(least) & unharmed & (flows.violations.uav_cpu == 0.0)
        if not keep.any():
            continue
        new_power = current.plan.tx_power_w.copy()
        new_power[candidates[keep], user] = least[keep]
        candidate = make_iterate(context, current.plan.with_changes(tx_power_w=new_power))
        if candidate.feasible and candidate.merit < current.merit:
            current, added = candidate, added + int(keep.sum())
    return current, added


def restore_secrecy(context, iterate):
    """The iterate's plan with each insecure transmission's power raised to the least secure one.

    For every (user, slot) whose transmission the model finds below R_min^sec, the power becomes
    the least one that reaches it with the other powers fixed (`least_secure_power_w`), where
    P_max can; `RESTORE_PASSES` passes. The result is a plan for the model to judge.
    """
    s = context.scenario
    floor = s.min_secrecy_rate_bps * (1.0 + FLOOR_MARGINS * context.settings.relative_margin)
    plan, current = iterate.plan, iterate
    for _ in range(RESTORE_PASSES):
        insecure = current.flows.violations.secrecy > 0.0
        if not insecure.any():
            break
        power = plan.tx_power_w.copy()
        for user in np.flatnonzero(insecure.any(axis=0)):
            slots = np.flatnonzero(insecure[:, user])
            least = least_secure_power_w(
                context,
                plan.positions_m[slots],
                current.effective_power_w[slots],
                current.active[slots],
                user,
                floor,
            )
            reachable = ~np.isnan(least)
            power[slots[reachable], user] = least[reachable]
        plan = plan.with_changes(tx_power_w=power)
        current = make_iterate(context, plan)
    return plan
