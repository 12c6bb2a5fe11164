"""Ground-to-air channel: probabilistic LoS mean path loss and channel gain (Section II-A).

Every node on the ground (users, jammer) talks to an aerial node (the UAV S or the eavesdropper E);
a link is described by its horizontal distance and the aerial node's altitude.
"""

from __future__ import annotations

import math

import numpy as np

SPEED_OF_LIGHT_MPS = 299_792_458.0


def distance_m(horizontal_m, altitude_m):
    """3-D distance d_{k,u} = sqrt(z_u^2 + ||[x_u, y_u] - w_k||^2) of a ground-to-air link. [m]"""
    return np.sqrt(np.square(horizontal_m) + np.square(altitude_m))


def elevation_deg(horizontal_m, altitude_m):
    """Elevation angle (180/pi) arcsin(z_u / d_{k,u}) of a ground-to-air link. [deg]"""
    return np.degrees(np.arctan2(altitude_m, horizontal_m))


def los_probability(elevation_deg, env_a, env_b):
    """Probability of a line-of-sight link (Al-Hourani et al. 2014).

    eq. (1) (LoSNP). The paper writes the elevation as (pi/180) arcsin(z/d), which would be radians
    scaled once more; eta_a = 12.08 and eta_b = 0.11 are fitted to the elevation in degrees, so
    the angle is taken in degrees here (docs/model.md reading A).

    Parameters
    ----------
    elevation_deg : array_like
        Elevation angle of the link. [deg]
    env_a, env_b : float
        Environment constants eta_a [1] and eta_b [1/deg].
    """
    # a exp(-b (theta - a)) written as one exponential: exp(-b theta + (a b + ln a)), its
    # exponent capped where exp would overflow (large eta_a eta_b): P_LoS is below 1e-304
    # there either way, and the cap keeps it non-decreasing in theta.
    shift = env_a * env_b + math.log(env_a)
    return 1.0 / (1.0 + np.exp(np.minimum(elevation_deg * -env_b + shift, _LARGEST_EXPONENT)))


# Below log(float max) = 709.78, so exp never overflows.
_LARGEST_EXPONENT = 700.0


def free_space_path_loss_db(distance_m, carrier_hz):
    """Free-space path loss 20 log10(d) + 20 log10(4 pi f_c / c). [dB]"""
    constant_db = 20.0 * math.log10(4.0 * math.pi * carrier_hz / SPEED_OF_LIGHT_MPS)
    return np.log10(distance_m) * 20.0 + constant_db


def mean_path_loss_db(
    distance_m, elevation_deg, carrier_hz, los_excess_loss_db, nlos_excess_loss_db, env_a, env_b
):
    """Mean path loss of a probabilistic LoS link.

    eq. (2) (Avepthloss): L = P_LoS (L_FS + eta_LoS) + (1 - P_LoS) (L_FS + eta_NLoS).

    Parameters
    ----------
    distance_m : array_like
        3-D link distance. [m]
    elevation_deg : array_like
        Elevation angle. [deg]
    carrier_hz : float
        Carrier frequency f_c. [Hz]
    los_excess_loss_db, nlos_excess_loss_db : float
        Excess losses eta_LoS and eta_NLoS. [dB]
    env_a, env_b : float
        Environment constants of `los_probability`.

    Returns
    -------
    numpy.ndarray
        Mean path loss. [dB]
    """
    p_los = los_probability(elevation_deg, env_a, env_b)
    excess_db = p_los * (los_excess_loss_db - nlos_excess_loss_db) + nlos_excess_loss_db
    return free_space_path_loss_db(distance_m, carrier_hz) + excess_db


_LN10_OVER_10 = math.log(10.0) / 10.0


def channel_gain(path_loss_db):
    """Channel power gain h = 10^(-L/10) from a path loss in dB. eq. (3) (ChannelGain) [1]"""
    return np.exp(path_loss_db * -_LN10_OVER_10)


def ground_to_air_gain(horizontal_m, altitude_m, scenario):
    """Channel gain of a ground-to-air link with the scenario's channel constants.

    The composition eq. (1) (LoSNP) -> eq. (2) (Avepthloss) -> eq. (3) (ChannelGain). At a fixed
    altitude z >= 0 it falls strictly with the horizontal distance r, which is what lets the
    eavesdropper bounds of Section II-A use distance bounds as gain bounds: with d = sqrt(r^2 + z^2)
    and the elevation theta = (180/pi) arctan(z / r), falling in r,

        dL/dr = (20 / ln 10) r / d^2 + (eta_LoS - eta_NLoS) (dP_LoS/dtheta) (dtheta/dr),

    where the first term is positive for r > 0, dP_LoS/dtheta = eta_b P_LoS (1 - P_LoS) > 0
    (eta_a, eta_b > 0) and dtheta/dr <= 0 (zero at z = 0), so the second term is >= 0 exactly
    when eta_LoS <= eta_NLoS, which the scenario demands (`Scenario._check_channel`). No other
    constant enters the slope (f_c only shifts L).

    At distance zero (a ground node straight below an aerial node at altitude 0, which only the
    eavesdropper may be) the free-space loss is -inf and the gain +inf: the model's far-field
    law has no finite value there, and the unbounded gain makes every transmission it reaches
    insecure (`model.rates.eve_worst_case_sinr`). Callers that can meet it silence numpy's
    divide-by-zero warning.

    Parameters
    ----------
    horizontal_m : array_like
        Horizontal distance between the ground node and the aerial node. [m]
    altitude_m : array_like
        Altitude of the aerial node. [m]
    scenario : Scenario
        Supplies f_c, eta_LoS, eta_NLoS, eta_a, eta_b.

    Returns
    -------
    numpy.ndarray
        Channel power gain. [1]
    """
    loss_db = mean_path_loss_db(
        distance_m(horizontal_m, altitude_m),
        elevation_deg(horizontal_m, altitude_m),
        scenario.carrier_hz,
        scenario.los_excess_loss_db,
        scenario.nlos_excess_loss_db,
        scenario.los_env_a,
        scenario.los_env_b,
    )
    return channel_gain(loss_db)
