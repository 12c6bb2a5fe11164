"""Rotary-wing propulsion power of the UAV (Zeng, Xu, Zhang, IEEE TWC 2019; Section II-B)."""

from __future__ import annotations

import numpy as np


def propulsion_power_w(speed_mps, scenario):
    """Propulsion power P_v(v) of the rotary-wing UAV flying straight at speed v.

    Eq. of E_S^fly (Section II-B), from Zeng et al. 2019, eq. (12): blade profile, induced and
    parasite power. P_v(0) = P_0 + P_i (hover); with Table I's constants its minimum is near
    10.2 m/s.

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
    s = scenario
    v = speed_mps
    v2 = v * v
    v0_2 = s.hover_induced_speed_mps**2
    blade = s.blade_profile_power_w * (1.0 + (3.0 / s.rotor_tip_speed_mps**2) * v2)
    induced = s.induced_power_w * np.sqrt(
        np.sqrt(1.0 + (1.0 / (4.0 * v0_2 * v0_2)) * (v2 * v2)) - (1.0 / (2.0 * v0_2)) * v2
    )
    parasite_coefficient = (
        0.5 * s.fuselage_drag_ratio * s.air_density_kgpm3 * s.rotor_solidity * s.rotor_disc_area_m2
    )
    return blade + induced + parasite_coefficient * (v2 * v)


def flight_energy_j(propulsion_power_w_, slot_s):
    """Propulsion energy of one slot, E_S^fly(n) = P_v(n) delta_t. [J]"""
    return propulsion_power_w_ * slot_s
