"""Rates at the UAV and at the eavesdropper, NOMA and TDMA, and the worst-case secrecy rate.

Users transmit to the UAV S; the aerial eavesdropper E overhears them from an unknown position in
its disk, jammed by the ground jammer J, whose noise S removes (Section II-A, footnote of step (a)).
Arrays broadcast over leading axes; the users are the last axis.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from model.channel import ground_to_air_gain
from model.geometry import horizontal_distance_m


def sic_decoded_after(gain):
    """Which users a receiver decodes after user k under SIC in descending order of gain.

    eq. (5) (lamdakl): lambda_{k,l} = 1 where L_{k,S} < L_{l,S}, i.e. U_l is weaker than U_k and is
    still undecoded (interference) when U_k is decoded. Equal gains are ordered by index (the
    lower index first) so that lambda_{k,l} + lambda_{l,k} = 1 holds for every pair.

    Parameters
    ----------
    gain : array_like
        Channel gains with the users in the last axis, shape (..., K). [1]

    Returns
    -------
    numpy.ndarray
        Boolean mask of shape (..., K, K): entry [k, l] is lambda_{k,l}.
    """
    g = np.asarray(gain, dtype=float)
    g_k = g[..., :, None]
    g_l = g[..., None, :]
    return (g_l < g_k) | ((g_l == g_k) & _later_index(g.shape[-1]))


@functools.cache
def _later_index(num_users: int) -> np.ndarray:
    """[k, l] is True where l > k: the tie-break of `sic_decoded_after`."""
    return np.arange(num_users)[None, :] > np.arange(num_users)[:, None]


def uav_sinr(gain_to_uav, tx_power_w, noise_w, *, noma: bool = True, decoded_after=None):
    """SINR of each user's signal at the UAV.

    NOMA: eq. (4) (SNRkS) after step (a), the jammer's noise removed and U_k interfered only by the
    users decoded after it (`sic_decoded_after`). TDMA: each user has its own share of the slot,
    so no interference, the first term of eq. (41) (tdmasc).

    Parameters
    ----------
    gain_to_uav : array_like
        Gains h_{k,S}, shape (..., K). [1]
    tx_power_w : array_like
        Transmit powers p_k, shape (..., K); zero for a silent user. [W]
    noise_w : float
        Noise power sigma_S^2. [W]
    decoded_after : numpy.ndarray, optional
        `sic_decoded_after(gain_to_uav)`, where the caller has it already (it depends on the
        gains only).
    """
    received = gain_to_uav * tx_power_w
    if not noma:
        return received / noise_w
    weaker = sic_decoded_after(gain_to_uav) if decoded_after is None else decoded_after
    interference = np.add.reduce(weaker * received[..., None, :], axis=-1)
    return received / (interference + noise_w)


def rate_bps(sinr, bandwidth_hz, time_share=1.0):
    """Achievable rate B s log2(1 + SINR) over a share s of the slot (1/K for TDMA). [bit/s]

    Computed as log1p(SINR) / ln 2, which keeps its accuracy at small SINR.
    """
    return np.log1p(sinr) * (bandwidth_hz * time_share / math.log(2.0))


class EveChannels(NamedTuple):
    """Worst-case channels of the eavesdropper over its disk; independent of the UAV and powers.

    Attributes
    ----------
    user_gain_ub : (..., K) upper bound of h_{k,E}, from d_{k,E}^lb; +inf for a user E can sit
        on (z_E = 0 and the user in the disk, d_{k,E}^lb = 0). [1]
    user_gain_lb : (..., K) lower bound of h_{z,E}, from d_{z,E}^ub (+inf only for a user at the
        centre of a disk of radius 0 at z_E = 0, which is never weaker than anyone). [1]
    jammer_gain_lb : (...,) lower bound of h_{J,E}, from d_{J,E}^ub. [1]
    weaker_everywhere : (..., K, K) entry [k, z] is True where U_z is weaker than U_k at E for
        every position of E in the disk.
    """

    user_gain_ub: np.ndarray
    user_gain_lb: np.ndarray
    jammer_gain_lb: np.ndarray
    weaker_everywhere: np.ndarray


# How much farther than U_k (relative, in squared 3-D distance) U_z must be from every point of
# the disk to count as weaker there: the computed gains are only monotone to their rounding (a
# few ulps of the exponent of 10^(-L/10), about 1e-13 relative at |L| ~ 1e3 dB), and a pair
# that ties at E in floating point is ordered by index, not by distance (see
# `weaker_everywhere_in_disk`). 1e-11 is a hundred times that rounding, and a pair that close
# to a tie interferes with nobody in the bound, which only raises it.
GAIN_ORDER_RTOL = 1e-11


def weaker_everywhere_in_disk(users_xy_m, centre_xy_m, radius_m, altitude_m=0.0):
    """Pairs (k, z) where U_z is farther from E than U_k wherever E lies in its disk.

    E flies at one altitude and the ground-to-air gain falls strictly with horizontal distance
    (`model.channel.ground_to_air_gain`, given the scenario's eta_LoS <= eta_NLoS), so "weaker
    at E" means "farther from E". The points nearer to w_k than to w_z form the half-plane
    (q - (w_k + w_z)/2) . (w_k - w_z) > 0; the whole disk lies in it when the centre's signed
    distance to the bisector exceeds r_E. The paper's set K_k depends on E's unknown position;
    counting U_z as interference for U_k only where it is weaker at every position keeps
    R^ub_{k,E} an upper bound with E's SIC order included (docs/model.md reading C).

    Over the disk the least of d_{z,E}^2 - d_{k,E}^2 (3-D, the altitude cancels) is twice the
    clearance (signed distance - r_E) |w_k - w_z|; a pair counts only where it exceeds
    `GAIN_ORDER_RTOL` times the largest d^2 of the two over the disk, so that the computed
    gains, not only the true ones, order them (two users whose distances round to one value
    tie at E, which then decodes by index).

    Parameters
    ----------
    users_xy_m : array_like
        (..., K, 2) user positions. [m]
    centre_xy_m : array_like
        (2,) centre of the disk. [m]
    radius_m : float
        Disk radius r_E. [m]
    altitude_m : float
        Altitude z_E of the disk, for the 3-D distances of the margin. [m]

    Returns
    -------
    numpy.ndarray
        (..., K, K) boolean mask, False on the diagonal.
    """
    users = np.asarray(users_xy_m, dtype=float)
    w_k = users[..., :, None, :]
    w_z = users[..., None, :, :]
    direction = w_k - w_z
    midpoint = 0.5 * (w_k + w_z)
    signed = np.sum((np.asarray(centre_xy_m) - midpoint) * direction, axis=-1)
    separation = np.sqrt(np.sum(direction * direction, axis=-1))
    reach = np.sqrt(np.sum(np.square(users - np.asarray(centre_xy_m)), axis=-1)) + radius_m
    farthest = np.square(np.maximum(reach[..., :, None], reach[..., None, :])) + altitude_m**2
    clearance = signed - radius_m * separation
    return (separation > 0.0) & (2.0 * clearance > GAIN_ORDER_RTOL * farthest)


def eve_channels(scenario, users_xy_m=None) -> EveChannels:
    """The eavesdropper's worst-case channels (Section II-A distance bounds).

    h_{k,E}^ub, h_{J,E}^lb and h_{z,E}^lb are the gains at d_{k,E}^lb, d_{J,E}^ub and d_{z,E}^ub;
    the lower horizontal bound is clipped at zero (see `disk_distance_bounds_m`). These are the
    extrema of the gains over the disk because the gain falls with the horizontal distance at
    E's fixed altitude (`model.channel.ground_to_air_gain`). At z_E = 0 a user in the disk is
    at distance zero from one of E's positions: its h^ub is +inf (the model's path loss has no
    finite value there), so it is never secure. The scenario refuses the one case in which
    h_{J,E}^lb would be infinite (a disk that is a single point on the jammer at z_E = 0).

    Parameters
    ----------
    scenario : Scenario
        Jammer, disk and channel constants.
    users_xy_m : array_like, optional
        (..., K, 2) user positions; the scenario's layout by default.
    """
    users = scenario.users_xy if users_xy_m is None else np.asarray(users_xy_m, dtype=float)
    disk = scenario.eve_disk
    z_e = disk.altitude_m
    user_lb, user_ub = disk.horizontal_bounds_m(users)
    _, jammer_ub = disk.horizontal_bounds_m(scenario.jammer_xy)
    # log10(0) = -inf at a distance of zero (or an overflow next to it) is meant: the unbounded
    # gain of the docstring.
    with np.errstate(divide="ignore", over="ignore"):
        user_gain_ub = ground_to_air_gain(user_lb, z_e, scenario)
        user_gain_lb = ground_to_air_gain(user_ub, z_e, scenario)
    return EveChannels(
        user_gain_ub=user_gain_ub,
        user_gain_lb=user_gain_lb,
        jammer_gain_lb=np.broadcast_to(
            ground_to_air_gain(jammer_ub, z_e, scenario), users.shape[:-2]
        ).copy(),
        weaker_everywhere=weaker_everywhere_in_disk(users, disk.centre_xy_m, disk.radius_m, z_e),
    )


def eve_worst_case_sinr(eve: EveChannels, tx_power_w, jammer_power_w, noise_w, *, noma=True):
    """Upper bound gamma^ub_{k,E} of the eavesdropper's SINR for each user.

    Eq. of R^ub_{k,E} (Section II-A): signal at h^ub_{k,E}, jamming at h^lb_{J,E}, and, with NOMA,
    interference only from users weaker than U_k at E wherever E is, at h^lb_{z,E}
    (`weaker_everywhere_in_disk`). With TDMA there is no interference, the second term of
    eq. (41) (tdmasc). A user with an unbounded gain (`EveChannels`) has an unbounded SINR when it
    sends and 0 when it is silent.

    Parameters
    ----------
    eve : EveChannels
        The worst-case channels.
    tx_power_w : array_like
        (..., K) transmit powers; zero for a silent user. [W]
    jammer_power_w : float
        Jammer power P_J. [W]
    noise_w : float
        Noise power sigma_E^2. [W]
    """
    # A silent user adds nothing, however strong its channel: inf * 0 would be NaN where E can
    # sit on the user; np.where keeps the finite products bit for bit.
    silent = np.asarray(tx_power_w) == 0.0
    signal = np.where(silent, 0.0, eve.user_gain_ub) * tx_power_w
    floor = eve.jammer_gain_lb * jammer_power_w + noise_w
    if not noma:
        return signal / floor[..., None]
    weak_received = np.where(silent, 0.0, eve.user_gain_lb) * tx_power_w
    # A select and a sum, not matmul: BLAS may order the sum differently for different batch
    # shapes, and `evaluate` must reproduce an environment's slots to the bit. A select, not a
    # product with the mask, for the same inf * 0.
    interference = np.add.reduce(
        np.where(eve.weaker_everywhere, weak_received[..., None, :], 0.0), axis=-1
    )
    return signal / (floor[..., None] + interference)


def eve_actual_sinr(scenario, eve_xy_m, tx_power_w, users_xy_m=None, *, noma=True):
    """The eavesdropper's SINR for each user at a given position of E (to check the bound).

    The SINR gamma_{k,E} of Section II-A: E decodes by SIC in descending order of its own gains
    (the set K_k), suffers the jammer's noise, and the users weaker than U_k interfere (NOMA).
    At z_E = 0 E may sit on a node: a user there has an unbounded SINR (whatever else is
    infinite, the conservative reading), and the jammer there leaves every other user at 0.

    Parameters
    ----------
    scenario : Scenario
    eve_xy_m : array_like
        (..., 2) horizontal position of E; its altitude is the scenario's z_E. [m]
    tx_power_w : array_like
        (..., K) transmit powers. [W]
    users_xy_m : array_like, optional
        (..., K, 2) user positions; the scenario's layout by default.
    """
    users = scenario.users_xy if users_xy_m is None else np.asarray(users_xy_m, dtype=float)
    eve_xy = np.asarray(eve_xy_m, dtype=float)
    z_e = scenario.eve_altitude_m
    power = np.asarray(tx_power_w, dtype=float)
    # Distances of zero (z_E = 0) give infinite gains; inf * 0 and inf / inf are settled below.
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        gain = ground_to_air_gain(horizontal_distance_m(users, eve_xy[..., None, :]), z_e, scenario)
        jammer_gain = ground_to_air_gain(
            horizontal_distance_m(scenario.jammer_xy, eve_xy), z_e, scenario
        )
        received = np.where(power == 0.0, 0.0, gain) * power
        jamming = jammer_gain * scenario.jammer_power_w if scenario.jammer_power_w else 0.0
        floor = np.asarray(jamming + scenario.noise_at_eve_w)[..., None]
        if noma:
            weaker = sic_decoded_after(gain)
            floor = floor + np.add.reduce(np.where(weaker, received[..., None, :], 0.0), axis=-1)
        return np.where(np.isposinf(received), np.inf, received / floor)


def secrecy_rate_bps(rate_at_uav_bps, rate_at_eve_bps):
    """Worst-case secrecy rate R^sec_k = [R_{k,S} - R^ub_{k,E}]^+. eq. (12) [bit/s]

    An unbounded R^ub_{k,E} (E can sit on the user) leaves no secrecy: 0 even where the rate at
    S has overflowed to inf too (np.fmax takes inf - inf = NaN as 0).
    """
    return np.fmax(rate_at_uav_bps - rate_at_eve_bps, 0.0)


def least_secure_power_w(
    sinr_at_uav, sinr_at_eve, tx_power_w, min_secrecy_rate_bps, bandwidth_hz, time_share=1.0
):
    """The least power that makes each user's secrecy rate reach R_min^sec, the others fixed.

    eq. (13) (ratesec) solved for p_k. The SIC orders at S and at E depend on the gains only, so
    with every other user's power fixed both SINRs are linear in the user's own power: a p and b p,
    with a = gamma_{k,S} / p_k and b = gamma^ub_{k,E} / p_k read off the SINRs at the current
    power. Then R^sec_k(p) = B s log2((1 + a p) / (1 + b p)) >= R_min^sec exactly when
    p (a - c b) >= c - 1, c = 2^(R_min^sec / (B s)): the least power is (c - 1) / (a - c b)
    where a > c b, and no power is secure otherwise (inf). With R_min^sec = 0 (c = 1) every power
    is secure, the rate being clipped at 0: the least is 0. Where the eavesdropper's SINR is
    unbounded (b = inf: E can sit on the user) or c overflows (R_min^sec over about 1000 B s),
    no power is secure for R_min^sec > 0: inf.

    Parameters
    ----------
    sinr_at_uav, sinr_at_eve : array_like
        (..., K) the SINRs at the current powers (`uav_sinr`, `eve_worst_case_sinr`). [1]
    tx_power_w : array_like
        (..., K) the current powers; where zero the result is NaN (a silent user's SINRs say
        nothing about its channel). [W]
    min_secrecy_rate_bps : float
        R_min^sec. [bit/s]
    bandwidth_hz, time_share : float
        B and the share s of the slot the user transmits in.

    Returns
    -------
    numpy.ndarray
        (..., K) the least secure power, inf where none is, NaN where the user is silent. [W]
    """
    power = np.asarray(tx_power_w, dtype=float)
    sending = power > 0.0
    safe_power = np.where(sending, power, 1.0)
    per_w_at_uav = np.asarray(sinr_at_uav) / safe_power
    per_w_at_eve = np.asarray(sinr_at_eve) / safe_power
    try:
        ratio = math.exp(min_secrecy_rate_bps * math.log(2.0) / (bandwidth_hz * time_share))
    except OverflowError:  # 2^(R/(B s)) beyond any float: no finite SINR reaches it
        ratio = math.inf
    # inf - inf (both SINRs unbounded) is NaN, which fails margin > 0: no secure power.
    with np.errstate(invalid="ignore"):
        margin = per_w_at_uav - ratio * per_w_at_eve
    least = np.divide(ratio - 1.0, margin, out=np.full(margin.shape, np.inf), where=margin > 0.0)
    least = np.where(ratio > 1.0, least, 0.0)
    return np.where(sending, least, np.nan)
