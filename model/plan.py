"""A plan: the whole decision of a mission, and its CSV file.

A plan holds the UAV positions q_S(0..N), each user's transmit power p_k(n) and CPU frequency
f_k(n) for the slots n = 0..N-1, and per slot whether the UAV is still serving (see
`model.transition`). Every method hands over a plan and `model.evaluate` judges it.

The CSV file has one row per slot, SI units, and a header naming every column::

    slot,x_m,y_m,z_m,uav_serving,power_1_w,...,power_K_w,cpu_1_hz,...,cpu_K_hz

Row n gives q_S(n) and the decisions of slot n. A last row, slot N, gives the final position
q_S(N) and leaves the decision columns empty. Every row has a cell for every column (a row cut
short is an error, not an empty decision); the file is UTF-8 text, a byte-order mark allowed.

Every number must be finite and within `PLAN_LIMITS`. The limits lie far outside every
constraint of the model, so a plan that breaks a bound, slightly or grossly, is still judged
and its violation reported; they only keep the model's arithmetic finite (squared distances,
the v^3 of the propulsion power, the f^3 of the CPU energy, the p g / sigma^2 of an SNR), so
that no figure of an evaluation is ever infinite or NaN.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from model.atomic import atomic_path, read_utf8_text

__all__ = ["PLAN_LIMITS", "Plan", "PlanError", "plan_columns"]

# A start position within a micrometre of q_S(0) is the same position written to text and back.
START_TOLERANCE_M = 1e-6

# The largest magnitude of each kind of number in a plan, with its unit (see the module
# docstring): 10,000 km from the origin is no place a UAV flies to, a megawatt no user's
# transmitter and a petahertz no CPU, yet each is many orders of magnitude inside what keeps
# the model's powers of them finite.
PLAN_LIMITS = {"positions_m": (1e7, "m"), "tx_power_w": (1e6, "W"), "cpu_hz": (1e15, "Hz")}


class PlanError(ValueError):
    """A plan (or plan file) that is malformed; the message says where and what is allowed."""


def plan_columns(num_users: int) -> list[str]:
    """The header of a plan file for K users, in order."""
    return (
        ["slot", "x_m", "y_m", "z_m", "uav_serving"]
        + [f"power_{k}_w" for k in range(1, num_users + 1)]
        + [f"cpu_{k}_hz" for k in range(1, num_users + 1)]
    )


@dataclass(frozen=True, eq=False)
class Plan:
    """The decisions of a mission of N slots for K users.

    Attributes
    ----------
    positions_m : numpy.ndarray
        (N+1, 3) UAV positions q_S(0..N). [m]
    tx_power_w : numpy.ndarray
        (N, K) transmit powers p_k(n). [W]
    cpu_hz : numpy.ndarray
        (N, K) CPU frequencies f_k(n). [Hz]
    uav_serving : numpy.ndarray
        (N,) bool, True while the UAV is on its mission; once False it stays False.
    """

    positions_m: np.ndarray
    tx_power_w: np.ndarray
    cpu_hz: np.ndarray
    uav_serving: np.ndarray | None = None

    def __post_init__(self) -> None:
        positions = _finite_array("positions_m", self.positions_m, ndim=2)
        power = _finite_array("tx_power_w", self.tx_power_w, ndim=2)
        cpu = _finite_array("cpu_hz", self.cpu_hz, ndim=2)
        if positions.shape[1] != 3 or positions.shape[0] < 2:
            raise PlanError(
                f"plan positions_m has shape {positions.shape}; expected (N+1, 3) with N >= 1"
            )
        n = positions.shape[0] - 1
        if power.shape[0] != n or cpu.shape != power.shape:
            raise PlanError(
                f"plan tx_power_w {power.shape} and cpu_hz {cpu.shape} must both be (N, K) with "
                f"N = {n} slots (one fewer than the {n + 1} positions)"
            )
        if self.uav_serving is None:
            serving = np.ones(n, dtype=bool)
        else:
            serving = np.asarray(self.uav_serving)
            if serving.shape != (n,) or not np.isin(serving, (0, 1)).all():
                raise PlanError(
                    f"plan uav_serving must be N = {n} values of 0 or 1; got shape {serving.shape}"
                )
            serving = serving.astype(bool)
        left = np.flatnonzero(~serving)
        if left.size and serving[left[0] :].any():
            comeback = left[0] + int(np.argmax(serving[left[0] :]))
            raise PlanError(
                f"plan uav_serving is 0 at slot {left[0]} and 1 again at slot {comeback}: once "
                "the UAV has left it does not come back (1s first, then 0s)"
            )
        for name, value in (
            ("positions_m", positions),
            ("tx_power_w", power),
            ("cpu_hz", cpu),
            ("uav_serving", serving),
        ):
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @property
    def num_slots(self) -> int:
        """N, the number of slots."""
        return self.tx_power_w.shape[0]

    @property
    def num_users(self) -> int:
        """K, the number of users."""
        return self.tx_power_w.shape[1]

    def check_fits(self, scenario) -> None:
        """Raise PlanError unless the plan has the scenario's K and starts at its q_S(0)."""
        if self.num_users != scenario.num_users:
            raise PlanError(
                f"plan has {self.num_users} users but the scenario has K = {scenario.num_users}"
            )
        start = self.positions_m[0]
        if np.max(np.abs(start - scenario.uav_start)) > START_TOLERANCE_M:
            raise PlanError(
                f"plan starts at {start.tolist()} m but the scenario's q_S(0) is "
                f"{scenario.uav_start.tolist()} m (eq:1c)"
            )

    def with_changes(self, **changes) -> Plan:
        """A copy with some arrays replaced (validated again)."""
        return dataclasses.replace(self, **changes)

    # --- CSV ----------------------------------------------------------------------------------
    def to_frame(self) -> pd.DataFrame:
        """The plan as the CSV's table (the last row's decision cells empty)."""
        n, k = self.num_slots, self.num_users
        table = pd.DataFrame(
            {
                "slot": np.arange(n + 1),
                "x_m": self.positions_m[:, 0],
                "y_m": self.positions_m[:, 1],
                "z_m": self.positions_m[:, 2],
                "uav_serving": pd.array(np.append(self.uav_serving.astype(int), 0), dtype="Int64"),
            }
        )
        table.loc[n, "uav_serving"] = pd.NA
        for kind, values in (("power", self.tx_power_w), ("cpu", self.cpu_hz)):
            unit = "w" if kind == "power" else "hz"
            for user in range(k):
                table[f"{kind}_{user + 1}_{unit}"] = np.append(values[:, user], np.nan)
        return table

    def to_csv(self, path) -> None:
        """Write the plan file atomically (see the module docstring for the format)."""
        with atomic_path(path) as temporary:
            self.to_frame().to_csv(temporary, index=False)

    @classmethod
    def from_csv(cls, path, scenario=None) -> Plan:
        """Read and check a plan file; with a scenario, also check K and the start position.

        Raises
        ------
        PlanError
            For a missing or unknown column, a wrong number of users, an empty or non-numeric
            cell, a slot column that is not 0..N, or (with a scenario) a start that is not
            q_S(0).
        """
        path = Path(path)
        table = _read_table(path)
        plan = _plan_from_table(table, str(path))
        if scenario is not None:
            try:
                plan.check_fits(scenario)
            except PlanError as error:
                raise PlanError(f"{path}: {error}") from None
        return plan


