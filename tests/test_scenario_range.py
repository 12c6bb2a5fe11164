"""The eavesdropper's worst case and the safety layer over the whole range of every field.

Every field of `Scenario` is drawn across the range its metadata declares (`low`, `high`,
`low_open`), not only near the defaults: a closed lower end is drawn exactly (E at altitude 0, a
disk of radius 0, no jamming, eta_LoS = 0 or eta_LoS = eta_NLoS, R_min^sec = 0, ...), bounded
ranges uniformly, and the half-lines (0, inf) and [0, inf) log-uniformly over `SPAN_DECADES`
either side of the default (or of `WIDER`'s own decades, for the fields the secrecy depends
on). A finite test cannot reach 1e300 on every field at once; these spans reach far past any
physical value (noise from -220 dBm to +20 dBm, altitudes from 0.1 um to 100 km) while the
arithmetic stays in doubles. The layout is drawn too: users anywhere in the area and some in
the disk (so that at z_E = 0 E can sit on them), the jammer and the disk anywhere near it.

Draws the scenario refuses are counted, and the test fails if they are more than a third.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections import Counter

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from model.geometry import distance_to_disk_m
from model.rates import (
    eve_actual_sinr,
    eve_worst_case_sinr,
    rate_bps,
    secrecy_rate_bps,
    uav_sinr,
)
from model.scenario import MAX_LOCAL_SLOTS, Scenario, ScenarioError
from model.transition import (
    FEASIBILITY_RTOL,
    gains_to_uav,
    positions_of,
    secrecy_shortfall_bps,
    slot_rates,
    time_share,
)
from solvers.safety import shield_decision

# Decades drawn either side of a default on a half-line range.
SPAN_DECADES = 6.0
# (low, high) decades of log-uniform draws that reach further than SPAN_DECADES, for the fields
# that shape the channels and the secrecy rates.
WIDER = {
    "noise_at_uav_w": (-25.0, -1.0),
    "noise_at_eve_w": (-25.0, -1.0),
    "bandwidth_hz": (0.0, 12.0),
    "carrier_hz": (3.0, 15.0),
    "los_env_a": (-3.0, 3.0),
    "los_env_b": (-4.0, 2.0),
    "nlos_excess_loss_db": (-3.0, 3.0),
    "max_tx_power_w": (-6.0, 4.0),
    "jammer_power_w": (-6.0, 4.0),
    "eve_altitude_m": (-3.0, 5.0),
    "eve_radius_m": (-3.0, 4.0),
    "min_secrecy_rate_bps": (-3.0, 9.0),
    "min_altitude_m": (-7.0, 4.0),
    "min_eve_distance_m": (-3.0, 3.0),
    "slot_s": (-4.0, 2.0),
}
# Drawn from the others (so that fewer draws are refused), not on their own.
DERIVED = {
    "num_users", "users_xy_m", "uav_start_m", "jammer_xy_m", "eve_centre_xy_m", "area_m",
    "los_excess_loss_db", "max_altitude_m", "task_bits", "uav_energy_budget_j",
}  # fmt: skip
# The two sides of the bound are the same functions (`ground_to_air_gain`, the SINRs) at
# different points, each within a few ulps of the exponent of 10^(-L/10) (|L| ln 10 / 10 up to
# about 1e3 here, so about 1e-13 relative) and of the SINR's sums. 1e-9 is far above that and
# far below any leak that matters (the leak this test was written for was 2.36 times the bound).
BOUND_RTOL = 1e-9
# Sampled positions are pulled towards the centre by this fraction of r_E: a rim point is only
# known to a few ulps of its coordinates, and at z_E = 0 a gain near a user on the rim is
# 1/d^2 with d tiny, so an ulp outside the disk would look like a leak that no real E has.
INSIDE = 1e-12


def _field_value(f: dataclasses.Field, draw):
    meta = f.metadata
    low, high, default = meta["low"], meta["high"], f.default
    if high is not None:  # bounded: [low, high], ends included
        return draw(st.one_of(st.sampled_from([low, high]), st.floats(low, high)))
    decades = WIDER.get(f.name)
    if decades is None:
        centre = math.log10(default) if default > 0 else 0.0
        decades = (centre - SPAN_DECADES, centre + SPAN_DECADES)
    value = 10.0 ** draw(st.floats(*decades))
    if not meta["low_open"] and draw(st.integers(0, 4)) == 0:
        return low  # the closed end itself (0 for every such field)
    return value


@st.composite
def scenario_fields(draw) -> dict:
    """Keyword arguments of a `Scenario` over the documented ranges (module docstring)."""
    fields = {f.name: f for f in dataclasses.fields(Scenario)}
    kw = {name: _field_value(f, draw) for name, f in fields.items() if name not in DERIVED}
    # eta_LoS in [0, eta_NLoS], both ends included: the scenario refuses eta_LoS > eta_NLoS.
    share = draw(st.one_of(st.sampled_from([0.0, 1.0]), st.floats(0.0, 1.0)))
    kw["los_excess_loss_db"] = share * kw["nlos_excess_loss_db"]
    kw["max_altitude_m"] = kw["min_altitude_m"] * draw(st.one_of(st.just(1.0), st.floats(1.0, 1e3)))
    # The task in its allowed range: 1 slot to MAX_LOCAL_SLOTS slots of local computing.
    per_slot = kw["max_user_cpu_hz"] * kw["slot_s"] / kw["user_cycles_per_bit"]
    kw["task_bits"] = per_slot * 10.0 ** draw(st.floats(0.0, math.log10(MAX_LOCAL_SLOTS)))
    # The budget: at least one slot of hovering (P_0 + P_i, at least the cheapest power).
    hover_w = kw["blade_profile_power_w"] + kw["induced_power_w"]
    budget_floor = kw["slot_s"] * hover_w if hover_w > 0.0 else 1.0
    kw["uav_energy_budget_j"] = budget_floor * 10.0 ** draw(st.floats(0.0, 6.0))
    # The layout: an area of any shape, the disk and the jammer in it or near it.
    area = np.array([10.0 ** draw(st.floats(0.0, 5.0)) for _ in range(2)])
    kw["area_m"] = tuple(area)
    unit = st.floats(0.0, 1.0)
    centre = np.array([draw(st.floats(-0.2, 1.2)), draw(st.floats(-0.2, 1.2))]) * area
    kw["eve_centre_xy_m"] = tuple(centre)
    k = draw(st.one_of(st.integers(1, 8), st.integers(1, 100)))
    kw["num_users"] = k
    users = []
    for _ in range(k):
        if draw(st.integers(0, 3)) == 0:  # in the disk (its centre, its rim, inside)
            angle = draw(st.floats(0.0, 2.0 * math.pi))
            radial = draw(st.one_of(st.sampled_from([0.0, 1.0]), unit)) * kw["eve_radius_m"]
            point = centre + radial * np.array([math.cos(angle), math.sin(angle)])
        else:
            point = np.array([draw(unit), draw(unit)]) * area
        users.append(tuple(np.clip(point, 0.0, area)))
    kw["users_xy_m"] = tuple(users)
    on_centre = draw(st.integers(0, 7)) == 0
    kw["jammer_xy_m"] = tuple(centre) if on_centre else (draw(unit) * area[0], draw(unit) * area[1])
    z0 = kw["min_altitude_m"] + draw(unit) * (kw["max_altitude_m"] - kw["min_altitude_m"])
    kw["uav_start_m"] = (draw(unit) * area[0], draw(unit) * area[1], min(z0, kw["max_altitude_m"]))
    return kw


def _eve_positions(s: Scenario, rng) -> np.ndarray:
    """(M, 2) positions of E in its disk: the centre, the rim, random points, and points of each
    pair's bisector (where two users tie at E and its SIC order is decided by the index)."""
    c, r = s.eve_centre, s.eve_radius_m
    angles = np.linspace(0.0, 2.0 * np.pi, 16, endpoint=False)
    rim = c + r * np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    spread = np.sqrt(rng.uniform(size=16))[:, None]
    theta = rng.uniform(0.0, 2.0 * np.pi, 16)
    inner = c + r * spread * np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    points = [c[None, :], rim, inner]
    users = s.users_xy
    pairs = [(a, b) for a in range(s.num_users) for b in range(a + 1, s.num_users)]
    for index in rng.permutation(len(pairs))[:12]:
        a, b = pairs[index]
        gap = users[a] - users[b]
        length = math.hypot(*gap)
        if length == 0.0:
            continue
        u = gap / length
        foot = c - ((c - 0.5 * (users[a] + users[b])) @ u) * u  # the centre on the bisector
        half_chord = r * r - float((foot - c) @ (foot - c))
        if half_chord < 0.0:
            continue  # the bisector misses the disk
        along = np.array([-u[1], u[0]]) * math.sqrt(half_chord)
        points.append(np.stack([foot, foot + along, foot - along]))
    positions = np.concatenate(points)
    # Pulled into the disk by INSIDE r_E (see its comment), or by a few ulps of the centre's
    # coordinates where those are coarser than that (a small disk far from the origin).
    ulps = 16.0 * np.finfo(float).eps * float(np.max(np.abs(c))) / r if r > 0.0 else 1.0
    return c + (positions - c) * (1.0 - min(1.0, max(INSIDE, ulps)))


