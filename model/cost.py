"""The users' weighted energy and delay cost (Section II-B, eq. (25) (AverCost))."""

from __future__ import annotations


def average_cost(energy_j, delay_s, scenario):
    """Average computation cost U_c = (w_1 c_E E_c + w_2 c_T T_c) / K. eq. (25) (AverCost)

    Linear in both terms, so the cost of a slot (its energy and its slots of delay) summed over
    the slots is the mission's cost; the environment's per-slot U_c(n) is this function too.

    Parameters
    ----------
    energy_j : array_like
        Users' energy E_c (local computing plus transmission), summed over users. [J]
    delay_s : array_like
        Users' delay T_c, summed over users. [s]
    scenario : Scenario
        Supplies w_1, c_E, c_T and K.
    """
    weighted = (
        scenario.energy_weight * scenario.energy_unit_cost * energy_j
        + scenario.delay_weight * scenario.delay_unit_cost * delay_s
    )
    return weighted / scenario.num_users