# The default mission's plan file is about 20 KB; 2000 slots of 100 users about 9 MB. A larger
# file is refused by its size before it is parsed (its cells as strings take ten times the memory).
MAX_PLAN_FILE_BYTES = 64 << 20


def _read_table(path: Path) -> pd.DataFrame:
    """The plan file's cells as strings, every row checked to have one cell per column."""
    text = read_utf8_text(
        path, PlanError, "plan file", "CSV text in UTF-8", max_bytes=MAX_PLAN_FILE_BYTES
    )
    reader = csv.reader(io.StringIO(text, newline=""))
    rows, lines = [], []  # lines: where each row ends, counting the header as line 1
    try:
        for row in reader:
            if row:  # blank lines are skipped, as pandas does
                rows.append(row)
                lines.append(reader.line_num)
    except csv.Error as error:
        raise PlanError(f"{path}: line {reader.line_num + 1} is not CSV: {error}") from None
    if not rows:
        raise PlanError(f"cannot read plan file {path}: it is empty (no header)")
    header, body = rows[0], rows[1:]
    twice = sorted({name for name in header if header.count(name) > 1})
    if twice:
        raise PlanError(f"{path}: column(s) {', '.join(twice)} appear more than once in the header")
    for index, row in enumerate(body):
        if len(row) != len(header):
            what = "is cut short" if len(row) < len(header) else "has cells past the header's"
            raise PlanError(
                f"{path}: line {lines[index + 1]} (slot row {index}) has {len(row)} fields; the "
                f"header has {len(header)}: the row {what} (a last row leaves its decision "
                "cells empty but keeps their commas)"
            )
    return pd.DataFrame(body, columns=header, dtype=str)


