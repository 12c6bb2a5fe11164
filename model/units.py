"""Unit conversions, done once at the edges (scenario files, tables)."""

from __future__ import annotations

import numpy as np


def db_to_linear(value_db):
    """Power ratio from decibels: 10^(x/10)."""
    return np.power(10.0, np.asarray(value_db, dtype=float) / 10.0)


def linear_to_db(ratio):
    """Decibels from a power ratio: 10 log10(x)."""
    return 10.0 * np.log10(np.asarray(ratio, dtype=float))


def dbm_to_watt(power_dbm):
    """Watts from dBm: 10^((x - 30)/10)."""
    return db_to_linear(np.asarray(power_dbm, dtype=float) - 30.0)


def watt_to_dbm(power_w):
    """dBm from watts: 10 log10(x) + 30."""
    return linear_to_db(power_w) + 30.0
