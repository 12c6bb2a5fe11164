"""`security`: do the plans stay secure wherever the eavesdropper actually is?

The model judges secrecy against the worst case over the eavesdropper's disk (R^ub_{k,E}). This
study checks that promise from outside: for every plan of a finished study it samples positions
of E over the whole disk (uniformly, plus the rim and each user's and the jammer's worst points)
and computes, with the model's own channel and SIC functions at each actual position, the secrecy
rate of every transmission. The table reports the fraction of (transmission, position) pairs
below R^sec_min, and the worst position's fraction. A plan the model calls secure shows 0.

No cell is left out silently. A cell the study cannot vouch for (a broken cell file, a plan its
row says was handed over but is missing or unreadable) makes the study refuse, naming every such
cell: a table without it would look complete, and running the study again recomputes it. A cell
whose method handed over no plan has nothing to check: it is named in the output, with the
reason its row gives, and the table has a row for each plan checked.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from model.evaluate import rollout
from model.plan import Plan, PlanError
from model.rates import eve_actual_sinr, rate_bps, secrecy_rate_bps
from model.scenario import Scenario
from model.scenario_file import load_scenario
from model.transition import secrecy_shortfall_bps, time_share
from studies.grid import cell_file, read_cells
from studies.tables import write_csv

__all__ = ["eavesdropper_positions", "insecure_fraction", "run_security"]

# Positions of E evaluated together: bounds memory at (positions x slots x K x K) booleans.
_CHUNK = 128


def eavesdropper_positions(scenario: Scenario, rng: np.random.Generator, samples: int):
    """Points of the disk: `samples` uniform ones, 64 on the rim, the centre, and for each user
    the point nearest it and for the jammer the point farthest from it (the worst cases of the
    signal and of the jamming).

    Returns
    -------
    numpy.ndarray
        (M, 2) horizontal positions. [m]
    """
    centre, radius = scenario.eve_centre, scenario.eve_radius_m
    r = radius * np.sqrt(rng.uniform(size=samples))
    angle = rng.uniform(0.0, 2.0 * np.pi, size=samples)
    rim = np.linspace(0.0, 2.0 * np.pi, 64, endpoint=False)
    points = [
        centre + np.stack([r * np.cos(angle), r * np.sin(angle)], axis=-1),
        centre + radius * np.stack([np.cos(rim), np.sin(rim)], axis=-1),
        centre[None, :],
    ]
    for toward, sign in [(user, 1.0) for user in scenario.users_xy] + [(scenario.jammer_xy, -1)]:
        direction = toward - centre
        length = np.hypot(*direction)
        if length > 0.0:
            points.append(centre + sign * radius * direction[None, :] / length)
    return np.concatenate(points)


def insecure_fraction(scenario: Scenario, plan: Plan, scheme: str, eve_xy_m):
    """How often the plan's transmissions fall below R^sec_min at actual positions of E.

    Returns
    -------
    (int, float, float)
        Transmissions in the plan; the fraction of (transmission, position) pairs whose actual
        secrecy rate is below R^sec_min; the largest such fraction at a single position.
    """
    flows = rollout(scenario, plan, scheme).flows
    sending = flows.transmitting
    count = int(sending.sum())
    if count == 0:
        return 0, 0.0, 0.0
    noma = scheme == "noma"
    share = time_share(scheme, scenario.num_users)
    below_per_position = []
    for start in range(0, len(eve_xy_m), _CHUNK):
        chunk = np.asarray(eve_xy_m[start : start + _CHUNK])[:, None, :]
        at_eve = rate_bps(
            eve_actual_sinr(scenario, chunk, flows.tx_power_w, noma=noma),
            scenario.bandwidth_hz,
            share,
        )
        secrecy = secrecy_rate_bps(flows.rate_at_uav_bps, at_eve)
        insecure = (secrecy_shortfall_bps(secrecy, scenario) > 0.0) & sending
        below_per_position.append(insecure.sum(axis=(1, 2)))
    below = np.concatenate(below_per_position)
    return count, float(below.sum() / (count * below.size)), float(below.max() / count)


def run_security(
    study_dir="results/compare", out_dir=None, samples: int = 2000, seed: int = 0, echo=print
) -> pd.DataFrame:
    """Check every plan of a finished study (`compare` by default); writes ``security.csv``.

    Refuses (ValueError, naming each) if any cell cannot be checked: a broken cell file, or a
    plan that is missing or unreadable; names each cell whose method handed over no plan.

    Parameters
    ----------
    study_dir : path
        A study directory whose cells stored their plans.
    out_dir : path, optional
        Where ``security.csv`` goes; `study_dir` by default.
    samples : int
        Uniform samples of the disk, besides its rim and worst points.
    seed : int
        Seed of the samples.
    """
    study = Path(study_dir)
    if not (study / "scenario.toml").exists():
        raise ValueError(f"{study} is not a study directory (no scenario.toml); run a study first")
    base = load_scenario(study / "scenario.toml")
    finished, broken = read_cells(study)
    unchecked = [f"{path}: {problem}" for path, problem in broken]
    rows, without_plan = [], []
    for cell, record in finished:
        stored = record["row"]
        if "plan.csv" not in record["files"]:
            reason = stored.get("no_plan") or "it stored no plan.csv"
            without_plan.append(f"{cell.key}: {reason}")
            continue
        plan_path = cell_file(study, cell, "plan.csv")
        scenario = cell.scenario(base)
        try:
            plan = Plan.from_csv(plan_path, scenario)
        except (PlanError, OSError, UnicodeDecodeError) as error:
            unchecked.append(f"{plan_path}: cannot be read as a plan ({error})")
            continue
        positions = eavesdropper_positions(scenario, np.random.default_rng(seed), samples)
        count, fraction, worst = insecure_fraction(scenario, plan, cell.judged_scheme, positions)
        rows.append(
            {
                **cell.describe(),
                "transmissions": count,
                "eve_positions": len(positions),
                "model_secrecy_violations": stored["violations_secrecy"],
                "insecure_fraction": fraction,
                "worst_position_insecure_fraction": worst,
            }
        )
    if unchecked:
        raise ValueError(
            f"{study}: {len(unchecked)} cell(s) cannot be checked, so the table would be "
            "incomplete; run the study that made it again (same command and --out) to recompute "
            "them:\n  " + "\n  ".join(unchecked)
        )
    if not rows:
        raise ValueError(
            f"{study} holds no finished cell with a plan (cells/*.plan.csv): nothing to check; "
            "point --study at a study directory such as results/compare"
        )
    for line in without_plan:
        echo(f"not checked (the method handed over no plan): {line}")
    table = pd.DataFrame(rows)
    target = Path(study if out_dir is None else out_dir) / "security.csv"
    write_csv(table, target)
    echo(table.to_string(index=False))
    echo(f"wrote {target}")
    return table
