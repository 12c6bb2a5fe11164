"""Budgets of the studies: each method's settings at each preset size.

``quick`` is a smoke run for the tests (seconds per cell), ``default`` fits this 2-core machine
(minutes), ``paper`` uses the paper's budgets (Table IV: 1000 training episodes). Every study
reads its methods' settings from here, so one preset means the same effort everywhere.

The learners get the same number of environment steps: an episode lasts about 200 slots before
the agent learns to finish early, so DDPG's ``episodes`` and the peers' ``timesteps`` are set at
200 steps an episode. ``ddpg-shipped`` is DDPG trained with the paper's budget on the paper's
scenario by ``runs/train_paper_budget.sh``, its policies shipped in ``runs/``.
"""

from __future__ import annotations

PRESET_NAMES = ("quick", "default", "paper")

METHOD_SETTINGS: dict[str, dict[str, dict]] = {
    "quick": {
        "local": {},
        "fly-and-serve": {},
        "shared-hover": {},
        "sca": {"max_iter": 1},
        "ddpg": {"episodes": 2, "max_slots": 40},
        "ddpg-shipped": {},
        "td3": {"timesteps": 200, "max_slots": 40},
        "sac": {"timesteps": 200, "max_slots": 40},
    },
    "default": {
        "local": {},
        "fly-and-serve": {},
        "shared-hover": {},
        "sca": {"max_iter": 8},
        "ddpg": {"episodes": 30},
        "ddpg-shipped": {},
        "td3": {"timesteps": 6_000},
        "sac": {"timesteps": 6_000},
    },
    "paper": {
        "local": {},
        "fly-and-serve": {},
        "shared-hover": {},
        "sca": {"max_iter": 20},
        "ddpg": {"episodes": 1000},
        "ddpg-shipped": {},
        "td3": {"timesteps": 200_000},
        "sac": {"timesteps": 200_000},
    },
}


def method_settings(preset: str, methods) -> dict[str, dict]:
    """The settings of `methods` at `preset`, or a ValueError naming what is allowed."""
    if preset not in METHOD_SETTINGS:
        raise ValueError(f"preset = {preset!r} is not known; allowed: {', '.join(PRESET_NAMES)}")
    known = METHOD_SETTINGS[preset]
    if not methods:
        raise ValueError(f"methods: none given; allowed: {', '.join(known)}")
    unknown = [m for m in methods if m not in known]
    if unknown:
        raise ValueError(f"method(s) {', '.join(unknown)} not known; allowed: {', '.join(known)}")
    return {m: known[m] for m in methods}
