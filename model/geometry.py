"""Geometry: distances between nodes, the eavesdropper's disk, and the UAV's motion.

Every function broadcasts over leading axes (slots, users, a batch of environments); positions
carry their coordinates in the last axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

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
    clipped at zero here (docs/model.md reading B).

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        Lower and upper bound of the horizontal distance. [m]
    """
    centre_distance = horizontal_distance_m(point_xy_m, centre_xy_m)
    return np.maximum(centre_distance - radius_m, 0.0), centre_distance + radius_m


def distance_to_disk_m(position_m, centre_xy_m, radius_m, disk_altitude_m):
    """3-D distance from a UAV position to the nearest point of the eavesdropper's disk.

    Collision avoidance (eq. (26b), eq:1b) must hold wherever E is in its disk (docs/model.md
    rule 6), so the distance that matters is the one to the disk's nearest point at altitude z_E.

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


# `segment_closest_point_m` stops where its certificate bounds the distance's excess over the
# least one by this fraction of the distance plus the segment's length (a few ulps of the
# coordinates' scale, so the nearest point is exact to rounding; reached in a few steps), or
# after `SEGMENT_SEARCH_STEPS` steps.
SEGMENT_SEARCH_RTOL = 1e-14
SEGMENT_SEARCH_STEPS = 64


class _AlongSegment(NamedTuple):
    """The distance to the disk at q(t) = start + t step, and the first two derivatives in t of
    half its square, psi(t) = d(q(t))^2 / 2 (convex, continuously differentiable)."""

    distance_m: np.ndarray
    slope: np.ndarray  # psi'(t) = d d'(t) [m^2]
    curvature: np.ndarray  # psi''(t) >= 0 [m^2]


def _along_segment(t, start, step, centre_xy, radius_m, disk_altitude_m) -> _AlongSegment:
    """`_AlongSegment` at parameters t (M,) of segments start (M, 3) + t step (M, 3).

    With w the horizontal offset from the centre, rho = |w|, h = max(rho - r_E, 0) and
    v = z - z_E: psi = (h^2 + v^2) / 2, psi' = h rho' + v u_z and, where h > 0,
    psi'' = (r_E rho'^2 + h |u_xy|^2) / rho + u_z^2 (u_z^2 alone where h = 0), from
    rho' = w . u_xy / rho and rho'' = (|u_xy|^2 - rho'^2) / rho.
    """
    wx = start[:, 0] - centre_xy[0] + t * step[:, 0]
    wy = start[:, 1] - centre_xy[1] + t * step[:, 1]
    vertical = start[:, 2] - disk_altitude_m + t * step[:, 2]
    rho = np.hypot(wx, wy)
    outside = np.maximum(rho - radius_m, 0.0)
    beyond = outside > 0.0  # rho > r_E >= 0 there, so rho is a safe denominator
    per_rho = np.divide(1.0, rho, out=np.zeros_like(rho), where=beyond)
    rho_slope = (wx * step[:, 0] + wy * step[:, 1]) * per_rho
    uz = step[:, 2]
    return _AlongSegment(
        np.hypot(outside, vertical),
        outside * rho_slope + vertical * uz,
        (radius_m * rho_slope**2 + outside * (step[:, 0] ** 2 + step[:, 1] ** 2)) * per_rho
        + uz * uz,
    )


def segment_closest_point_m(start_m, end_m, centre_xy_m, radius_m, disk_altitude_m):
    """The point of the straight segment from `start_m` to `end_m` nearest the eavesdropper's
    disk (one of them where several are equally near).

    Along q(t) = start + t (end - start), t in [0, 1], the distance d to the disk is convex (the
    disk is a convex set), and so is psi = d^2 / 2, whose slope psi' = d d' never decreases in t.
    An end is nearest where psi' does not change sign on [0, 1]; otherwise the root of psi' is
    found by Newton's method on it, kept inside the bracket [low, high] where psi' changes sign
    (a step leaving the bracket bisects it instead). Convexity certifies the point:
    d(q(t)) - min d <= |d'(t)| (high - low), and the search stops once that is at most
    `SEGMENT_SEARCH_RTOL` of d + |end - start|, within a few steps in practice.

    Parameters
    ----------
    start_m, end_m : array_like
        The ends [x, y, z] in the last axis; leading axes broadcast. [m]
    centre_xy_m : array_like
        Centre of the disk [x, y]. [m]
    radius_m : float
        Radius r_E of the disk. [m]
    disk_altitude_m : float
        Altitude z_E of the disk. [m]

    Returns
    -------
    numpy.ndarray
        The nearest point [x, y, z], the broadcast shape; `start_m` or `end_m` itself (bit for
        bit) where an end is nearest, so a segment of length 0 gives its start. [m]
    """
    start, end = np.broadcast_arrays(
        np.asarray(start_m, dtype=float), np.asarray(end_m, dtype=float)
    )
    shape = start.shape
    start, end = start.reshape(-1, 3), end.reshape(-1, 3)
    step = end - start
    disk = (np.asarray(centre_xy_m, dtype=float), radius_m, disk_altitude_m)
    ends = _along_segment(
        np.repeat([0.0, 1.0], start.shape[0]), np.vstack([start, start]), np.vstack([step, step]),
        *disk,
    )  # fmt: skip
    slope_start, slope_end = np.split(ends.slope, 2)
    # The distance rises from the start (or is flat): the start is nearest; falls to the end: the
    # end. Of the two (a constant distance) the start, so a zero-length segment gives it.
    at_start = slope_start >= 0.0
    nearest = np.where(at_start[:, None], start, end)
    inner = np.flatnonzero(~at_start & (slope_end > 0.0))
    if inner.size:
        start_in, step_in = start[inner], step[inner]
        length = np.sqrt(np.add.reduce(step_in * step_in, axis=-1))
        low, high = np.zeros(inner.size), np.ones(inner.size)
        t = np.zeros(inner.size)
        done = np.zeros(inner.size, dtype=bool)
        here = _AlongSegment(ends.distance_m[inner], slope_start[inner], ends.curvature[inner])
        with np.errstate(divide="ignore", invalid="ignore"):
            for _ in range(SEGMENT_SEARCH_STEPS):
                newton = t - here.slope / here.curvature
                inside = (newton >= low) & (newton <= high)  # False for NaN
                # A certified point stays where it is while the others go on.
                t = np.where(done, t, np.where(inside, newton, 0.5 * (low + high)))
                here = _along_segment(t, start_in, step_in, *disk)
                low = np.where(here.slope <= 0.0, t, low)
                high = np.where(here.slope >= 0.0, t, high)
                # |d'| (high - low) with d' = psi' / d, against the tolerance, times d.
                done = np.abs(here.slope) * (high - low) <= SEGMENT_SEARCH_RTOL * (
                    here.distance_m * (here.distance_m + length)
                )
                if done.all():
                    break
        nearest[inner] = start_in + t[:, None] * step_in
    return nearest.reshape(shape)


def segment_distance_to_disk_m(
    start_m, end_m, centre_xy_m, radius_m, disk_altitude_m, *, exact_below_m=math.inf
):
    """Least 3-D distance from the straight segment `start_m` -> `end_m` to the eavesdropper's
    disk.

    Collision avoidance (eq. (26b), eq:1b) holds along the UAV's whole flight in a slot, not only
    at its ends (docs/model.md rule 6): this is `distance_to_disk_m` at the
    segment's nearest point (`segment_closest_point_m`), exact at the ends, so a segment of length
    0 gives `distance_to_disk_m` of its start.

    A check against a threshold needs the exact distance only below it: the distance is
    1-Lipschitz, so a segment of length l is at least (d(start) + d(end) - l) / 2 from the disk,
    and where that bound reaches `exact_below_m` it is returned without a search.

    Parameters
    ----------
    start_m, end_m, centre_xy_m, radius_m, disk_altitude_m
        As `segment_closest_point_m`.
    exact_below_m : float
        Exact wherever the distance is below this; elsewhere a lower bound of at least it. [m]

    Returns
    -------
    numpy.ndarray
        The distance, with the broadcast leading shape. [m]
    """
    disk = (centre_xy_m, radius_m, disk_altitude_m)
    start, end = np.broadcast_arrays(
        np.asarray(start_m, dtype=float), np.asarray(end_m, dtype=float)
    )
    if exact_below_m < math.inf:
        step = end - start
        bound = 0.5 * (
            distance_to_disk_m(start, *disk)
            + distance_to_disk_m(end, *disk)
            - np.sqrt(np.add.reduce(step * step, axis=-1))
        )
        near = bound < exact_below_m
        if not near.any():
            return bound
        if not near.all():
            bound[near] = distance_to_disk_m(
                segment_closest_point_m(start[near], end[near], *disk), *disk
            )
            return bound
    return distance_to_disk_m(segment_closest_point_m(start, end, *disk), *disk)


def spherical_step_m(position_m, speed_mps, polar_rad, azimuth_rad, slot_s):
    """Next UAV position from its speed and direction in spherical coordinates.

    eq. (27) (x0)-(z0): the UAV covers v delta_t along the polar angle theta (from +z) and the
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
            step * sin_polar * np.cos(azimuth_rad),  # eq. (27a) (x0)
            step * sin_polar * np.sin(azimuth_rad),  # eq. (27b) (y0)
            step * np.cos(polar_rad),  # eq. (27c) (z0)
        ],
        axis=-1,
    )
    return position + displacement


