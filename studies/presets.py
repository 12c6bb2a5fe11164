"""Budgets of the studies: each method's settings at each preset size.

``quick`` is a smoke run for the tests (seconds per cell), ``default`` fits this 2-core machine
(minutes), ``paper`` uses the paper's budgets (Table IV: 1000 training episodes). Every study
reads its methods' settings from here, so one preset means the same effort everywhere.
"""

from __future__ import annotations

PRESET_NAMES = ("quick", "default", "paper")

METHOD_SETTINGS: dict[str, dict[str, dict]] = {
    "quick": {
        "local": {},
        "fly-and-serve": {},
        "td3": {"timesteps": 300, "max_slots": 60},
        "sac": {"timesteps": 300, "max_slots": 60},
    },
    "default": {
        "local": {},
        "fly-and-serve": {},
        "td3": {"timesteps": 20_000},
        "sac": {"timesteps": 20_000},
    },
    "paper": {
        "local": {},
        "fly-and-serve": {},
        "td3": {"timesteps": 250_000},
        "sac": {"timesteps": 250_000},
    },
}


def method_settings(preset: str, methods) -> dict[str, dict]:
    """The settings of `methods` at `preset`, or a ValueError naming what is allowed."""
    if preset not in METHOD_SETTINGS:
        raise ValueError(f"preset = {preset!r} is not known; allowed: {', '.join(PRESET_NAMES)}")
    known = METHOD_SETTINGS[preset]
    unknown = [m for m in methods if m not in known]
    if unknown:
        raise ValueError(f"method(s) {', '.join(unknown)} not known; allowed: {', '.join(known)}")
    return {m: known[m] for m in methods}