def _powers(s: Scenario, rng) -> np.ndarray:
    """(K,) powers: some silent, some at P_max, the others uniform in [0, P_max]. [W]"""
    k = s.num_users
    choice = rng.integers(0, 3, k)
    uniform = rng.uniform(0.0, s.max_tx_power_w, k)
    return np.select([choice == 0, choice == 1], [0.0, s.max_tx_power_w], uniform)


def _allowed_position(s: Scenario, rng) -> np.ndarray:
    """A random UAV position the layer accepts as a start (box, d_min), else q_S(0)."""
    low = np.array([0.0, 0.0, s.min_altitude_m])
    high = np.array([*s.area_m, s.max_altitude_m])
    candidate = low + rng.uniform(size=3) * (high - low)
    candidate = np.minimum(np.maximum(candidate, low), high)
    gap = distance_to_disk_m(candidate, s.eve_centre, s.eve_radius_m, s.eve_altitude_m)
    return candidate if gap >= s.min_eve_distance_m else s.uav_start


def _check_bound(s: Scenario, pos, positions, power, uav_gain, scheme: str) -> int:
    """Leaks of the worst case at the sampled positions: E's SINR above its bound, or the true
    secrecy rate below the model's. NaN anywhere fails."""
    noma = scheme == "noma"
    share = time_share(scheme, s.num_users)
    bound = eve_worst_case_sinr(pos.eve, power, s.jammer_power_w, s.noise_at_eve_w, noma=noma)
    actual = eve_actual_sinr(s, positions, power, noma=noma)
    assert not np.isnan(bound).any() and not np.isnan(actual).any()
    at_uav = rate_bps(uav_sinr(uav_gain, power, s.noise_at_uav_w, noma=noma), s.bandwidth_hz, share)
    model = secrecy_rate_bps(at_uav, rate_bps(bound, s.bandwidth_hz, share))
    true = secrecy_rate_bps(at_uav, rate_bps(actual, s.bandwidth_hz, share))
    assert not np.isnan(model).any() and not np.isnan(true).any()
    over = actual > bound * (1.0 + BOUND_RTOL)
    # The rate's own rounding on top of the SINR's: B s log2(1 + g (1 + rtol)) - B s log2(1 + g).
    below = true < model - (model * BOUND_RTOL + BOUND_RTOL * s.bandwidth_hz * share)
    return int(np.count_nonzero(over | below))