def _finite_array(name: str, value, *, ndim: int) -> np.ndarray:
    array = np.array(value, dtype=float)
    if array.ndim != ndim:
        raise PlanError(f"plan {name} must have {ndim} dimensions; got shape {array.shape}")
    if not np.isfinite(array).all():
        index = tuple(int(i) for i in np.argwhere(~np.isfinite(array))[0])
        raise PlanError(f"plan {name} has a non-finite value {array[index]!r} at {index}")
    limit, unit = PLAN_LIMITS[name]
    if array.size and np.abs(array).max() > limit:
        index = tuple(int(i) for i in np.argwhere(np.abs(array) > limit)[0])
        raise PlanError(
            f"plan {name} has {array[index]!r} {unit} at {index}; allowed: "
            f"[{-limit:g}, {limit:g}] {unit}"
        )
    return array


def _plan_from_table(table: pd.DataFrame, where: str) -> Plan:
    columns = list(table.columns)
    power_columns = sorted(
        (c for c in columns if c.startswith("power_") and c.endswith("_w")), key=_user_number
    )
    num_users = len(power_columns)
    if num_users == 0:
        raise PlanError(
            f"{where}: no power_<k>_w columns; the header must be "
            f"{','.join(plan_columns(1)).replace('1', 'k')} ... for k = 1..K"
        )
    expected = plan_columns(num_users)
    missing = [c for c in expected if c not in columns]
    if missing:
        raise PlanError(
            f"{where}: missing column(s) {', '.join(missing)}; a plan for K = {num_users} users "
            f"has the columns {', '.join(expected)}"
        )
    unknown = [c for c in columns if c not in expected]
    if unknown:
        raise PlanError(
            f"{where}: unknown column(s) {', '.join(unknown)}; a plan for K = {num_users} users "
            f"has the columns {', '.join(expected)}"
        )
    if len(table) < 2:
        raise PlanError(f"{where}: a plan needs at least 2 rows (one slot and the final position)")
    last = len(table) - 1
    numbers = {}
    for column in expected:
        cells = [cell.strip() for cell in table[column]]
        position_column = column in ("slot", "x_m", "y_m", "z_m")
        rows = len(cells) if position_column else last
        values = np.empty(rows)
        for row in range(rows):
            values[row] = _finite_number(cells[row], where, column, row)
        numbers[column] = values
        if not position_column and cells[last] != "":
            raise PlanError(
                f"{where}: the last row (slot {last}) holds only the final position; column "
                f"{column} must be empty there, not {cells[last]!r}"
            )
    if not np.array_equal(numbers["slot"], np.arange(len(table))):
        raise PlanError(f"{where}: column slot must count 0, 1, ..., {last} row by row")
    serving = numbers["uav_serving"]
    if not np.isin(serving, (0.0, 1.0)).all():
        row = int(np.flatnonzero(~np.isin(serving, (0.0, 1.0)))[0])
        raise PlanError(
            f"{where}: column uav_serving at slot row {row} is {float(serving[row])!r}; "
            "allowed: 0 or 1"
        )
    try:
        return Plan(
            positions_m=np.column_stack([numbers["x_m"], numbers["y_m"], numbers["z_m"]]),
            tx_power_w=np.column_stack([numbers[c] for c in expected if c.startswith("power_")]),
            cpu_hz=np.column_stack([numbers[c] for c in expected if c.startswith("cpu_")]),
            uav_serving=serving.astype(bool),
        )
    except PlanError as error:
        raise PlanError(f"{where}: {error}") from None


def _finite_number(cell: str, where: str, column: str, row: int) -> float:
    # float() reads back exactly what repr() wrote, so a plan survives a round trip to the bit.
    try:
        value = float(cell)
    except ValueError:
        what = "is empty" if cell == "" else f"holds {cell!r}, not a number"
        raise PlanError(f"{where}: column {column} at slot row {row} {what}") from None
    if not np.isfinite(value):
        raise PlanError(
            f"{where}: column {column} at slot row {row} holds {cell!r}; allowed: a finite number"
        )
    limit, unit = _column_limit(column)
    if abs(value) > limit:
        raise PlanError(
            f"{where}: column {column} at slot row {row} holds {cell!r}; allowed: "
            f"[{-limit:g}, {limit:g}] {unit} (see PLAN_LIMITS)"
        )
    return value


def _column_limit(column: str) -> tuple[float, str]:
    if column in ("x_m", "y_m", "z_m"):
        return PLAN_LIMITS["positions_m"]
    if column.startswith("power_"):
        return PLAN_LIMITS["tx_power_w"]
    if column.startswith("cpu_"):
        return PLAN_LIMITS["cpu_hz"]
    return math.inf, "1"


def _user_number(column: str) -> int:
    middle = column.split("_")[1]
    return int(middle) if middle.isdigit() else 10**9
