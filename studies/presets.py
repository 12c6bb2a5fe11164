"""Budgets of the studies: each method's settings at each preset size.

``quick`` is a smoke run for the tests (seconds per cell), ``default`` fits this 2-core machine
(minutes), ``paper`` uses the paper's budgets (Table IV: 1000 training episodes). Every study
reads its methods' settings from here, so one preset means the same effort everywhere.

The settings themselves are part of each method's `studies.methods.MethodSpec` (its
``settings``, one mapping per preset); this module reads them from the registry. The learners
get the same number of environment steps (DDPG's ``episodes`` at 200 steps an episode, the
peers' ``timesteps``); ``ddpg-shipped`` is DDPG trained with the paper's budget on the paper's
scenario by ``runs/train_paper_budget.sh``, its policies shipped in ``runs/``.
"""

from __future__ import annotations

import copy

from studies.methods import METHODS, PRESET_NAMES

__all__ = ["PRESET_NAMES", "method_settings"]


def method_settings(preset: str, methods) -> dict[str, dict]:
    """The settings of `methods` at `preset` (copies), or a ValueError naming what is allowed."""
    if preset not in PRESET_NAMES:
        raise ValueError(f"preset = {preset!r} is not known; allowed: {', '.join(PRESET_NAMES)}")
    if not methods:
        raise ValueError(f"methods: none given; allowed: {', '.join(METHODS)}")
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ValueError(f"method(s) {', '.join(unknown)} not known; allowed: {', '.join(METHODS)}")
    return {m: copy.deepcopy(dict(METHODS[m].settings[preset])) for m in methods}
