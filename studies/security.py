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

import copy
from pathlib import Path

import numpy as np
import pandas as pd

from model.evaluate import rollout
from model.plan import Plan, PlanError
from model.rates import eve_actual_sinr, rate_bps, secrecy_rate_bps
from model.scenario import Scenario
from model.scenario_file import load_scenario
from model.transition import secrecy_shortfall_bps, time_share
from studies.grid import cell_file, read_cells, reading_study
from studies.tables import write_csv

__all__ = [
    "MAX_SAMPLES",
    "eavesdropper_positions",
    "insecure_fraction",
    "position_chunks",
    "run_security",
]

# Positions of E evaluated together: bounds memory at (positions x slots x K x K) booleans.
_CHUNK = 128
# Uniform samples drawn together: bounds the memory of the positions whatever --samples is.
_SAMPLES = 65_536
# The most uniform samples a run accepts: each costs about 0.05 ms per plan (the paper's
# scenario, one core: 10 million take some 9 minutes a plan, a compare has dozens of plans), so
# more would run for days; refused up front, naming the limit.
MAX_SAMPLES = 10_000_000


def _fixed_points(scenario: Scenario) -> np.ndarray:
    """The rim (64 points), the centre, each user's nearest and the jammer's farthest point."""
    centre, radius = scenario.eve_disk.centre_xy_m, scenario.eve_disk.radius_m
    rim = np.linspace(0.0, 2.0 * np.pi, 64, endpoint=False)
    points = [centre + radius * np.stack([np.cos(rim), np.sin(rim)], axis=-1), centre[None, :]]
    for toward, sign in [(user, 1.0) for user in scenario.users_xy] + [(scenario.jammer_xy, -1)]:
        direction = toward - centre
        length = np.hypot(*direction)
        if length > 0.0:
            points.append(centre + sign * radius * direction[None, :] / length)
    return np.concatenate(points)


def position_chunks(scenario: Scenario, rng: np.random.Generator, samples: int, chunk=_SAMPLES):
    """`eavesdropper_positions` in pieces of at most `chunk` points, in the same order and with
    the same numbers, so that memory does not grow with `samples`.

    The radii of all samples are drawn before their angles (as `eavesdropper_positions` always
    drew them); the angles' stream is the radii's, skipped `samples` draws ahead (one 64-bit
    draw per uniform number). A generator that cannot skip ahead draws the radii in one piece.
    """
    centre, radius = scenario.eve_disk.centre_xy_m, scenario.eve_disk.radius_m
    radii, angles = rng, copy.deepcopy(rng)
    try:
        angles.bit_generator.advance(samples)
    except AttributeError:  # no skip-ahead: every radius, then every angle, from one stream
        angles, chunk = rng, max(samples, 1)
    for start in range(0, samples, chunk):
        size = min(chunk, samples - start)
        r = radius * np.sqrt(radii.uniform(size=size))
        angle = angles.uniform(0.0, 2.0 * np.pi, size=size)
        yield centre + np.stack([r * np.cos(angle), r * np.sin(angle)], axis=-1)
    if angles is not rng:
        rng.bit_generator.state = angles.bit_generator.state  # as if drawn in one piece
    yield _fixed_points(scenario)


def eavesdropper_positions(scenario: Scenario, rng: np.random.Generator, samples: int):
    """Points of the disk: `samples` uniform ones, 64 on the rim, the centre, and for each user
    the point nearest it and for the jammer the point farthest from it (the worst cases of the
    signal and of the jamming).

    Returns
    -------
    numpy.ndarray
        (M, 2) horizontal positions. [m]
    """
    return np.concatenate(list(position_chunks(scenario, rng, samples)))


def _insecure_counts(scenario: Scenario, plan: Plan, scheme: str, chunks):
    """Transmissions of the plan, and per chunk of positions of E the insecure ones at each."""
    flows = rollout(scenario, plan, scheme).flows
    sending = flows.transmitting
    count = int(sending.sum())
    noma = scheme == "noma"
    share = time_share(scheme, scenario.num_users)

    def per_position():
        for points in chunks:
            for start in range(0, len(points), _CHUNK):
                chunk = np.asarray(points[start : start + _CHUNK])[:, None, :]
                if count == 0:
                    yield np.zeros(len(chunk), dtype=np.int64)
                    continue
                at_eve = rate_bps(
                    eve_actual_sinr(scenario, chunk, flows.tx_power_w, noma=noma),
                    scenario.bandwidth_hz,
                    share,
                )
                secrecy = secrecy_rate_bps(flows.rate_at_uav_bps, at_eve)
                insecure = (secrecy_shortfall_bps(secrecy, scenario) > 0.0) & sending
                yield insecure.sum(axis=(1, 2))

    return count, per_position()


