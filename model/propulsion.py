"""Rotary-wing propulsion power of the UAV (Zeng, Xu, Zhang, IEEE TWC 2019; Section II-B)."""

from __future__ import annotations

import numpy as np


def blade_power_w(speed_mps, scenario):
    """Blade-profile term of P_v(v): P_0 (1 + 3 v^2 / U_tip^2). [W]"""
    v = speed_mps
    return scenario.blade_profile_power_w * (
        1.0 + (3.0 / scenario.rotor_tip_speed_mps**2) * (v * v)
    )


def induced_power_w(speed_mps, scenario):
    """Induced term of P_v(v): P_i (sqrt(1 + v^4 / (4 v_0^4)) - v^2 / (2 v_0^2))^(1/2). [W]"""
    v2 = speed_mps * speed_mps
    v0_2 = scenario.hover_induced_speed_mps**2
    x = (1.0 / (2.0 * v0_2)) * v2
    # sqrt(1 + x^2) - x written as 1 / (sqrt(1 + x^2) + x): the difference cancels to a
    # negative rounding error (NaN under the root) once v >> v_0, the quotient never does, and
    # hypot does not overflow where x^2 would.
    return scenario.induced_power_w * np.sqrt(1.0 / (np.hypot(1.0, x) + x))


def parasite_power_w(speed_mps, scenario):
    """Parasite term of P_v(v): (1/2) d_0 rho s A v^3. [W]"""
    s = scenario
    v = speed_mps
    coefficient = (
        0.5 * s.fuselage_drag_ratio * s.air_density_kgpm3 * s.rotor_solidity * s.rotor_disc_area_m2
    )
    return coefficient * ((v * v) * v)


def propulsion_power_w(speed_mps, scenario):
    """Propulsion power P_v(v) of the rotary-wing UAV flying straight at speed v.

    Eq. of E_S^fly (Section II-B), from Zeng et al. 2019, eq. (12): blade profile, induced and
    parasite power (`blade_power_w`, `induced_power_w`, `parasite_power_w`). P_v(0) = P_0 + P_i
    (hover); with Table I's constants its minimum is near 10.2 m/s.

    Parameters
    ----------
    speed_mps : array_like
        Speed v(n). [m/s]
    scenario : Scenario
        Supplies P_0, P_i, U_tip, v_0, d_0, rho, s, A.

    Returns
    -------
    numpy.ndarray
        Propulsion power. [W]
    """
    return (
        blade_power_w(speed_mps, scenario)
        + induced_power_w(speed_mps, scenario)
        + parasite_power_w(speed_mps, scenario)
    )


def economical_speed_mps(scenario, samples: int = 201) -> float:
    """The speed of least P_v(v) among `samples` evenly spaced speeds in [0, V_max]. [m/s]"""
    speeds = np.linspace(0.0, scenario.max_speed_mps, samples)
    return float(speeds[np.argmin(propulsion_power_w(speeds, scenario))])


def cheapest_propulsion_power_w(scenario, samples: int = 201) -> float:
    """P_v at `economical_speed_mps`: what the UAV spends per second at best, so the budget
    over it bounds how long any mission lasts. [W]"""
    return float(propulsion_power_w(economical_speed_mps(scenario, samples), scenario))


def flight_energy_j(propulsion_power_w_, slot_s):
    """Propulsion energy of one slot, E_S^fly(n) = P_v(n) delta_t. [J]"""
    return propulsion_power_w_ * slot_s
