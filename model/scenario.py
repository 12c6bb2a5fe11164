"""The scenario: every parameter of the system, in SI units, with its source.

A `Scenario` is a frozen, keyword-only dataclass. Each field's metadata records its unit, what it
is, where its default comes from, the section it lives in inside a scenario file and the range it
may take. Sweeps use `dataclasses.replace`; every replacement is validated again.

Defaults are the paper's Table III and Table IV, plus the values the paper leaves out
(docs/model.md rule 7), each with the reason it was chosen.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

__all__ = [
    "MAX_LOCAL_SLOTS",
    "MAX_USERS",
    "Scenario",
    "ScenarioError",
    "random_users",
    "with_random_users",
]


class ScenarioError(ValueError):
    """A scenario value that is not allowed; the message names the field, value and range."""


def _param(
    default,
    *,
    unit: str,
    doc: str,
    source: str,
    section: str,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    file_unit: str | None = None,
):
    """A scenario field with its documentation and allowed range in the metadata.

    ``file_unit`` is set where the file holds the value in other units than the field (dBm in the
    file, watts inside); the file key then ends in ``_dbm`` instead of ``_w``.
    """
    metadata = dict(
        unit=unit,
        doc=doc,
        source=source,
        section=section,
        low=low,
        high=high,
        low_open=low_open,
        high_open=high_open,
        file_unit=file_unit,
    )
    if isinstance(default, (tuple, list)):
        return field(default=tuple(default), metadata=metadata)
    return field(default=default, metadata=metadata)


# The most users a scenario may have (see the field `num_users`).
MAX_USERS = 100

_PAPER_USERS_XY_M = (
    (120.0, 380.0),  # U1: north-west, first reached on the way in from q_S(0)
    (320.0, 275.0),  # U2: next to the jammer J at (300, 250)
    (190.0, 240.0),  # U3: centre; NOMA serves it while S works near U2
    (250.0, 112.0),  # U4: south-west of the eavesdropper's disk
    (335.0, 118.0),  # U5: south-east of the eavesdropper's disk
)


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """Every parameter of the NOMA-aided aerial MEC system (Section II and Tables III-IV).

    Positions are in metres in a frame whose ground plane is z = 0; the operating area is
    [0, area_x] x [0, area_y]. Powers are in watts inside (dBm only in scenario files).

    Sizes have upper bounds, so that an absurd scenario is refused here rather than spending
    hours or gigabytes later: K <= `MAX_USERS` (memory grows with N K^2), a task that local
    computing finishes within `MAX_LOCAL_SLOTS` slots, and a slot no longer than the UAV's
    whole mission (see `_check_sizes` for the reasons).
    """

    # --- system -------------------------------------------------------------------------------
    num_users: int = _param(
        5,
        unit="1",
        doc="Number of ground users K.",
        source=(
            "Sec. IV (K = 5); at most MAX_USERS = 100: evaluating a plan takes memory growing "
            "with N K^2 (the SIC terms of every pair of users in every slot), about 320 MB for "
            "100 users over 2000 slots, and the studies go up to K = 10"
        ),
        section="system",
        low=1,
        high=MAX_USERS,
    )
    slot_s: float = _param(
        0.5,
        unit="s",
        doc="Slot length delta_t.",
        source="Table III",
        section="system",
        low=0.0,
        low_open=True,
    )
    area_m: tuple[float, float] = _param(
        (500.0, 500.0),
        unit="m",
        doc="Extent (X_max, Y_max) of the operating area [0, X_max] x [0, Y_max].",
        source="chosen: the 500 m x 500 m area of the issue; holds every node of Table III",
        section="system",
        low=0.0,
        low_open=True,
    )
    # --- channel ------------------------------------------------------------------------------
    bandwidth_hz: float = _param(
        1e6,
        unit="Hz",
        doc="Channel bandwidth B.",
        source="Table III",
        section="channel",
        low=0.0,
        low_open=True,
    )
    carrier_hz: float = _param(
        2e9,
        unit="Hz",
        doc="Carrier frequency f_c of the free-space path loss.",
        source="chosen: 2 GHz, the usual sub-6 GHz UAV carrier (paper silent)",
        section="channel",
        low=0.0,
        low_open=True,
    )
    noise_at_uav_w: float = _param(
        1e-13,
        unit="W",
        doc="Noise power sigma_S^2 at the UAV server S.",
        source="Table III (-100 dBm)",
        section="channel",
        low=0.0,
        low_open=True,
        file_unit="dBm",
    )
    noise_at_eve_w: float = _param(
        1e-13,
        unit="W",
        doc="Noise power sigma_E^2 at the eavesdropper E.",
        source="Table III (-100 dBm)",
        section="channel",
        low=0.0,
        low_open=True,
        file_unit="dBm",
    )
    los_env_a: float = _param(
        12.08,
        unit="1",
        doc="Environment constant eta_a of the LoS probability.",
        source="Table III",
        section="channel",
        low=0.0,
        low_open=True,
    )
    los_env_b: float = _param(
        0.11,
        unit="1/deg",
        doc="Environment constant eta_b of the LoS probability.",
        source="Table III",
        section="channel",
        low=0.0,
        low_open=True,
    )
    los_excess_loss_db: float = _param(
        1.6,
        unit="dB",
        doc="Excess path loss eta_LoS of a LoS link; at most eta_NLoS.",
        source="Table III",
        section="channel",
        low=0.0,
    )
    nlos_excess_loss_db: float = _param(
        23.0,
        unit="dB",
        doc="Excess path loss eta_NLoS of a NLoS link.",
        source="Table III",
        section="channel",
        low=0.0,
    )
    # --- users --------------------------------------------------------------------------------
    users_xy_m: tuple[tuple[float, float], ...] = _param(
        _PAPER_USERS_XY_M,
        unit="m",
        doc="Ground positions w_Uk of the K users, one [x, y] each.",
        source=(
            "chosen to fit Fig. 5: U2 next to the jammer, U4 and U5 next to the eavesdropper's "
            "disk (about 57 m from its centre), U1 and U3 on the way in"
        ),
        section="users",
    )
    task_bits: float = _param(
        100e6,
        unit="bit",
        doc="Task size L_k of every user.",
        source="Table III (100 Mbit)",
        section="users",
        low=0.0,
        low_open=True,
    )
    max_tx_power_w: float = _param(
        0.1,
        unit="W",
        doc="Peak transmit power P_k^max of a user.",
        source="Table III",
        section="users",
        low=0.0,
        low_open=True,
    )
    max_user_cpu_hz: float = _param(
        0.1e9,
        unit="Hz",
        doc="Peak CPU frequency F_k^max of a user.",
        source="Table III",
        section="users",
        low=0.0,
        low_open=True,
    )
    user_cycles_per_bit: float = _param(
        1000.0,
        unit="cycle/bit",
        doc="CPU cycles C_k a user needs per bit.",
        source="Table III",
        section="users",
        low=0.0,
        low_open=True,
    )
    user_capacitance: float = _param(
        1e-28,
        unit="J/(cycle Hz^2)",
        doc="Effective capacitance phi_k of a user's CPU.",
        source="Table III",
        section="users",
        low=0.0,
    )
    # --- UAV server ---------------------------------------------------------------------------
    uav_start_m: tuple[float, float, float] = _param(
        (0.0, 250.0, 100.0),
        unit="m",
        doc="Initial position q_S^I = q_S(0) of the UAV.",
        source="Table III",
        section="uav",
    )
    max_speed_mps: float = _param(
        20.0,
        unit="m/s",
        doc="Maximum speed V_S^max of the UAV.",
        source="Table III",
        section="uav",
        low=0.0,
        low_open=True,
    )
    min_altitude_m: float = _param(
        100.0,
        unit="m",
        doc="Minimum flight altitude Z_min.",
        source="Table III",
        section="uav",
        low=0.0,
        low_open=True,
    )
    max_altitude_m: float = _param(
        150.0,
        unit="m",
        doc="Maximum flight altitude Z_max.",
        source="Table III",
        section="uav",
        low=0.0,
        low_open=True,
    )
    min_eve_distance_m: float = _param(
        20.0,
        unit="m",
        doc="Safety distance d_min between the UAV and every point of the eavesdropper's disk.",
        source=(
            "chosen: 20 m, below the 50 m between Z_max and z_E so the UAV may cross over the "
            "disk at high altitude but never at the eavesdropper's own altitude (paper silent)"
        ),
        section="uav",
        low=0.0,
    )
    max_uav_cpu_hz: float = _param(
        20e9,
        unit="Hz",
        doc="Peak CPU frequency F_S^max of the UAV server.",
        source="Table III",
        section="uav",
        low=0.0,
        low_open=True,
    )
    uav_cycles_per_bit: float = _param(
        1000.0,
        unit="cycle/bit",
        doc="CPU cycles C_S the UAV needs per bit.",
        source="Table III",
        section="uav",
        low=0.0,
        low_open=True,
    )
    uav_capacitance: float = _param(
        1e-28,
        unit="J/(cycle Hz^2)",
        doc="Effective capacitance phi_S of the UAV's CPU.",
        source="Table III",
        section="uav",
        low=0.0,
    )
    uav_energy_budget_j: float = _param(
        20000.0,
        unit="J",
        doc="Energy the mission may use, E_S^max - E_S^min.",
        source="Table III",
        section="uav",
        low=0.0,
        low_open=True,
    )
    # --- rotary-wing propulsion (Zeng et al. 2019) --------------------------------------------
    blade_profile_power_w: float = _param(
        79.86,
        unit="W",
        doc="Blade profile power P_0 in hover.",
        source="Zeng, Xu, Zhang, IEEE TWC 2019, Table I",
        section="propulsion",
        low=0.0,
    )
    induced_power_w: float = _param(
        88.63,
        unit="W",
        doc="Induced power P_i in hover.",
        source="Zeng, Xu, Zhang, IEEE TWC 2019, Table I",
        section="propulsion",
        low=0.0,
    )
    rotor_tip_speed_mps: float = _param(
        120.0,
        unit="m/s",
        doc="Tip speed U_tip of the rotor blade.",
        source="Zeng, Xu, Zhang, IEEE TWC 2019, Table I",
        section="propulsion",
        low=0.0,
        low_open=True,
    )
    hover_induced_speed_mps: float = _param(
        4.03,
        unit="m/s",
        doc="Mean rotor induced velocity v_0 in hover.",
        source="Zeng, Xu, Zhang, IEEE TWC 2019, Table I",
        section="propulsion",
        low=0.0,
        low_open=True,
    )
    fuselage_drag_ratio: float = _param(
        0.6,
        unit="1",
        doc="Fuselage drag ratio d_0.",
        source="Zeng, Xu, Zhang, IEEE TWC 2019, Table I",
        section="propulsion",
        low=0.0,
    )
    air_density_kgpm3: float = _param(
        1.225,
        unit="kg/m^3",
        doc="Air density rho.",
        source="Zeng, Xu, Zhang, IEEE TWC 2019, Table I",
        section="propulsion",
        low=0.0,
    )
    rotor_solidity: float = _param(
        0.05,
        unit="1",
        doc="Rotor solidity s.",
        source="Zeng, Xu, Zhang, IEEE TWC 2019, Table I",
        section="propulsion",
        low=0.0,
    )
    rotor_disc_area_m2: float = _param(
        0.503,
        unit="m^2",
        doc="Rotor disc area A.",
        source="Zeng, Xu, Zhang, IEEE TWC 2019, Table I",
        section="propulsion",
        low=0.0,
    )
    # --- security -----------------------------------------------------------------------------
    jammer_xy_m: tuple[float, float] = _param(
        (300.0, 250.0),
        unit="m",
        doc="Ground position w_J of the friendly jammer J.",
        source="Table III",
        section="security",
    )
    jammer_power_w: float = _param(
        0.2,
        unit="W",
        doc="Transmit power P_J of the jammer's artificial noise.",
        source=(
            "chosen: 0.2 W, inside the 0.1-0.5 W of related secure UAV-MEC work (e.g. Lu et al. "
            "2022, Xu et al. 2021); with it every user of the default layout reaches R_min^sec "
            "(checked in tests/test_scenario.py)"
        ),
        section="security",
        low=0.0,
    )
    eve_centre_xy_m: tuple[float, float] = _param(
        (290.0, 150.0),
        unit="m",
        doc="Centre q~_E of the eavesdropper's uncertainty disk.",
        source="Table III",
        section="security",
    )
    eve_altitude_m: float = _param(
        100.0,
        unit="m",
        doc="Known altitude z_E of the eavesdropper.",
        source="Table III (third entry of q~_E)",
        section="security",
        low=0.0,
    )
    eve_radius_m: float = _param(
        25.0,
        unit="m",
        doc="Radius r_E of the eavesdropper's uncertainty disk.",
        source="Table III",
        section="security",
        low=0.0,
    )
    min_secrecy_rate_bps: float = _param(
        0.9e6,
        unit="bit/s",
        doc="Secrecy-rate threshold R_min^sec of a transmission.",
        source="Table III",
        section="security",
        low=0.0,
    )
    # --- cost ---------------------------------------------------------------------------------
    energy_weight: float = _param(
        0.5,
        unit="1",
        doc="Weight w_1 of energy in the cost; delay gets w_2 = 1 - w_1.",
        source="chosen: 0.5, the middle case of Fig. 3-4 (paper silent on its default)",
        section="cost",
        low=0.0,
        high=1.0,
    )
    energy_unit_cost: float = _param(
        1.0,
        unit="1/J",
        doc="Unit cost c_E of energy.",
        source="Table III",
        section="cost",
        low=0.0,
    )
    delay_unit_cost: float = _param(
        1.0,
        unit="1/s",
        doc="Unit cost c_T of delay.",
        source="Table III",
        section="cost",
        low=0.0,
    )
    # --- reward of the DRL environment (Table IV) ---------------------------------------------
    offload_reward_per_bit: float = _param(
        2.5e-7,
        unit="1/bit",
        doc="Scale kappa_f of the offloading reward r_off.",
        source="Table IV",
        section="reward",
        low=0.0,
    )
    collision_penalty: float = _param(
        1.0,
        unit="1",
        doc="Penalty kappa_ac of a slot that breaks collision avoidance.",
        source="Table IV",
        section="reward",
        low=0.0,
    )
    uav_cpu_penalty: float = _param(
        10.0,
        unit="1",
        doc="Penalty kappa_rc of a slot that exceeds the UAV's CPU.",
        source="Table IV",
        section="reward",
        low=0.0,
    )
    unfinished_penalty_per_bit: float = _param(
        1e-7,
        unit="1/bit",
        doc="Scale zeta of the penalty on data left when the energy is spent.",
        source="Table IV",
        section="reward",
        low=0.0,
    )

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, _validated(f, getattr(self, f.name)))
        self._check_relations()

    # --- validation across fields -------------------------------------------------------------
    def _check_relations(self) -> None:
        self._check_sizes()
        self._check_channel()
        if self.min_altitude_m > self.max_altitude_m:
            raise ScenarioError(
                f"scenario field 'min_altitude_m' = {self.min_altitude_m!r} exceeds "
                f"'max_altitude_m' = {self.max_altitude_m!r}: Z_min must be <= Z_max"
            )
        if len(self.users_xy_m) != self.num_users:
            raise ScenarioError(
                f"scenario field 'users_xy_m' has {len(self.users_xy_m)} positions but "
                f"'num_users' = {self.num_users}: give exactly K = {self.num_users} [x, y] pairs"
            )
        area_x, area_y = self.area_m
        for k, (x, y) in enumerate(self.users_xy_m, start=1):
            if not (0.0 <= x <= area_x and 0.0 <= y <= area_y):
                raise ScenarioError(
                    f"scenario field 'users_xy_m': user {k} at [{x!r}, {y!r}] lies outside the "
                    f"area [0, {area_x!r}] x [0, {area_y!r}] m"
                )
        x0, y0, z0 = self.uav_start_m
        if not (0.0 <= x0 <= area_x and 0.0 <= y0 <= area_y):
            # The flight box starts at the start: outside it, the first slot's step back into
            # the area could exceed V_max delta_t, which no plan (and not the safety layer) can
            # avoid.
            raise ScenarioError(
                f"scenario field 'uav_start_m' = {list(self.uav_start_m)!r} lies outside the "
                f"area [0, {area_x!r}] x [0, {area_y!r}] m"
            )
        if not (self.min_altitude_m <= z0 <= self.max_altitude_m):
            raise ScenarioError(
                f"scenario field 'uav_start_m' has altitude {z0!r} m outside "
                f"[min_altitude_m, max_altitude_m] = [{self.min_altitude_m!r}, "
                f"{self.max_altitude_m!r}] m"
            )
        gap = float(self.eve_disk.distance_m(np.asarray(self.uav_start_m)))
        if gap < self.min_eve_distance_m:
            raise ScenarioError(
                f"scenario field 'uav_start_m' = {list(self.uav_start_m)!r} is {gap:.3g} m from "
                f"the eavesdropper's disk, closer than 'min_eve_distance_m' = "
                f"{self.min_eve_distance_m!r} m"
            )

    def _check_channel(self) -> None:
        """What the eavesdropper's worst case (`model.rates.eve_channels`) needs of the channel.

        - eta_LoS <= eta_NLoS: a line-of-sight link never loses more than a blocked one. It is
          also what makes the ground-to-air gain fall with the horizontal distance at a fixed
          altitude (`model.channel.ground_to_air_gain`), so that the gains at the disk's
          distance bounds are the extrema of the gain over the disk; with eta_LoS > eta_NLoS
          the gain can grow with distance and the worst case would be no bound.
        - A finite least jamming gain h_{J,E}^lb, at the eavesdropper's farthest position from
          the jammer: not a disk that is (all but) one point on the jammer at altitude 0. There
          E would sit on the jammer, a link of length zero (or one whose gain overflows) whose
          path loss the model does not define, and the jamming it would count is infinite. A
          user E can sit on is handled instead: its worst-case gain is unbounded, so it is
          never secure (`model.rates.eve_channels`).
        """
        if self.los_excess_loss_db > self.nlos_excess_loss_db:
            raise ScenarioError(
                f"scenario field 'los_excess_loss_db' = {self.los_excess_loss_db!r} exceeds "
                f"'nlos_excess_loss_db' = {self.nlos_excess_loss_db!r}; allowed: "
                f"los_excess_loss_db in [0, {self.nlos_excess_loss_db!r}] dB (eta_LoS <= "
                "eta_NLoS: a line-of-sight link loses no more than a blocked one, which keeps "
                "the gain falling with distance and the eavesdropper's worst case a bound)"
            )
        from model.channel import distance_m, ground_to_air_gain  # local, as `eve_disk`

        _, farthest = self.eve_disk.horizontal_bounds_m(self.jammer_xy)
        with np.errstate(divide="ignore", over="ignore"):
            gain = ground_to_air_gain(farthest, self.eve_altitude_m, self)
        if not np.isfinite(gain):
            reach = float(distance_m(farthest, self.eve_altitude_m))
            raise ScenarioError(
                f"scenario field 'jammer_xy_m' = {list(self.jammer_xy_m)!r} is {reach:.3g} m "
                f"from the farthest point of the eavesdropper's disk ('eve_centre_xy_m' = "
                f"{list(self.eve_centre_xy_m)!r}, 'eve_radius_m' = {self.eve_radius_m!r}, "
                f"'eve_altitude_m' = {self.eve_altitude_m!r}): E would sit on the jammer, whose "
                "gain the model's path loss cannot give (it is infinite); allowed: a jammer "
                "off a disk of radius 0 at altitude 0"
            )

    def _check_sizes(self) -> None:
        """Upper bounds on the task and the slot, relative to the rest of the scenario.

        - The task: computing it all locally at F_max takes ceil(L_k C_k / (F_max delta_t))
          slots; at most `MAX_LOCAL_SLOTS` = 200,000 (a hundred times the paper's 2000, so
          L_k <= 1e10 bit at Table III's CPU and slot). Every plan of a larger task has that
          many rows or leaves data unfinished, and the all-local plan alone would take
          gigabytes (1e12 bit is 2e7 slots; 1e300 bit cannot be counted in slots at all).
        - The slot: the UAV's whole mission lasts at most E_S^max - E_S^min over its cheapest
          propulsion power (about 159 s at the defaults); a slot longer than that can never
          be flown, so no slot of the mission could serve anyone.
        """
        from model.propulsion import cheapest_propulsion_power_w  # local, as geometry below

        bits_per_slot = self.max_user_cpu_hz * self.slot_s / self.user_cycles_per_bit
        local_slots = self.task_bits / bits_per_slot
        if not local_slots <= MAX_LOCAL_SLOTS:
            largest = MAX_LOCAL_SLOTS * bits_per_slot
            raise ScenarioError(
                f"scenario field 'task_bits' = {self.task_bits!r} is too large: computing it "
                f"locally at max_user_cpu_hz = {self.max_user_cpu_hz!r} takes {local_slots:.3g} "
                f"slots of {self.slot_s!r} s; allowed: at most {MAX_LOCAL_SLOTS} slots, i.e. "
                f"task_bits <= {largest:.6g} bit with this CPU, cycles per bit and slot"
            )
        cheapest_w = cheapest_propulsion_power_w(self)
        if cheapest_w > 0.0 and self.slot_s * cheapest_w > self.uav_energy_budget_j:
            mission_s = self.uav_energy_budget_j / cheapest_w
            raise ScenarioError(
                f"scenario field 'slot_s' = {self.slot_s!r} is longer than the UAV's whole "
                f"mission: 'uav_energy_budget_j' = {self.uav_energy_budget_j!r} lasts at most "
                f"{mission_s:.6g} s at the cheapest propulsion power ({cheapest_w:.6g} W); "
                f"allowed: slot_s <= {mission_s:.6g} s"
            )

    # --- derived values -----------------------------------------------------------------------
    @property
    def delay_weight(self) -> float:
        """Weight w_2 = 1 - w_1 of delay in the cost."""
        return 1.0 - self.energy_weight

    @cached_property
    def users_xy(self) -> np.ndarray:
        """User ground positions as a (K, 2) array. [m]"""
        return np.asarray(self.users_xy_m, dtype=float).reshape(self.num_users, 2)

    @cached_property
    def jammer_xy(self) -> np.ndarray:
        """Jammer ground position as a (2,) array. [m]"""
        return np.asarray(self.jammer_xy_m, dtype=float)

    @cached_property
    def eve_centre(self) -> np.ndarray:
        """Centre of the eavesdropper's disk as a (2,) array. [m]"""
        return np.asarray(self.eve_centre_xy_m, dtype=float)

    @cached_property
    def eve_disk(self):
        """The eavesdropper's disk (centre, r_E, z_E) as one `model.geometry.EveDisk`."""
        from model.geometry import EveDisk  # local: geometry imports nothing back

        return EveDisk(self.eve_centre, self.eve_radius_m, self.eve_altitude_m)

    @cached_property
    def uav_start(self) -> np.ndarray:
        """Initial UAV position q_S(0) as a (3,) array. [m]"""
        return np.asarray(self.uav_start_m, dtype=float)

    @property
    def total_task_bits(self) -> float:
        """Sum of every user's task. [bit]"""
        return self.task_bits * self.num_users

    def to_dict(self) -> dict:
        """Every field in SI units (tuples as lists), for JSON."""
        return {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)}