def insecure_fraction(scenario: Scenario, plan: Plan, scheme: str, eve_xy_m):
    """How often the plan's transmissions fall below R^sec_min at actual positions of E.

    `eve_xy_m` is an (M, 2) array of positions, or an iterable of such arrays
    (`position_chunks`), which are evaluated one after the other: memory does not grow with M.

    Returns
    -------
    (int, float, float)
        Transmissions in the plan; the fraction of (transmission, position) pairs whose actual
        secrecy rate is below R^sec_min; the largest such fraction at a single position.
    """
    chunks = [eve_xy_m] if isinstance(eve_xy_m, np.ndarray) else eve_xy_m
    count, below_per_position = _insecure_counts(scenario, plan, scheme, chunks)
    if count == 0:
        return 0, 0.0, 0.0
    total, positions, worst = 0, 0, 0
    for below in below_per_position:
        total += int(below.sum())
        positions += below.size
        worst = max(worst, int(below.max()))
    return count, float(total / (count * positions)), float(worst / count)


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
    if not isinstance(samples, int) or not 1 <= samples <= MAX_SAMPLES:
        raise ValueError(
            f"samples = {samples!r} is not allowed: an integer from 1 to {MAX_SAMPLES} (each "
            "sample is checked against every transmission of every plan)"
        )
    study = Path(study_dir)
    if not (study / "scenario.toml").exists():
        raise ValueError(f"{study} is not a study directory (no scenario.toml); run a study first")
    with reading_study(study):
        table, without_plan = _check_plans(study, samples, seed)
        for line in without_plan:
            echo(f"not checked (the method handed over no plan): {line}")
        target = Path(study if out_dir is None else out_dir) / "security.csv"
        write_csv(table, target)
    echo(table.to_string(index=False))
    echo(f"wrote {target}")
    return table


def _check_plans(study: Path, samples: int, seed: int) -> tuple[pd.DataFrame, list[str]]:
    """The table of `run_security` and the cells without a plan, or ValueError naming every
    cell that cannot be checked and what makes it checkable again."""
    base = load_scenario(study / "scenario.toml")
    finished, broken = read_cells(study)
    # A broken cell file (its plan cut short or emptied included) is not finished: running the
    # study again recomputes it. A plan file that is whole but not a plan of its cell (edited by
    # hand) passes that check, so only deleting its cell makes a rerun recompute it.
    recompute = [f"{path}: {problem}" for path, problem in broken]
    delete = []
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
            delete.append(
                f"{plan_path}: cannot be read as a plan ({error}); delete "
                f"{cell_file(study, cell, 'json')} so that the study recomputes it"
            )
            continue
        chunks = position_chunks(scenario, np.random.default_rng(seed), samples)
        positions = samples + len(_fixed_points(scenario))
        count, fraction, worst = insecure_fraction(scenario, plan, cell.judged_scheme, chunks)
        rows.append(
            {
                **cell.describe(),
                "transmissions": count,
                "eve_positions": positions,
                "model_secrecy_violations": stored["violations_secrecy"],
                "insecure_fraction": fraction,
                "worst_position_insecure_fraction": worst,
            }
        )
    if recompute or delete:
        advice = []
        if recompute:
            advice.append(
                "run the study that made it again (same command and --out) to recompute the "
                "broken cells"
            )
        if delete:
            advice.append("delete the cells named, then run that study again")
        raise ValueError(
            f"{study}: {len(recompute) + len(delete)} cell(s) cannot be checked, so the table "
            f"would be incomplete; {'; '.join(advice)}:\n  " + "\n  ".join(recompute + delete)
        )
    if not rows:
        raise ValueError(
            f"{study} holds no finished cell with a plan (cells/*.plan.csv): nothing to check; "
            "point --study at a study directory such as results/compare"
        )
    return pd.DataFrame(rows), without_plan
