"""Geometry: distances between nodes, the eavesdropper's disk, and the UAV's motion.

Every function broadcasts over leading axes (slots, users, a batch of environments); positions
carry their coordinates in the last axis.
"""

from __future__ import annotations

import math

import numpy as np


def horizontal_distance_m(a_xy_m, b_xy_m):
    """Horizontal distance between ground-plane points.

    Parameters
    ----------
    a_xy_m, b_xy_m : array_like
        Points with [x, y] (or [x, y, z], the z being ignored) in the last axis. [m]

    Returns
    -------
    numpy.ndarray
        The distance, with the broadcast leading shape. [m]
    """
    a = np.asarray(a_xy_m, dtype=float)
    b = np.asarray(b_xy_m, dtype=float)
    return np.hypot(a[..., 0] - b[..., 0], a[..., 1] - b[..., 1])


def disk_distance_bounds_m(point_xy_m, centre_xy_m, radius_m):
    """Least and greatest horizontal distance from a point to the points of a disk.

    The triangle inequality of Section II-A gives ||w - c|| - r_E <= ||w - q_E|| <= ||w - c|| + r_E
    for every q_E in the disk. The paper squares ||w - c|| - r_E as it stands; for a point inside
    the disk that difference is negative and its square is no lower bound, so the lower bound is
    clipped at zero here (the conservative reading, MODEL.md).

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        Lower and upper bound of the horizontal distance. [m]
    """
    centre_distance = horizontal_distance_m(point_xy_m, centre_xy_m)
    return np.maximum(centre_distance - radius_m, 0.0), centre_distance + radius_m


def distance_to_disk_m(position_m, centre_xy_m, radius_m, disk_altitude_m):
    """3-D distance from a UAV position to the nearest point of the eavesdropper's disk.

    Collision avoidance (eq:1b) must hold wherever E is in its disk (MODEL.md rule 6), so the
    distance that matters is the one to the disk's nearest point at altitude z_E.

    Parameters
    ----------
    position_m : array_like
        UAV positions [x, y, z] in the last axis. [m]
    centre_xy_m : array_like
        Centre of the disk [x, y]. [m]
    radius_m : float
        Radius r_E of the disk. [m]
    disk_altitude_m : float
        Altitude z_E of the disk. [m]
    """
    position = np.asarray(position_m, dtype=float)
    outside = np.maximum(horizontal_distance_m(position, centre_xy_m) - radius_m, 0.0)
    return np.hypot(outside, position[..., 2] - disk_altitude_m)


def distance_to_disk_gradient(position_m, centre_xy_m, radius_m, disk_altitude_m):
    """Gradient of `distance_to_disk_m` with respect to the UAV position.

    The disk at altitude z_E is a convex set, so the distance to it is a convex function of the
    position; where it is positive its gradient is the unit vector from the disk's nearest point
    to the position. The first-order expansion d(q0) + g(q0) . (q - q0) is then a lower bound of
    d(q) for every q, which is what makes a linearised collision constraint conservative.

    Parameters
    ----------
    position_m : array_like
        UAV positions [x, y, z] in the last axis. [m]
    centre_xy_m : array_like
        Centre of the disk [x, y]. [m]
    radius_m : float
        Radius r_E of the disk. [m]
    disk_altitude_m : float
        Altitude z_E of the disk. [m]

    Returns
    -------
    numpy.ndarray
        The gradient, shape of `position_m`; zero on the disk itself (a subgradient). [1]
    """
    position = np.asarray(position_m, dtype=float)
    offset_xy = position[..., :2] - np.asarray(centre_xy_m, dtype=float)
    horizontal = np.hypot(offset_xy[..., 0], offset_xy[..., 1])
    outside = np.maximum(horizontal - radius_m, 0.0)
    vertical = position[..., 2] - disk_altitude_m
    distance = np.hypot(outside, vertical)
    # Safe denominators: where they are zero the numerators are zero too.
    per_distance = np.divide(1.0, distance, out=np.zeros_like(distance), where=distance > 0.0)
    radial = np.divide(outside, horizontal, out=np.zeros_like(horizontal), where=horizontal > 0.0)
    gradient = np.empty_like(position)
    gradient[..., :2] = offset_xy * (radial * per_distance)[..., None]
    gradient[..., 2] = vertical * per_distance
    return gradient


def spherical_step_m(position_m, speed_mps, polar_rad, azimuth_rad, slot_s):
    """Next UAV position from its speed and direction in spherical coordinates.

    eq. (x0)-(z0): the UAV covers v delta_t along the polar angle theta (from +z) and the
    azimuth phi (from +x).

    Returns
    -------
    numpy.ndarray
        q_S(n+1) with [x, y, z] in the last axis. [m]
    """
    position = np.asarray(position_m, dtype=float)
    step = np.asarray(speed_mps, dtype=float) * slot_s
    sin_polar = np.sin(polar_rad)
    displacement = np.stack(
        [
            step * sin_polar * np.cos(azimuth_rad),  # eq. (x0)
            step * sin_polar * np.sin(azimuth_rad),  # eq. (y0)
            step * np.cos(polar_rad),  # eq. (z0)
        ],
        axis=-1,
    )
    return position + displacement


def spherical_step_inverse(position_m, next_position_m, slot_s):
    """Speed, polar and azimuth angle of the straight step from `position_m` to
    `next_position_m` (3,): eq. (x0)-(z0) solved for (v, theta, phi). A step of length 0 has
    no direction: its angles are NaN. [m/s, rad in [0, pi], rad in [0, 2 pi)]"""
    step = np.asarray(next_position_m, dtype=float) - np.asarray(position_m, dtype=float)
    length = math.sqrt(float(step @ step))
    if length == 0.0:
        return 0.0, math.nan, math.nan
    polar = math.acos(max(-1.0, min(1.0, step[2] / length)))
    azimuth = math.atan2(step[1], step[0]) % (2.0 * math.pi)
    return length / slot_s, polar, azimuth


def speed_mps(position_m, next_position_m, slot_s):
    """Speed v(n) = ||q_S(n+1) - q_S(n)|| / delta_t of a straight flight over one slot. [m/s]"""
    d = np.asarray(next_position_m, dtype=float) - np.asarray(position_m, dtype=float)
    return np.sqrt(np.add.reduce(d * d, axis=-1)) * (1.0 / slot_s)