def test_the_worst_case_bounds_every_sampled_position_over_the_whole_range():
    counts = Counter()

    @settings(max_examples=300)
    @given(kw=scenario_fields(), seed=st.integers(0, 2**32 - 1))
    def check(kw, seed):
        try:
            s = Scenario(**kw)
        except ScenarioError:
            counts["refused"] += 1
            return
        counts["scenarios"] += 1
        rng = np.random.default_rng(seed)
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # no overflow nor invalid value passes unseen
            pos = positions_of(s)
            positions = _eve_positions(s, rng)
            for _ in range(3):
                power = _powers(s, rng)
                gain = gains_to_uav(s, pos, _allowed_position(s, rng))
                for scheme in ("noma", "tdma"):
                    leaks = _check_bound(s, pos, positions, power, gain, scheme)
                    counts["checks"] += positions.shape[0] * s.num_users
                    assert leaks == 0, f"{leaks} leaks in {s!r}"
        if s.eve_altitude_m == 0.0 and np.isposinf(pos.eve.user_gain_ub).any():
            counts["eve on a user"] += 1

    check()
    drawn = counts["scenarios"] + counts["refused"]
    print(f"worst case over the range: {dict(counts)}")
    assert counts["refused"] <= drawn / 3, counts
    assert counts["eve on a user"] > 0, counts  # the infinite-gain case was reached