# --- field validation -------------------------------------------------------------------------
# The most slots all-local computing of a task may take (see `Scenario._check_sizes`).
MAX_LOCAL_SLOTS = 200_000

_VECTOR_LENGTHS = {"area_m": 2, "uav_start_m": 3, "jammer_xy_m": 2, "eve_centre_xy_m": 2}


def _plain(value):
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


def _allowed(meta: dict) -> str:
    low, high = meta["low"], meta["high"]
    left = "(" if meta["low_open"] or low is None else "["
    right = ")" if meta["high_open"] or high is None else "]"
    lo = "-inf" if low is None else repr(low)
    hi = "inf" if high is None else repr(high)
    return f"{left}{lo}, {hi}{right} {meta['unit']}"


def shown_as_toml(value) -> str:
    """`value` as a scenario file writes it (a date as 1979-05-27, true, "text", [1, 2]), for
    messages: a value read from TOML is quoted the way its file spells it, not as Python's repr
    (``datetime.date(1979, 5, 27)``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (datetime.date, datetime.time)):  # datetime.datetime is a date
        return value.isoformat()
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)  # a TOML basic string's escapes
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(shown_as_toml(item) for item in value) + "]"
    if isinstance(value, dict):
        inner = ", ".join(f"{key} = {shown_as_toml(item)}" for key, item in value.items())
        return "{" + inner + "}"
    return repr(value)


def _number(name: str, value, meta: dict, *, integer: bool = False):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        kind = "an integer" if integer else "a number"
        raise ScenarioError(
            f"scenario field '{name}' = {shown_as_toml(value)} is not {kind}; allowed: "
            f"{_allowed(meta)}"
        )
    if integer:
        if isinstance(value, (float, np.floating)) and not float(value).is_integer():
            raise ScenarioError(
                f"scenario field '{name}' = {value!r} is not an integer; allowed: {_allowed(meta)}"
            )
        value = int(value)
    else:
        try:
            value = float(value)
        except OverflowError:  # an integer beyond any float, say 10**400 in a TOML file
            value = math.inf if value > 0 else -math.inf
    if not math.isfinite(value):
        raise ScenarioError(
            f"scenario field '{name}' = {value!r} is not finite; allowed: {_allowed(meta)}"
        )
    low, high = meta["low"], meta["high"]
    too_low = low is not None and (value <= low if meta["low_open"] else value < low)
    too_high = high is not None and (value >= high if meta["high_open"] else value > high)
    if too_low or too_high:
        raise ScenarioError(
            f"scenario field '{name}' = {value!r} is out of range; allowed: {_allowed(meta)}"
        )
    return value


def _validated(f: dataclasses.Field, value):
    meta = f.metadata
    if f.name == "users_xy_m":
        if isinstance(value, np.ndarray):
            value = value.tolist()
        if not isinstance(value, (tuple, list)):
            raise ScenarioError(
                f"scenario field 'users_xy_m' = {shown_as_toml(value)} is not a list of [x, y] "
                "positions"
            )
        pairs = []
        for k, pair in enumerate(value, start=1):
            if isinstance(pair, np.ndarray):
                pair = pair.tolist()
            if not isinstance(pair, (tuple, list)) or len(pair) != 2:
                raise ScenarioError(
                    f"scenario field 'users_xy_m': user {k} = {shown_as_toml(pair)} is not an "
                    "[x, y] pair"
                )
            pairs.append(tuple(_number(f"users_xy_m[{k}]", v, meta) for v in pair))
        return tuple(pairs)
    if f.name in _VECTOR_LENGTHS:
        n = _VECTOR_LENGTHS[f.name]
        if isinstance(value, np.ndarray):
            value = value.tolist()
        if not isinstance(value, (tuple, list)) or len(value) != n:
            raise ScenarioError(
                f"scenario field '{f.name}' = {shown_as_toml(value)} must be a list of {n} "
                "numbers [m]"
            )
        return tuple(_number(f.name, v, meta) for v in value)
    return _number(f.name, value, meta, integer=f.type in ("int", int))


# --- random layouts ---------------------------------------------------------------------------
def random_users(
    scenario: Scenario, rng: np.random.Generator, num_users: int | None = None
) -> np.ndarray:
    """Users drawn uniformly over the area, each outside the eavesdropper's disk.

    Random layouts for studies are drawn this way (docs/model.md rule 8).

    Parameters
    ----------
    scenario : Scenario
        Supplies the area and the disk.
    rng : numpy.random.Generator
        The only source of randomness.
    num_users : int, optional
        K of the layout; the scenario's by default.

    Returns
    -------
    numpy.ndarray
        (K, 2) ground positions. [m]
    """
    k = scenario.num_users if num_users is None else int(num_users)
    area = np.asarray(scenario.area_m)
    users = np.empty((k, 2))
    filled = 0
    while filled < k:
        candidate = rng.uniform(0.0, 1.0, size=2) * area
        if np.hypot(*(candidate - scenario.eve_centre)) > scenario.eve_radius_m:
            users[filled] = candidate
            filled += 1
    return users


def with_random_users(scenario: Scenario, seed: int, num_users: int | None = None) -> Scenario:
    """The scenario with a seeded random layout of users (see `random_users`); K is checked
    against `MAX_USERS` before any user is drawn."""
    if num_users is not None and not 1 <= int(num_users) <= MAX_USERS:
        raise ScenarioError(
            f"scenario field 'num_users' = {num_users!r} is out of range; allowed: "
            f"[1, {MAX_USERS}] 1"
        )
    users = random_users(scenario, np.random.default_rng(seed), num_users)
    return dataclasses.replace(scenario, num_users=len(users), users_xy_m=users)
