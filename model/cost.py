"""The users' weighted energy and delay cost (Section II-B, eq. (25) (AverCost)).

The one place the weights w_1, w_2 and unit costs c_E, c_T are combined: the solvers price energy
and delay with `energy_price` and `delay_price` (divided by K, they are U_c's) instead of
writing the products again.
"""

from __future__ import annotations


def energy_price(scenario) -> float:
    """w_1 c_E: what one joule of the users' energy adds to K U_c. eq. (25) (AverCost) [1/J]"""
    return scenario.energy_weight * scenario.energy_unit_cost


def delay_price(scenario) -> float:
    """w_2 c_T: what one second of one user's delay adds to K U_c. eq. (25) (AverCost) [1/s]"""
    return scenario.delay_weight * scenario.delay_unit_cost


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
    weighted = energy_price(scenario) * energy_j + delay_price(scenario) * delay_s
    return weighted / scenario.num_users