def test_the_layer_keeps_every_transmission_secure_over_the_whole_range():
    counts = Counter()

    @settings(max_examples=200)
    @given(kw=scenario_fields(), seed=st.integers(0, 2**32 - 1))
    def check(kw, seed):
        try:
            s = Scenario(**kw)
        except ScenarioError:
            counts["refused"] += 1
            return
        counts["scenarios"] += 1
        rng = np.random.default_rng(seed)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            pos = positions_of(s)
            positions = _eve_positions(s, rng)
            unbounded = np.isposinf(pos.eve.user_gain_ub)
            for scheme in ("noma", "tdma"):
                here = _allowed_position(s, rng)
                low = np.array([0.0, 0.0, s.min_altitude_m])
                high = np.array([*s.area_m, s.max_altitude_m])
                proposed = low + rng.uniform(-0.2, 1.2, 3) * (high - low)
                remaining = s.task_bits * (rng.uniform(size=s.num_users) < 0.8)
                cpu = rng.uniform(0.0, 1.2, s.num_users) * s.max_user_cpu_hz
                power = rng.uniform(-0.1, 1.2, s.num_users) * s.max_tx_power_w
                decision = shield_decision(
                    s, pos, here, remaining, proposed, power, cpu, scheme=scheme
                )
                sent = decision.tx_power_w > 0.0
                counts["transmissions"] += int(sent.sum())
                assert not (sent & unbounded).any()  # E could sit on it: silenced
                gain = gains_to_uav(s, pos, here)
                rates = slot_rates(s, pos, gain, decision.tx_power_w, scheme=scheme)
                assert not np.isnan(rates.secrecy_bps).any()
                assert not (secrecy_shortfall_bps(rates.secrecy_bps, s) * sent).any()
                # Secure at every sampled position of E, not only by the model's bound.
                share = time_share(scheme, s.num_users)
                actual = eve_actual_sinr(s, positions, decision.tx_power_w, noma=scheme == "noma")
                true = secrecy_rate_bps(rates.at_uav_bps, rate_bps(actual, s.bandwidth_hz, share))
                floor = s.min_secrecy_rate_bps * (1.0 - FEASIBILITY_RTOL) - (
                    BOUND_RTOL * s.bandwidth_hz * share
                )
                leaks = int(np.count_nonzero(sent & (true < floor)))
                counts["position checks"] += int(sent.sum()) * positions.shape[0]
                assert leaks == 0, f"{leaks} leaks in {s!r}"

    check()
    drawn = counts["scenarios"] + counts["refused"]
    print(f"safety layer over the range: {dict(counts)}")
    assert counts["refused"] <= drawn / 3, counts
    assert counts["transmissions"] > 0, counts