def spherical_step_inverse(position_m, next_position_m, slot_s):
    """Speed, polar and azimuth angle of the straight step from `position_m` to
    `next_position_m` (3,): eq. (27) (x0)-(z0) solved for (v, theta, phi). A step of length 0 has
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


@dataclass(frozen=True, eq=False)
class EveDisk:
    """The eavesdropper's disk: E is somewhere within `radius_m` (r_E) of `centre_xy_m` at
    altitude `altitude_m` (z_E). `Scenario.eve_disk` makes it; the distances to it are the
    functions above, with the disk passed whole."""

    centre_xy_m: np.ndarray  # (2,) [m]
    radius_m: float  # r_E [m]
    altitude_m: float  # z_E [m]

    def distance_m(self, position_m):
        """`distance_to_disk_m` from `position_m` to this disk. [m]"""
        return distance_to_disk_m(position_m, self.centre_xy_m, self.radius_m, self.altitude_m)

    def distance_gradient(self, position_m):
        """`distance_to_disk_gradient` at `position_m`. [1]"""
        return distance_to_disk_gradient(
            position_m, self.centre_xy_m, self.radius_m, self.altitude_m
        )

    def horizontal_bounds_m(self, point_xy_m):
        """`disk_distance_bounds_m` from the ground point(s) `point_xy_m`. [m]"""
        return disk_distance_bounds_m(point_xy_m, self.centre_xy_m, self.radius_m)

    def segment_closest_point_m(self, start_m, end_m):
        """`segment_closest_point_m` of the segment `start_m` -> `end_m`. [m]"""
        return segment_closest_point_m(
            start_m, end_m, self.centre_xy_m, self.radius_m, self.altitude_m
        )

    def segment_distance_m(self, start_m, end_m, *, exact_below_m=math.inf):
        """`segment_distance_to_disk_m` of the segment `start_m` -> `end_m`. [m]"""
        return segment_distance_to_disk_m(
            start_m, end_m, self.centre_xy_m, self.radius_m, self.altitude_m,
            exact_below_m=exact_below_m,
        )  # fmt: skip
