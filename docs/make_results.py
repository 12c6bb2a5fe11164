"""Write the generated blocks of the results pages and the README from committed CSVs.

Usage (from the repository root)::

    python docs/make_results.py          # rewrite every stale block in place
    python docs/make_results.py --check  # exit 1 listing the stale blocks; write nothing

A page holds a generated block between two markers, and this script owns everything between
them (edit the CSV, not the block)::

    <!-- generated: NAME (python docs/make_results.py) -->
    ...
    <!-- end generated -->

`BLOCKS` maps each NAME to the function that makes its text from the data; the pages scanned are
`PAGES`. A NAME that `BLOCKS` does not know, a marker without its end, and a block of `BLOCKS`
that no page holds are errors.

A number inside a sentence is an inline value, one claim of ``docs/data/claims.csv`` (columns
``claim``, ``value`` as printed, ``unit``, ``made``: ``recomputed`` by
`tests/test_readme_claims.py` or ``measured``, a record not rerun, and ``page``: the pages that
show it, space-separated), written between two markers on one line::

    <!-- value: NAME -->14.02<!-- end value -->

The script owns the text between them (the claim's value as written in the CSV). A NAME the CSV
does not know, a marker without its end on its line, and a claim whose ``page`` is not exactly
the set of pages that show it are errors. `tests/test_results_pages.py` runs `--check`, so a
page that disagrees with its CSV fails the tests.

The data, and where each CSV came from:

- ``runs/general/generalise.csv``: written by ``uavmec study generalise`` (full precision);
  block ``generalise`` in docs/general.md.
- ``docs/data/compare-default.csv``: the default ``uavmec study compare`` (main group), as its
  table printed it. Its ``runs.csv`` was not committed, so the CSV was extracted from the
  table of README.md / docs/results.md as it stood on 2026-12-22 (re-measured in the commit of
  issue 21, 2026-12-22): recorded on the 2-core development machine, 2 workers, 1 min 48 s.
  Column ``made`` says how each row's plans were made (`MADE`; set by hand from the method).
  Blocks ``compare-default`` (docs/results.md) and ``headline`` (README.md).
- ``docs/data/compare-from-scratch.csv``: ``uavmec study compare --group from-scratch`` as
  measured when those learners were part of the default compare (30 episodes or 6000 steps per
  cell, 2 workers, 30 min 26 s with a test suite beside it), extracted from docs/results.md's
  table as it stood on 2026-12-22 (measured 2026-12-17 or later, the commit that added the
  bound's gap): recorded on the 2-core development machine. Block ``compare-from-scratch``.
- ``docs/data/bound-paper.csv``: the lower bound on the paper scenario against SCA/BCD and
  shared-hover (``python benchmarks/bench_bound.py``), extracted from docs/bound.md's table on
  2026-12-22. Deterministic: `tests/test_readme_claims.py` recomputes every cell. Block
  ``bound-paper``.
- ``docs/data/sca-random-layouts.csv``: SCA/BCD's cost after optimisation and its start on the
  10 seeded random layouts, extracted from docs/sca.md's table on 2026-12-22 (recorded on the
  2-core development machine; the starts are recomputed by `tests/test_readme_claims.py`, the
  costs, 8-24 s a solve, are not). Block ``sca-random-layouts``.
- ``docs/data/sca-paper.csv`` and ``docs/data/sca-paper-timings.csv``: SCA/BCD on the paper
  scenario (``python benchmarks/bench_sca.py [--scheme tdma]``), extracted from docs/sca.md's
  table on 2026-12-22 (timings measured 2026-12-22 on the 2-core development machine, a second
  job on the other core). The first CSV is deterministic and recomputed by
  `tests/test_readme_claims.py`; the timings are a measurement, not rerun. Block ``sca-paper``.
- ``runs/summary.csv`` (``python runs/summarize_runs.py``), the runs' ``greedy.csv`` and
  ``greedy_plan.csv``: the shipped DDPG runs; blocks ``ddpg-shielded`` and ``ddpg-paper-agent``
  in docs/drl.md. Beside them ``docs/data/ddpg-polished.csv``, SCA/BCD's polish of each shielded
  run's greedy plan (cost, rounds, time, and whether it beat SCA/BCD's result of that time from
  its heuristic start: 15.45 NOMA, 31.15 TDMA), extracted from docs/drl.md's table on 2026-12-22
  (measured 2026-12-19 or later, on the 2-core development machine with other jobs on it), and
  ``docs/data/references.csv``, the deterministic methods the tables cite (all-local,
  fly-and-serve, shared-hover, SCA/BCD on the paper scenario), recomputed by
  `tests/test_readme_claims.py`.

- ``docs/data/claims.csv``: the numbers of the sentences of docs/scenarios.md, baselines.md,
  sca.md, bound.md, drl.md, results.md, benchmarks.md and general.md that no other data file
  holds, extracted from those sentences on 2026-12-22 (`tests/test_readme_claims.py` checks the
  ``recomputed`` ones). The ``recomputed`` ones are deterministic (the heuristics,
  SCA/BCD and the bound on the paper scenario, the propulsion model, the figures' all-local
  points); the ``measured`` ones are SCA/BCD's polishes of a given start (cost after 20 rounds,
  its seconds, the tail kept), as the sentence recorded them (not rerun). Added on 2026-12-22
  from the sentences, each from the commit that first wrote it (``git log -S``):
  ``sca-noma-cost-from-shared-hover`` (15.45) and ``sca-noma-rounds-from-shared-hover`` (20),
  SCA/BCD on the paper scenario in NOMA from shared-hover before the serial start (``python
  benchmarks/bench_sca.py``; the README's SCA/BCD table before commit 542e293, measured);
  ``compare-default-wall`` (the default compare's wall time, commit ae27157, measured);
  ``general-tdma-tail-over-sca`` (commit 9d46b17, from that compare's ``runs.csv``, not
  committed; measured); ``fig4-sca-*`` and ``fig6-sca-*`` (``uavmec study weights`` and
  ``uavmec study data-size`` at the default preset, commit 6b3263e, 2026-12-13, before the
  serial start) and ``fig4-ddpg-*``, ``fig6-ddpg-*`` (the same studies redone under the safety
  layer, commit 01e7504, 2026-12-17): measured, their ``results/`` not committed;
  ``loiter-k10-energy-*`` (commit 01b6fc4; the loitering heuristics on random layout 0 with ten
  users, NOMA), recomputed.
  Added on 2026-12-22 for docs/results.md, all measured (their ``runs.csv`` and ``results/``
  not committed), each from the commit that first wrote it: of the from-scratch compare
  (``docs/data/compare-from-scratch.csv``'s run, commit 04e1665) ``scratch-compare-wall``,
  ``scratch-sb3-cell-minutes``, ``scratch-ddpg-noma-per-layout`` and the paper layout's cells
  ``scratch-ddpg-sca-paper-noma-cost`` and ``scratch-sca-paper-noma-cost``; ``security-*``
  (``uavmec study security --study results/compare`` on its plans, commit 04e1665;
  ``security-secure-plans-insecure`` first in commit 6b3263e); ``shaping-*`` and
  ``unshaped-ddpg-paper-*`` (that compare against ``results/compare-unshaped``, the run before
  with the shaping off, commit 04e1665); ``scratch-*-gap-old-bound`` (its ``runs.csv`` through
  ``with_lower_bounds`` with the bound before step A3', commit 01e7504); ``paired-*``
  (``studies.paired`` on the same ``runs.csv``, commit e53a7a8: layouts where one method is
  cheaper, mean paired differences with their 95 % intervals, probabilities of improvement,
  intervals of norm.); of the figures' studies (default preset, 2 workers, 2-core machine)
  ``figures-wall-times`` and ``fig3-*`` (``uavmec study convergence``, commit 01e7504),
  ``paper-budget-cell-minutes`` (commit 6b3263e), ``fig7-sca-*`` (``uavmec study secrecy``,
  commit 6b3263e, before the serial start), ``fig5-sca-climb-m`` (``uavmec study trajectory``,
  the same commit) and ``fig7-ddpg-range`` (``uavmec study secrecy`` under the layer, commit
  73ba0fc), ``scale-*`` (``uavmec study scale``: ``scale-sca-costs``,
  ``scale-loiter-10kj-energy`` and ``scale-sca-20-30kj-cost`` commit 01b6fc4,
  ``scale-sca-15kj-cost`` commit 6b3263e, the rest commit 73ba0fc, under the layer, with the
  bound before the per-order bound of K = 6-8).
  For docs/drl.md, measured, from the commit that first wrote each: ``layer-*`` (the table
  "Learning under the layer", NOMA seed 0, 60 episodes a choice, commit 79e72ee;
  ``layer-tail-charge-delay-slots``, the paper-budget runs' tail charge, commit 04e1665);
  ``shaped-noma-seed2-polished-before`` and ``shaped-tdma-seed1-polished-before`` (the shaped
  runs' polishes before collision avoidance held along each slot's whole flight, commits 63e286e
  and 03a7b33; the polishes after it are ``docs/data/ddpg-shaped-polished.csv``'s);
  ``bench-before-*`` and ``bench-split-*`` (``python benchmarks/bench_ddpg.py --threads 1
  --repeat 1 --steps 1000`` after ``drl/`` was split and the layer added, commit b183c9c; the
  layer's calls also on docs/benchmarks.md); ``bench-old-*`` (``python benchmarks/bench_ddpg.py``
  before the split and the layer, Intel Xeon with AVX-512, commit 0cd2462; the rows that
  docs/benchmarks.md repeats first there in commit d9bf6b3); ``bench-critic-grad-flops-pct``
  (commit 24ecb38) and ``bench-subnormal-slowdown`` (commit 0cd2462). The latest benchmark's
  numbers are read from its output, ``runs/bench_ddpg.txt`` (`DERIVED`, ``bench-*``).
  For docs/benchmarks.md, measured on the 2-core development machine unless said: ``bench-model-*``
  (``python benchmarks/bench_model.py``, commit d9bf6b3; the numpy call's cost and the fused
  step, commit 94ee9aa), ``bench-old-greedy-us-summary`` (commit d9bf6b3),
  ``bench-layer-call-loaded-us`` (commit 04e1665), ``bench-general-*`` (``python
  benchmarks/bench_general.py``, commit 9d46b17), ``bench-studies-*`` (``python
  benchmarks/bench_studies.py``, commit d9bf6b3), ``bound-paper-time`` (``python
  benchmarks/bench_bound.py``, commit ae27157; also on docs/bound.md); its SCA/BCD rows are
  ``docs/data/sca-paper-timings.csv``'s and its 16-environment rows ``runs/bench_ddpg.txt``'s
  (`DERIVED`). For docs/bound.md, measured: ``bound-k6-*``, ``bound-k8-random0*``,
  ``bound-k6-k8-time-s``, ``bound-k10-random0`` and ``bound-k10-time-s`` (random layout 0,
  commit 826b531), ``bound-k12-time-s``, ``bound-k14-time-s``, ``bound-relaxed-k100-*`` and
  ``bound-k10-grid-m`` (commit 3eb0cb7), ``bound-relaxed-ratio-*`` and ``bound-k8-time-s``
  (``python benchmarks/bench_bound.py --scaling``, commit 3ef7c2b), ``bound-other-relaxations-pct``
  (docs/lower-bound.md's measurement, commit 04e1665). For docs/sca.md, measured:
  ``sca-serial-start-bound-s``, ``sca-paper-rest-s``, ``sca-random-noma-old-costs`` (SCA/BCD on
  the random layouts before the serial start), ``sca-random-*-time-s`` (commit 542e293);
  ``sca-compile-*``, ``sca-fallback-fails``, ``sca-default-fails``, ``sca-window-*`` (commit
  382e287); ``sca-profile-*`` (the profile ``bench_sca.py`` prints), ``sca-coarse-*`` (commit
  49c413c; ``sca-profile-bound-s`` commit bb63aad); ``bound-paper-noma-time-*`` (commit aca765f's
  measurement, written in bb63aad), ``sca-starts-*-s`` (``python benchmarks/bench_sca_starts.py
  --against 93313da``, re-measured after the bound's speed-up, commit bb63aad),
  ``sca-starts-before-solves`` (the same, commit 49c413c), ``sca-warm-start-*`` and
  ``sca-new-solver-inaccurate`` (commit bb63aad).
  For docs/general.md, measured (their runs, ``runs.csv`` and logs not committed):
  ``layer-secrecy-*`` (the layer's secrecy passes, commit d54e1f6); ``clone-*`` (the cloning
  choices on NOMA, commit 9d46b17; ``clone-tdma-lr-1e-4`` commit a328f91); ``rl-general-*``,
  ``rl-clone-*``, ``rl-finetune-*`` (``uavmec general finetune`` and DDPG from scratch on the 10
  validation layouts, commit 9d46b17) and ``rl-td3bc-*`` (with ``clone_alpha``, commit 20a359f);
  ``generalise-wall`` and the failures of ``uavmec study generalise`` that
  ``runs/general/generalise.csv`` does not hold (``general-tdma-failed-*``,
  ``general-noma-worst-least``, ``general-noma-worst-*slots``, ``general-tdma-elsewhere``,
  commit 9d46b17; ``general-tdma-random0-*``, commit 5e4af45).
- ``docs/data/ddpg-shaped-polished.csv``: the cost of each shaped run's committed
  ``runs/shaped/*/polished_plan.csv`` (``uavmec optimize --start .../best_greedy_plan.csv``),
  extracted from docs/drl.md's table on 2026-12-22 and recomputed (the plan judged again) by
  `tests/test_readme_claims.py`. Block ``ddpg-shaped`` in docs/drl.md, with the runs' own
  ``greedy.csv`` (best checkpoint, last policy) and the unshaped runs' (``runs/summary.csv``).
- `DERIVED`: the inline values that a committed CSV above already holds (the default compare's
  and the from-scratch compare's rows, the bound's table, ``runs/general/generalise.csv``'s
  training times, the shipped and shaped runs' ``greedy.csv`` / ``greedy_plan.csv`` /
  ``runs/summary.csv``, the recorded polishes, ``docs/data/sca-paper.csv``), read from it as
  the blocks are; a ratio or mean of them is computed here. Also read so: the paper agent's
  training times and steps (``runs/summary.csv``) and its last 100 episodes' mean cost, the
  shipped and shaped runs' 25-episode means of cost and tail slots and training minutes
  (``runs/*/log.csv``), and the latest DDPG benchmark (``runs/bench_ddpg.txt``, the output of
  ``python benchmarks/bench_ddpg.py --threads 1``).

The recorded CSVs hold numbers as the page printed them (their digits are the record's
precision); the blocks print them with the same formats.
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import sys
import textwrap
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "docs" / "data"
PAGES = (ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")))
BEGIN = re.compile(r"<!-- generated: (?P<name>[\w-]+) \(python docs/make_results\.py\) -->\n")
END = "<!-- end generated -->"

# How a row's plans were made (compare CSVs' column `made`): what reproduces where.
MADE = {
    "heuristic": "deterministic, the same on any CPU to the printed digits",
    "sca": (
        "deterministic to 1e-3 relative on another CPU (SCA/BCD's accept and reject decisions "
        "follow the last bit of libm's exp and log)"
    ),
    "shipped-ddpg": (
        "DDPG policies stored in `runs/`, trained once at the paper's budget of 1000 episodes on "
        "the 2-core development machine, one thread each: their rollouts reproduce on another "
        "CPU to 1e-3, training them again does not"
    ),
    "shipped-general": (
        "the general policies stored in `runs/general/`, cloned once from SCA/BCD's plans on 184 "
        "(NOMA) and 130 (TDMA) layouts on the 2-core development machine: their rollouts "
        "reproduce on another CPU to 1e-3, training them again does not"
    ),
    "in-cell": (
        "**trained inside the cell** at the preset's budget (30 episodes, or 6000 steps for the "
        "SB3 peers) on the 2-core development machine: **not reproducible across CPUs** (a "
        "last-bit difference of the kernels makes another policy), held only to a second run "
        "on the same machine"
    ),
}


def read_rows(path: Path) -> list[dict[str, str]]:
    """The rows of a CSV as strings, as written."""
    with path.open(newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def _wrap(text: str, indent: str = "") -> str:
    """`text` as the pages wrap their prose: lines of at most 100 characters."""
    # No break inside a code span: its spaces are held as NUL until the text is wrapped.
    held = re.sub(r"`[^`]*`", lambda span: span[0].replace(" ", "\0"), text)
    wrapped = textwrap.fill(
        held, 100, subsequent_indent=indent, break_long_words=False, break_on_hyphens=False
    )
    return wrapped.replace("\0", " ")


def _table(lead: str, lines: list[str]) -> str:
    """A block: the line that names its data, then the table's lines."""
    return _wrap(lead) + "\n\n" + "\n".join(lines)


def _row(cells: list[str]) -> str:
    """A table row; an empty cell is printed as one space."""
    return "|" + "|".join(f" {cell} " if cell else " " for cell in cells) + "|"


def _relative(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


# --- the compare tables (the format of `studies.tables.format_table`) ---------------------------
def _g(text: str, digits: int) -> str:
    return f"{float(text):.{digits}g}"


def compare_table(rows: list[dict[str, str]]) -> str:
    """The fixed-width table `uavmec study compare` prints, from a compare CSV."""
    width = max([14, *(len(row["method"]) for row in rows)])
    lines = [
        f"{'method':<{width}} {'scheme':<6} {'runs':>4} {'feasible':>8} {'cost mean':>10} "
        f"{'95% CI':>21} {'x best':>7} {'delay s':>9} {'energy J':>9} {'viol.':>6} "
        f"{'solve s':>9} {'gap':>7} {'norm.':>7} {'wins':>6}"
    ]
    for row in rows:
        ci = f"[{_g(row['cost_ci95_low'], 4)}, {_g(row['cost_ci95_high'], 4)}]"
        gap = row["gap_to_bound_pct"]
        gap_text = f" {'-':>7}" if gap == "" else f" {float(gap):>6.1f}%"
        wins = f"{row['wins']}/{row['runs']}"
        lines.append(
            f"{row['method']:<{width}} {row['scheme']:<6} {row['runs']:>4} "
            f"{row['feasible_runs']:>8} {_g(row['cost_mean'], 4):>10} {ci:>21} "
            f"{_g(row['cost_ratio_to_best'], 3):>7} {_g(row['delay_s_mean'], 4):>9} "
            f"{_g(row['energy_J_mean'], 4):>9} {_g(row['violation_slots_mean'], 3):>6} "
            f"{_g(row['solve_time_s_mean'], 3):>9}{gap_text} "
            f"{_g(row['norm_ratio_mean'], 3):>7} {wins:>6}"
        )
    return "\n".join(lines)


def _provenance(rows: list[dict[str, str]], path: Path) -> str:
    """Which rows were made how (`MADE`), one bullet per kind, in the table's order."""
    kinds: dict[str, list[str]] = {}
    for row in rows:
        methods = kinds.setdefault(row["made"], [])
        if row["method"] not in methods:
            methods.append(row["method"])
    bullets = [
        _wrap("- " + ", ".join(f"`{method}`" for method in methods) + f": {MADE[kind]}.", "  ")
        for kind, methods in kinds.items()
    ]
    lead = _wrap(
        f"Data: `{_relative(path)}`, recorded on the 2-core development machine (every "
        "`solve s` is a timing of that machine; for the shipped learners it is their one-off "
        "training time). How each row was made:"
    )
    return lead + "\n\n" + "\n".join(bullets)


def compare_block(name: str) -> str:
    path = DATA / f"{name}.csv"
    rows = read_rows(path)
    return f"```\n{compare_table(rows)}\n```\n\n{_provenance(rows, path)}"


# --- docs/general.md: the generalisation study ---------------------------------------------------
GENERALISE = ROOT / "runs" / "general" / "generalise.csv"


def _seconds(value: float) -> str:
    return f"{value:.2f} s" if value < 1.0 else f"{value:.1f} s"


def _share(value: float) -> str:
    percent = 100.0 * value
    return f"{percent:.1f} %" if percent < 10.0 else f"{percent:.0f} %"


def generalise_block() -> str:
    """The table of `uavmec study generalise` (every method but the reference, SCA/BCD)."""
    rows = [row for row in read_rows(GENERALISE) if row["method"] != "sca"]
    order = {"general": 0, "general+sca": 1, "shared-hover": 2}
    rows.sort(key=lambda row: (row["scheme"] != "noma", order[row["method"]]))
    lines = [
        "| method | scheme | feasible | cost / SCA/BCD mean | median | worst | at or below "
        "SCA/BCD | below shared-hover | time to a plan | / SCA/BCD's | one decision |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        mean = float(row["cost_over_sca_mean"])
        mean_text = f"**{mean:.3f}**" if mean < 1.0 else f"{mean:.3f}"
        hover = "" if row["method"] == "shared-hover" else f"{float(row['below_shared_hover']):.0%}"
        decision = row["decision_time_us_mean"]
        cells = [
            f"`{row['method']}`",
            row["scheme"].upper(),
            f"{row['feasible_runs']}/{row['layouts']}",
            mean_text,
            f"{float(row['cost_over_sca_median']):.3f}",
            f"{float(row['cost_over_sca_max']):.3f}",
            f"{float(row['at_or_below_sca']):.0%}".replace("%", " %"),
            hover.replace("%", " %"),
            _seconds(float(row["solve_time_s_mean"])),
            _share(float(row["time_over_sca_mean"])),
            "" if row["method"] != "general" or not decision else f"{float(decision):.0f} us",
        ]
        lines.append(_row(cells))
    return _table(f"Data: `{_relative(GENERALISE)}`.", lines)


# --- docs/bound.md and docs/sca.md: deterministic tables, recorded -------------------------------
def bound_block() -> str:
    path = DATA / "bound-paper.csv"
    lines = [
        "| scheme | bound | delay part | energy part | SCA/BCD | gap | shared-hover | gap |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in read_rows(path):
        lines.append(
            f"| {row['scheme'].upper()} | {row['bound']} | {row['delay_part']} | "
            f"{row['energy_part']} | {row['sca_cost']} | {row['sca_gap_pct']}% | "
            f"{row['shared_hover_cost']} | {row['shared_hover_gap_pct']}% |"
        )
    return _table(f"Data: `{_relative(path)}`.", lines)


def sca_random_block() -> str:
    path = DATA / "sca-random-layouts.csv"
    rows = read_rows(path)
    seeds = sorted({int(row["seed"]) for row in rows})
    lines = [
        "| seed | " + " | ".join(str(seed) for seed in seeds) + " |",
        "|---" * (len(seeds) + 1) + "|",
    ]
    for scheme in dict.fromkeys(row["scheme"] for row in rows):
        by_seed = {int(row["seed"]): row for row in rows if row["scheme"] == scheme}
        cells = [f"{by_seed[seed]['cost']} ({by_seed[seed]['start_cost']})" for seed in seeds]
        lines.append(f"| {scheme.upper()} | " + " | ".join(cells) + " |")
    return _table(f"Data: `{_relative(path)}`.", lines)


# --- docs/drl.md: the shipped DDPG runs (runs/summary.csv) ---------------------------------------
SUMMARY = ROOT / "runs" / "summary.csv"
RUN_ORDER = ("noma-seed0", "tdma-seed0", "noma-seed1", "tdma-seed1", "noma-seed2", "tdma-seed2")
VIOLATION_NAMES = {
    "speed": "speed",
    "altitude": "altitude",
    "collision": "collision",
    "uav_cpu": "UAV CPU",
    "uav_energy": "UAV energy",
    "power": "power",
    "frequency": "frequency",
}


def _references() -> dict[tuple[str, str], dict[str, str]]:
    return {(row["method"], row["scheme"]): row for row in read_rows(DATA / "references.csv")}


def _run_label(row: dict[str, str]) -> str:
    return f"DDPG {row['scheme'].upper()}, seed {row['seed']}"


def _best_greedy(run_dir: Path) -> tuple[float, int]:
    """The cheapest greedy checkpoint with no violation and no data left: (cost, episode)."""
    best = None
    for row in read_rows(run_dir / "greedy.csv"):
        broken = sum(int(row[key]) for key in row if key.startswith("violations_"))
        done = broken == 0 and float(row["unfinished_bits"]) == 0.0
        if done and (best is None or float(row["cost"]) < best[0]):
            best = (float(row["cost"]), int(row["episode"]))
    return best


def _tail_slots(run_dir: Path) -> int:
    """The slots of the greedy plan after the UAV's mission (finished locally)."""
    return sum(row["uav_serving"] == "0" for row in read_rows(run_dir / "greedy_plan.csv"))


def ddpg_shielded_block() -> str:
    """The shielded runs at the paper's budget: their final greedy policy (runs/summary.csv),
    the best greedy checkpoint (greedy.csv), SCA/BCD's polish of the plan (recorded)."""
    summary = {row["run"]: row for row in read_rows(SUMMARY)}
    polished = {row["run"]: row for row in read_rows(DATA / "ddpg-polished.csv")}
    references = _references()
    lines = [
        "| run | cost U_c | feasible | slots | best greedy checkpoint | polished by SCA/BCD "
        "(`uavmec optimize --start runs/ddpg-S-seed0/greedy_plan.csv`) | references |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in (f"ddpg-{run}" for run in RUN_ORDER):
        row, polish, run_dir = summary[name], polished[name], ROOT / "runs" / name
        slots, tail = row["num_slots"], _tail_slots(run_dir)
        slots_text = f"{slots} ({tail} of them a local tail)" if 2 * tail > int(slots) else slots
        best_cost, best_episode = _best_greedy(run_dir)
        rounds = f"{polish['rounds']} rounds" + (
            ", converged" if polish["converged"] == "yes" else ""
        )
        cost = polish["polished_cost"]
        cost = f"**{cost}**" if polish["below_sca_of_that_time"] == "yes" else cost
        reference = ""
        if row["seed"] == "0":
            hover = references["shared-hover", row["scheme"]]["cost"]
            sca = references["sca", row["scheme"]]["cost"]
            reference = f"shared-hover {hover}, SCA/BCD {sca}"
        cells = [
            _run_label(row),
            f"{float(row['cost']):.2f}",
            "yes" if row["feasible"] == "True" else "no",
            slots_text,
            f"{best_cost:.2f} (episode {best_episode})",
            f"{cost} ({rounds}, {polish['seconds']} s)",
            reference,
        ]
        lines.append(_row(cells))
    lead = (
        f"Data: `{_relative(SUMMARY)}`, the runs' `greedy.csv` and `greedy_plan.csv`; the polishes "
        f"`{_relative(DATA / 'ddpg-polished.csv')}` (recorded on the 2-core development machine, "
        f"with other jobs on it), the references `{_relative(DATA / 'references.csv')}`."
    )
    return _table(lead, lines)


def ddpg_paper_agent_block() -> str:
    """The paper's unshielded agent at its budget (runs/summary.csv) beside two references."""
    summary = {row["run"]: row for row in read_rows(SUMMARY)}
    references = _references()
    lines = [
        "| run | cost U_c | unfinished | secrecy violations | other violations | slots "
        "| feasible |",
        "|---|---|---|---|---|---|---|",
    ]
    for run in RUN_ORDER[0::2] + RUN_ORDER[1::2]:
        row = summary[f"paper-agent/ddpg-{run}"]
        bits = float(row["unfinished_bits"])
        secrecy = int(row["violations_secrecy"])
        other = [
            f"{label}, {row[f'violations_{key}']} slot"
            + ("s" if int(row[f"violations_{key}"]) > 1 else "")
            for key, label in VIOLATION_NAMES.items()
            if int(row[f"violations_{key}"]) > 0
        ]
        cells = [
            _run_label(row),
            f"{float(row['cost']):.2f}",
            "0" if bits == 0.0 else f"{bits / 1e6:.1f} Mbit",
            f"{secrecy} slots" if secrecy else "",
            "; ".join(other),
            row["num_slots"],
            "yes" if row["feasible"] == "True" else "no",
        ]
        lines.append(_row(cells))
    local = references["local", "none"]
    noma, tdma = references["fly-and-serve", "noma"], references["fly-and-serve", "tdma"]
    lines += [
        f"| all-local | {local['cost']} | 0 | | | {local['slots']} | yes |",
        f"| fly-and-serve, NOMA / TDMA | {noma['cost']} / {tdma['cost']} | 0 | | | "
        f"{noma['slots']} / {tdma['slots']} | yes |",
    ]
    return _table(
        f"Data: `{_relative(SUMMARY)}`; the references `{_relative(DATA / 'references.csv')}`.",
        lines,
    )


SHAPED = ROOT / "runs" / "shaped"


def _last_greedy(run_dir: Path) -> dict[str, str]:
    """The greedy episode of the run's last checkpoint (its last policy)."""
    return read_rows(run_dir / "greedy.csv")[-1]


def _best_greedy_steps(run_dir: Path) -> int:
    """The slots of the best greedy checkpoint's plan (`greedy.csv`'s ``steps``)."""
    _, episode = _best_greedy(run_dir)
    (row,) = [row for row in read_rows(run_dir / "greedy.csv") if int(row["episode"]) == episode]
    return int(row["steps"])


def ddpg_shaped_block() -> str:
    """The shaped runs at the paper's budget (runs/shaped/): best checkpoint and last policy from
    their greedy.csv, the polish recorded, beside the unshaped run of the same seed."""
    polished = {row["run"]: row for row in read_rows(DATA / "ddpg-shaped-polished.csv")}
    summary = {row["run"]: row for row in read_rows(SUMMARY)}
    lines = [
        "| run | best checkpoint (episode, slots) | last policy | polished "
        "| unshaped best / last |",
        "|---|---|---|---|---|",
    ]
    for run in sorted(RUN_ORDER, key=lambda run: (run.startswith("tdma"), run)):
        shaped, unshaped = SHAPED / f"ddpg-{run}", ROOT / "runs" / f"ddpg-{run}"
        scheme, seed = run.split("-")
        best, episode = _best_greedy(shaped)
        unshaped_best, _ = _best_greedy(unshaped)
        cells = [
            f"{scheme.upper()} {seed.replace('seed', 'seed ')}",
            f"{best:.2f} ({episode}, {_best_greedy_steps(shaped)})",
            f"{float(_last_greedy(shaped)['cost']):.2f}",
            polished[f"ddpg-{run}"]["polished_cost"],
            f"{unshaped_best:.2f} / {float(summary[f'ddpg-{run}']['cost']):.2f}",
        ]
        lines.append(_row(cells))
    lead = (
        f"Data: `{_relative(SHAPED)}/*/greedy.csv` (the best checkpoint and the last policy), the "
        f"polishes `{_relative(DATA / 'ddpg-shaped-polished.csv')}` (the cost of each run's "
        f"`polished_plan.csv`), the unshaped runs `{_relative(SUMMARY)}` and their `greedy.csv`."
    )
    return _table(lead, lines)


def sca_paper_block() -> str:
    """SCA/BCD on the paper scenario: its result (deterministic) and its timings (recorded)."""
    result = {row["scheme"]: row for row in read_rows(DATA / "sca-paper.csv")}
    schemes = list(result)
    (local,) = {row["local_cost"] for row in result.values()}
    cost = [
        f"{row['cost']} ({row['start_cost']} {row['start']}, {row['change_pct']}%)"
        for row in result.values()
    ]
    rounds = [f"{row['rounds']}, {row['solves']} ({row['stop']})" for row in result.values()]
    lines = [
        "| paper scenario | " + " | ".join(scheme.upper() for scheme in schemes) + " |",
        "|---" * (len(schemes) + 1) + "|",
        _row([f"cost U_c (start, all-local {local})", *cost]),
        _row(["rounds, subproblem solves", *rounds]),
    ]
    for row in read_rows(DATA / "sca-paper-timings.csv"):
        lines.append(_row([row["quantity"], *(row[scheme] for scheme in schemes)]))
    lead = (
        f"Data: `{_relative(DATA / 'sca-paper.csv')}` (the first two rows), "
        f"`{_relative(DATA / 'sca-paper-timings.csv')}` (the times, recorded)."
    )
    return _table(lead, lines)


# --- inline values read from the data files (beside claims.csv's) -------------------------------
# A number of a sentence that a committed CSV already holds is read from it here, not copied into
# docs/data/claims.csv: `DERIVED` maps its NAME (the same markers as a claim's) to the function
# that prints it. A NAME both here and in claims.csv, and one no page shows, are errors.
def _cell(path: Path, column: str, **where: str) -> str:
    """The one row of the CSV at `path` whose columns are `where`: its `column`, as written."""
    (row,) = [row for row in read_rows(path) if all(row[k] == v for k, v in where.items())]
    return row[column]


def _compare(name: str, method: str, scheme: str, column: str) -> float:
    return float(_cell(DATA / f"{name}.csv", column, method=method, scheme=scheme))


def _claim(name: str) -> float:
    return float(claims()[name]["value"])


def _range(values, digits: int = 0) -> str:
    """``low-high`` of `values`, each to `digits` decimals (one number if they print the same)."""
    low, high = (f"{value:.{digits}f}" for value in (min(values), max(values)))
    return low if low == high else f"{low}-{high}"


def _above(cost: float, reference: float) -> float:
    """How far `cost` is above `reference`, in percent."""
    return 100.0 * (cost / reference - 1.0)


def _polished(scheme: str) -> list[float]:
    """SCA/BCD's polish of the shipped shielded runs of `scheme`, seeds 0, 1, 2 (recorded)."""
    rows = {row["run"]: row for row in read_rows(DATA / "ddpg-polished.csv")}
    return [float(rows[f"ddpg-{scheme}-seed{seed}"]["polished_cost"]) for seed in range(3)]


def _shaped_best(scheme: str) -> list[float]:
    return [_best_greedy(SHAPED / f"ddpg-{scheme}-seed{seed}")[0] for seed in range(3)]


def _unshaped_best(scheme: str, by_episode: int | None = None, seed: int | None = None):
    """The unshaped shipped runs' best greedy checkpoints (seeds 0-2, or `seed`), at most
    `by_episode`."""
    costs = []
    for each in range(3) if seed is None else (seed,):
        rows = read_rows(ROOT / "runs" / f"ddpg-{scheme}-seed{each}" / "greedy.csv")
        done = [
            float(row["cost"])
            for row in rows
            if (by_episode is None or int(row["episode"]) <= by_episode)
            and float(row["unfinished_bits"]) == 0.0
            and not any(int(row[key]) for key in row if key.startswith("violations_"))
        ]
        costs.append(min(done))
    return costs


def _mean(values) -> float:
    return sum(values) / len(values)


def _summary_costs(scheme: str) -> list[float]:
    rows = {row["run"]: row for row in read_rows(SUMMARY)}
    return [float(rows[f"ddpg-{scheme}-seed{seed}"]["cost"]) for seed in range(3)]


def _shaped_last() -> list[dict[str, str]]:
    return [_last_greedy(SHAPED / f"ddpg-{run}") for run in RUN_ORDER]


def _plan_slots(run: str) -> int:
    """The slots of a shaped run's last greedy plan (`greedy_plan.csv`: a row per slot and one
    for the final position)."""
    return len(read_rows(SHAPED / f"ddpg-{run}" / "greedy_plan.csv")) - 1


def _paper_agent_finished(scheme: str, seeds=range(3)) -> list[float]:
    """The cheapest greedy checkpoint of each unshielded run that finished every task (whatever
    it broke; runs/paper-agent/*/greedy.csv)."""
    costs = []
    for seed in seeds:
        rows = read_rows(ROOT / "runs" / "paper-agent" / f"ddpg-{scheme}-seed{seed}" / "greedy.csv")
        costs.append(min(float(r["cost"]) for r in rows if float(r["unfinished_bits"]) == 0.0))
    return costs


def _bound(scheme: str) -> float:
    return float(_cell(DATA / "bound-paper.csv", "bound", scheme=scheme))


def _generalise(method: str, scheme: str, column: str) -> float:
    return float(_cell(GENERALISE, column, method=method, scheme=scheme))


def _scratch(method: str, scheme: str, column: str) -> float:
    return _compare("compare-from-scratch", method, scheme, column)


def _scratch_ci(method: str, scheme: str) -> str:
    """A from-scratch row's 95 % interval of the mean cost, as its table prints it."""
    low, high = (_scratch(method, scheme, f"cost_ci95_{end}") for end in ("low", "high"))
    return f"[{_g(str(low), 4)}, {_g(str(high), 4)}]"


def _scratch_wins(method: str) -> str:
    """A from-scratch method's wins in both schemes: ``3/3 in both`` where they agree."""
    wins = {
        scheme: _cell(DATA / "compare-from-scratch.csv", "wins", method=method, scheme=scheme)
        + "/"
        + _cell(DATA / "compare-from-scratch.csv", "runs", method=method, scheme=scheme)
        for scheme in ("noma", "tdma")
    }
    if wins["noma"] == wins["tdma"]:
        return f"{wins['noma']} in both"
    return f"{wins['noma']} in NOMA, {wins['tdma']} in TDMA"


def _reference(method: str, scheme: str) -> float:
    return float(_references()[method, scheme]["cost"])


def _last_episodes_mean(run: str, episodes: int = 100) -> float:
    """The mean training cost of a run's last `episodes` episodes (its `log.csv`)."""
    rows = read_rows(ROOT / "runs" / run / "log.csv")[-episodes:]
    return _mean([float(row["cost"]) for row in rows])


def _summary_cell(run: str, column: str) -> str:
    return _cell(SUMMARY, column, run=run)


def _summary_cost(run: str) -> float:
    """A shipped shielded run's last policy's cost (runs/summary.csv)."""
    return float(_summary_cell(f"ddpg-{run}", "cost"))


def _shielded(seed_run: str) -> Path:
    return ROOT / "runs" / f"ddpg-{seed_run}"


def _best_gain(run: str) -> float:
    """How much cheaper a shipped shielded run's best greedy checkpoint is than its last policy."""
    return float(_summary_cell(f"ddpg-{run}", "cost")) - _best_greedy(_shielded(run))[0]


def _best_by(run_dir: Path, by_episode: int) -> float:
    """The cheapest greedy checkpoint with no violation and no data left, at most `by_episode`."""
    done = [
        float(row["cost"])
        for row in read_rows(run_dir / "greedy.csv")
        if int(row["episode"]) <= by_episode
        and float(row["unfinished_bits"]) == 0.0
        and not any(int(row[key]) for key in row if key.startswith("violations_"))
    ]
    return min(done)


def _greedy_at(run_dir: Path, episode: int) -> float:
    (row,) = [row for row in read_rows(run_dir / "greedy.csv") if int(row["episode"]) == episode]
    return float(row["cost"])


def _window_means(run_dir: Path, column: str, first: int, last: int) -> list[float]:
    """The means of `column` of the run's `log.csv` over the 25-episode windows of episodes
    `first` to `last` (1-based, each window starting at an episode 25 i + 1)."""
    values = [float(row[column]) for row in read_rows(run_dir / "log.csv")][first - 1 : last]
    return [_mean(values[start : start + 25]) for start in range(0, len(values), 25)]


def _shaped_polished(run: str) -> str:
    return _cell(DATA / "ddpg-shaped-polished.csv", "polished_cost", run=f"ddpg-{run}")


def _training_minutes(run_dir: Path) -> float:
    """A run's training time by its `log.csv` (the wall time of its last episode, resumes
    included)."""
    return float(read_rows(run_dir / "log.csv")[-1]["wall_time_s"]) / 60.0


def _paper_agent_column(column: str) -> list[float]:
    return [
        float(row[column]) for row in read_rows(SUMMARY) if row["run"].startswith("paper-agent/")
    ]


BENCH_DDPG = ROOT / "runs" / "bench_ddpg.txt"


def _bench(pattern: str, section: int = 1) -> str:
    """The number `pattern`'s group matches in `runs/bench_ddpg.txt`, as written there: in its
    head (`section` 0), its one-environment run (1) or its 16 environments (2)."""
    parts = re.split(r"^--- ", BENCH_DDPG.read_text(encoding="utf-8"), flags=re.MULTILINE)
    (match,) = re.findall(pattern, parts[section], flags=re.MULTILINE)
    return match


def _bench_whole(pattern: str, section: int = 1) -> str:
    """`_bench`'s number to the unit (a rate or a time in us)."""
    return f"{float(_bench(pattern, section)):.0f}"


def _timing(quantity: str) -> dict[str, str]:
    """A row of docs/data/sca-paper-timings.csv (whose `quantity` starts so): scheme -> cell."""
    (row,) = [
        row
        for row in read_rows(DATA / "sca-paper-timings.csv")
        if row["quantity"].startswith(quantity)
    ]
    return {scheme: row[scheme] for scheme in ("noma", "tdma")}


def _timing_numbers(quantity: str, pattern: str) -> list[str]:
    """`pattern`'s group in the timing row's NOMA and TDMA cells, as written."""
    return [re.search(pattern, cell)[1] for cell in _timing(quantity).values()]


def _claim_list(name: str) -> list[float]:
    return [float(value) for value in claims()[name]["value"].split(", ")]


def _random_layouts(scheme: str) -> list[dict[str, str]]:
    rows = [row for row in read_rows(DATA / "sca-random-layouts.csv") if row["scheme"] == scheme]
    return sorted(rows, key=lambda row: int(row["seed"]))


def _thousands(value: float) -> str:
    """A whole number as the pages print it, thousands apart by a space: ``17 137``."""
    return f"{value:,.0f}".replace(",", " ")


def _dataset(scheme: str) -> dict:
    """The general policy's dataset record (`runs/general/<scheme>/dataset.json`)."""
    return json.loads((ROOT / "runs" / "general" / scheme / "dataset.json").read_text("utf-8"))


def _clone_best(scheme: str) -> dict[str, str]:
    """The general policy's best validation row (`runs/general/<scheme>/log.csv`)."""
    rows = read_rows(ROOT / "runs" / "general" / scheme / "log.csv")
    return min(rows, key=lambda row: float(row["validation_cost_ratio"]))


def _both(method: str, column: str, make: Callable[[float], str]) -> str:
    """`column` of `method` in runs/general/generalise.csv, NOMA then TDMA, each made so."""
    return ", ".join(make(_generalise(method, scheme, column)) for scheme in ("noma", "tdma"))


def _percent(share: float) -> str:
    return f"{100.0 * share:.0f} %"


def _bench16_step_ms() -> float:
    """A step of all 16 environments without logging: the update and the collection."""
    return sum(
        float(_bench(pattern, 2))
        for pattern in (r"update ([\d.]+) ms", r"collect and store ([\d.]+) ms")
    )


DERIVED: dict[str, Callable[[], str]] = {
    # docs/results.md: the default compare (docs/data/compare-default.csv), its old-start
    # predecessor (compare-from-scratch.csv), the bound's table and the cloning times
    "compare-general-noma-cost": lambda: _g(
        f"{_compare('compare-default', 'general', 'noma', 'cost_mean')}", 3
    ),
    "compare-general-sca-noma-cost": lambda: _g(
        f"{_compare('compare-default', 'general+sca', 'noma', 'cost_mean')}", 3
    ),
    "compare-sca-noma-cost": lambda: _g(
        f"{_compare('compare-default', 'sca', 'noma', 'cost_mean')}", 3
    ),
    "compare-general-noma-time": lambda: _g(
        f"{_compare('compare-default', 'general', 'noma', 'solve_time_s_mean')}", 2
    ),
    "compare-general-sca-noma-time": lambda: _g(
        f"{_compare('compare-default', 'general+sca', 'noma', 'solve_time_s_mean')}", 2
    ),
    "compare-sca-noma-time": lambda: _g(
        f"{_compare('compare-default', 'sca', 'noma', 'solve_time_s_mean')}", 2
    ),
    "compare-general-sca-tdma-wins": lambda: (
        _cell(DATA / "compare-default.csv", "wins", method="general+sca", scheme="tdma") + "/3"
    ),
    "compare-sca-starts-time-ratio": lambda: _range(
        [
            _compare("compare-default", "sca-starts", scheme, "solve_time_s_mean")
            / _compare("compare-default", "sca", scheme, "solve_time_s_mean")
            for scheme in ("noma", "tdma")
        ],
        1,
    ),
    "compare-sca-noma-gap": lambda: (
        f"{_compare('compare-default', 'sca', 'noma', 'gap_to_bound_pct'):.1f}"
    ),
    "compare-sca-tdma-gap": lambda: (
        f"{_compare('compare-default', 'sca', 'tdma', 'gap_to_bound_pct'):.1f}"
    ),
    "bound-sca-noma-gap": lambda: _cell(DATA / "bound-paper.csv", "sca_gap_pct", scheme="noma"),
    "bound-sca-tdma-gap": lambda: _cell(DATA / "bound-paper.csv", "sca_gap_pct", scheme="tdma"),
    "general-noma-training-s": lambda: f"{_generalise('general', 'noma', 'training_time_s'):.0f}",
    "general-tdma-training-s": lambda: f"{_generalise('general', 'tdma', 'training_time_s'):.0f}",
    "scratch-sca-noma-cost": lambda: _g(
        f"{_compare('compare-from-scratch', 'sca', 'noma', 'cost_mean')}", 3
    ),
    "scratch-sca-tdma-cost": lambda: _g(
        f"{_compare('compare-from-scratch', 'sca', 'tdma', 'cost_mean')}", 3
    ),
    # docs/results.md: the from-scratch compare's rows (docs/data/compare-from-scratch.csv), the
    # references, the paper agent's training logs (runs/paper-agent/*/log.csv), runs/summary.csv
    "scratch-sca-noma-ci": lambda: _scratch_ci("sca", "noma"),
    "scratch-shared-hover-noma-ci": lambda: _scratch_ci("shared-hover", "noma"),
    "scratch-sca-wins": lambda: _scratch_wins("sca"),
    "scratch-sca-noma-norm": lambda: _g(str(_scratch("sca", "noma", "norm_ratio_mean")), 3),
    "scratch-ddpg-sca-noma-norm": lambda: f"{_scratch('ddpg+sca', 'noma', 'norm_ratio_mean'):.2f}",
    "scratch-sca-tdma-norm": lambda: f"{_scratch('sca', 'tdma', 'norm_ratio_mean'):.2f}",
    "scratch-ddpg-tdma-about": lambda: f"{round(_scratch('ddpg', 'tdma', 'cost_mean'), -2):.0f}",
    "scratch-ddpg-shipped-tdma-cost": lambda: _g(
        str(_scratch("ddpg-shipped", "tdma", "cost_mean")), 3
    ),
    "scratch-ddpg-shipped-tdma-over-shared-hover": lambda: (
        f"{_scratch('ddpg-shipped', 'tdma', 'cost_mean') / _reference('shared-hover', 'tdma'):.1f}"
    ),
    "shared-hover-tdma-cost-short": lambda: f"{_reference('shared-hover', 'tdma'):.1f}",
    # every seed is on the paper layout, so the mean paired difference is that of the means
    "scratch-ddpg-shipped-minus-shared-hover-tdma": lambda: (
        f"{_scratch('ddpg-shipped', 'tdma', 'cost_mean') - _reference('shared-hover', 'tdma'):.2f}"
    ),
    "paper-agent-noma-last100": lambda: _range(
        [_last_episodes_mean(f"paper-agent/ddpg-noma-seed{seed}") for seed in (0, 1)], 1
    ),
    "paper-agent-noma-seed2-last100": lambda: (
        f"{_last_episodes_mean('paper-agent/ddpg-noma-seed2'):.1f}"
    ),
    "paper-agent-tdma-last100": lambda: _range(
        [_last_episodes_mean(f"paper-agent/ddpg-tdma-seed{seed}") for seed in range(3)], 1
    ),
    "ddpg-noma-seed0-last-cost": lambda: f"{float(_summary_cell('ddpg-noma-seed0', 'cost')):.2f}",
    "bound-noma-short": lambda: f"{_bound('noma'):.2f}",
    # docs/drl.md: the shipped shielded runs (runs/summary.csv, greedy.csv, the recorded polishes)
    # and the shaped ones (runs/shaped/*/greedy.csv)
    "polished-tdma-costs": lambda: ", ".join(f"{cost:.2f}" for cost in _polished("tdma")),
    "polished-noma-seed2-cost": lambda: f"{_polished('noma')[2]:.2f}",
    "polished-noma-others": lambda: ", ".join(
        f"{cost:.2f}" for cost in sorted(_polished("noma")[:2])
    ),
    "polished-noma-others-above": lambda: _range(
        [_above(cost, _claim("sca-noma-cost-from-shared-hover")) for cost in _polished("noma")[:2]]
    ),
    "shaped-noma-best-mean": lambda: f"{_mean(_shaped_best('noma')):.2f}",
    "shaped-tdma-best-mean": lambda: f"{_mean(_shaped_best('tdma')):.2f}",
    "unshaped-noma-best-mean": lambda: f"{_mean(_unshaped_best('noma')):.2f}",
    "unshaped-tdma-best-mean": lambda: f"{_mean(_unshaped_best('tdma')):.2f}",
    "unshaped-noma-last-mean": lambda: f"{_mean(_summary_costs('noma')):.2f}",
    "shaped-best-above-then": lambda: (
        f"{_above(min(_shaped_best('noma')), _claim('sca-noma-cost-from-shared-hover')):.0f}"
    ),
    "shaped-best-above-now": lambda: (
        f"{_above(min(_shaped_best('noma')), _claim('sca-noma-cost')):.0f}"
    ),
    "shaped-last-costs": lambda: _range([float(row["cost"]) for row in _shaped_last()]),
    "shaped-last-long-slots": lambda: _range(sorted(_plan_slots(run) for run in RUN_ORDER)[1:]),
    "unshaped-noma-seed0-best-by-300": lambda: f"{_unshaped_best('noma', 300, 0)[0]:.2f}",
    "unshaped-noma-seed2-best-by-360": lambda: f"{_unshaped_best('noma', 360, 2)[0]:.2f}",
    "unshaped-tdma-seed0-best-by-310": lambda: f"{_unshaped_best('tdma', 310, 0)[0]:.2f}",
    "paper-agent-noma-finished": lambda: _range(_paper_agent_finished("noma"), 1),
    "paper-agent-tdma-finished": lambda: _range(_paper_agent_finished("tdma", (0, 1)), 1),
    "shielded-last-costs": lambda: _range(
        [float(_summary_cell(f"ddpg-{run}", "cost")) for run in RUN_ORDER if run != "noma-seed2"],
        2,
    ),
    "shielded-best-gain": lambda: _range(
        [_best_gain(run) for run in RUN_ORDER if run != "noma-seed2"], 1
    ),
    "ddpg-noma-seed2-last-cost": lambda: f"{float(_summary_cell('ddpg-noma-seed2', 'cost')):.2f}",
    "ddpg-noma-seed2-tail-slots": lambda: str(_tail_slots(_shielded("noma-seed2"))),
    "shielded-noma-seed2-best-gain": lambda: f"{_best_gain('noma-seed2'):.1f}",
    "ddpg-noma-seed2-over-shared-hover": lambda: (
        f"{_summary_cost('noma-seed2') / _reference('shared-hover', 'noma'):.0f}"
    ),
    "shaped-noma-seed0-best-by-300": lambda: f"{_best_by(SHAPED / 'ddpg-noma-seed0', 300):.2f}",
    "shaped-noma-seed2-best-by-360": lambda: f"{_best_by(SHAPED / 'ddpg-noma-seed2', 360):.2f}",
    "shaped-tdma-seed0-best-by-310": lambda: f"{_best_by(SHAPED / 'ddpg-tdma-seed0', 310):.2f}",
    "shaped-noma-seed2-best": lambda: f"{_best_greedy(SHAPED / 'ddpg-noma-seed2')[0]:.2f}",
    "shaped-noma-seed2-best-episode": lambda: str(_best_greedy(SHAPED / "ddpg-noma-seed2")[1]),
    "shaped-noma-seed2-best-slots": lambda: str(_best_greedy_steps(SHAPED / "ddpg-noma-seed2")),
    "shaped-noma-seed2-last": lambda: (
        f"{float(_last_greedy(SHAPED / 'ddpg-noma-seed2')['cost']):.2f}"
    ),
    "unshaped-noma-seed2-best": lambda: f"{_unshaped_best('noma', seed=2)[0]:.2f}",
    "shaped-noma-seed2-polished": lambda: _shaped_polished("noma-seed2"),
    "shaped-tdma-seed1-polished": lambda: _shaped_polished("tdma-seed1"),
    "shaped-training-minutes": lambda: _range(
        [_training_minutes(SHAPED / f"ddpg-{run}") for run in RUN_ORDER]
    ),
    "shaped-noma-seed0-means-300": lambda: ", ".join(
        f"{mean:.1f}" for mean in _window_means(SHAPED / "ddpg-noma-seed0", "cost", 1, 300)
    ),
    "unshaped-noma-seed0-means-300": lambda: ", ".join(
        f"{mean:.1f}" for mean in _window_means(_shielded("noma-seed0"), "cost", 1, 300)
    ),
    "shaped-noma-seed0-greedy-300": lambda: f"{_greedy_at(SHAPED / 'ddpg-noma-seed0', 300):.1f}",
    "unshaped-noma-seed0-greedy-300": lambda: f"{_greedy_at(_shielded('noma-seed0'), 300):.1f}",
    **{
        f"unshaped-noma-seed0-{column}-{first}-{last}": (
            lambda column=column, first=first, last=last: _range(
                _window_means(
                    _shielded("noma-seed0"),
                    "cost" if column == "cost" else "tail_slots",
                    first,
                    last,
                ),
                1 if column == "cost" else 0,
            )
        )
        for column, first, last in (
            ("cost", 76, 175),
            ("tail", 76, 175),
            ("cost", 176, 300),
            ("tail", 176, 300),
            ("cost", 301, 425),
            ("cost", 426, 775),
            ("tail", 426, 775),
            ("cost", 976, 1000),
        )
    },
    "paper-agent-training-minutes": lambda: _range(_paper_agent_column("training_min")),
    "paper-agent-steps": lambda: "-".join(
        f"{round(steps, -3) / 1000:.0f} 000"
        for steps in (min(_paper_agent_column("steps")), max(_paper_agent_column("steps")))
    ),
    # docs/drl.md and docs/benchmarks.md: the latest DDPG benchmark (runs/bench_ddpg.txt)
    "bench-step-gflop": lambda: _bench(r"([\d.]+) GFLOP as autograd", 0),
    "bench-step-gflop-uavmec": lambda: _bench(r"([\d.]+) GFLOP in uavmec", 0),
    "bench-uavmec-steps": lambda: _bench(r"^uavmec DDPG\s{2,}([\d.]+) steps/s"),
    "bench-uavmec-autograd-steps": lambda: _bench(r"^uavmec DDPG, autograd backward\s+([\d.]+)"),
    "bench-sb3-steps": lambda: _bench(r"^stable-baselines3 DDPG\s{2,}([\d.]+) steps/s"),
    "bench-speedup": lambda: _bench(r"^speed-up over stable-baselines3\s+([\d.]+)x"),
    "bench-speedup-autograd": lambda: _bench(r"^\s+with the autograd backward\s+([\d.]+)x"),
    "bench-step-ms": lambda: _bench(r"^uavmec step time\s+([\d.]+) ms"),
    "bench-step-over-floor": lambda: _bench(r"^uavmec step time\s+[\d.]+ ms = ([\d.]+)x"),
    "bench-floor-ms": lambda: _bench(r"^floor \(FLOPs / throughput\)\s+([\d.]+) ms"),
    "bench-gflops": lambda: _bench_whole(r"^GEMM throughput[^\d]+([\d.]+) GFLOP/s"),
    "bench-update-ms": lambda: _bench(r"of which the update\s+([\d.]+) ms"),
    "bench-collect-ms": lambda: _bench(r"of which collect and store\s+([\d.]+) ms"),
    "bench-env-step-layer-us": lambda: _bench_whole(
        r"^environment step, random actions\s+([\d.]+)"
    ),
    "bench-env-step-bare-us": lambda: _bench_whole(r"([\d.]+) us without"),
    "bench-layer-call-us": lambda: _bench_whole(r"the layer's call ([\d.]+) us"),
    "bench-greedy-us": lambda: _bench_whole(r"^greedy decision per slot\s+([\d.]+) us"),
    "bench-16-uavmec-steps": lambda: "{:,.1f}".format(
        float(_bench(r"UavMecVectorEnv\s+([\d.]+)", 2))
    ).replace(",", " "),
    "bench-16-sb3-steps": lambda: _bench(r"DummyVecEnv\s+([\d.]+) steps/s", 2),
    "bench-16-speedup": lambda: _bench(r"([\d.]+)x unflushed", 2),
    "bench-16-speedup-flushed": lambda: _bench(r"([\d.]+)x flushed", 2),
    "bench-16-layer-us-16": lambda: _bench(r"([\d.]+) us batched over 16", 2),
    "bench-16-layer-us-64": lambda: _bench(r"([\d.]+) us over 64", 2),
    "bench-16-collect-share": lambda: _bench(r"= ([\d.]+)% of the step", 2),
    # docs/benchmarks.md and docs/sca.md: SCA/BCD's timings (docs/data/sca-paper-timings.csv)
    "sca-paper-whole-solve": lambda: " / ".join(_timing("whole solve").values()),
    "sca-paper-compilation": lambda: " / ".join(
        _timing_numbers("one-off DPP compilation", r"^([\d.]+ s),")
    ),
    "sca-paper-cvxpy-share": lambda: " / ".join(
        _timing_numbers("per solve, built once", r"\(([\d.]+%)\)")
    ),
    "sca-paper-rebuilt-share": lambda: (
        " / ".join(_timing_numbers("per solve, rebuilt", r"\(([\d.]+%)\)"))
        + " ("
        + " / ".join(_timing_numbers("per solve, rebuilt", r"([\d.]+ s)"))
        + " in all)"
    ),
    "sca-paper-cvxpy-share-range": lambda: _range(
        [float(v) for v in _timing_numbers("per solve, built once", r"\(([\d.]+)%\)")]
    ),
    "sca-paper-canonicalisation-ms": lambda: _range(
        [float(v) for v in _timing_numbers("per solve, rebuilt", r"^([\d.]+) /")]
    ),
    # docs/sca.md: against the code before the serial start (claims of bench_sca_starts.py)
    "sca-starts-speedup": lambda: (
        f"{_claim('sca-starts-before-s') / _claim('sca-starts-now-s'):.2f}"
    ),
    # bound-paper.csv holds SCA/BCD's NOMA cost to three decimals
    "sca-starts-cost-lower-pct": lambda: "{:.1f}".format(
        -_above(
            float(_cell(DATA / "bound-paper.csv", "sca_cost", scheme="noma")),
            _claim("sca-noma-cost-from-shared-hover"),
        )
    ),
    "sca-random-noma-below-old": lambda: _range(
        [
            -_above(float(row["cost"]), old)
            for row, old in zip(
                _random_layouts("noma"), _claim_list("sca-random-noma-old-costs"), strict=True
            )
        ]
    ),
    "sca-tdma-gain-over-shared-hover": lambda: _range(
        [-float(_cell(DATA / "sca-paper.csv", "change_pct", scheme="tdma"))]
        + [-_above(float(row["cost"]), float(row["start_cost"])) for row in _random_layouts("tdma")]
    ),
    # docs/bound.md: the relaxed bound against the exact one (claims of bench_bound.py --scaling)
    "bound-relaxed-share": lambda: _range(
        [
            100.0 * ratio
            for scheme in ("noma", "tdma")
            for ratio in _claim_list(f"bound-relaxed-ratio-{scheme}")
        ]
    ),
    "bound-relaxed-ratio-noma-k10": lambda: claims()["bound-relaxed-ratio-noma"]["value"].split(
        ", "
    )[-1],
    # docs/general.md: the benchmark's 16 environments (runs/bench_ddpg.txt), the datasets
    # (runs/general/*/dataset.json), the clones' logs and runs/general/generalise.csv
    "shielded-training-minutes": lambda: _range(
        [float(_summary_cell(f"ddpg-{run}", "training_min")) for run in RUN_ORDER]
    ),
    "bench-16-sb3-flushed-steps": lambda: _bench(r"with denormals flushed\s+([\d.]+)", 2),
    "bench-16-collect-ms": lambda: _bench(r"collect and store ([\d.]+) ms", 2),
    "bench-16-step-ms": lambda: f"{_bench16_step_ms():.2f}",
    "bench-16-step-ms-short": lambda: f"{_bench16_step_ms():.1f}",
    "bench-16-update-collect-steps": lambda: _thousands(round(16e3 / _bench16_step_ms(), -1)),
    "bench-update-autograd-ms": lambda: _bench(r"([\d.]+) ms with the autograd backward"),
    "general-noma-layouts": lambda: str(_dataset("noma")["layouts"]),
    "general-tdma-layouts": lambda: str(_dataset("tdma")["layouts"]),
    "general-noma-slots": lambda: _thousands(_dataset("noma")["transitions"]),
    "general-tdma-slots": lambda: _thousands(_dataset("tdma")["transitions"]),
    "general-tdma-without-plan": lambda: str(_dataset("tdma")["layouts_without_plan"]),
    "general-noma-sca-s": lambda: _thousands(_dataset("noma")["sca_solve_s_total"]),
    "general-tdma-sca-s": lambda: _thousands(_dataset("tdma")["sca_solve_s_total"]),
    "general-noma-sca-s-per-layout": lambda: (
        f"{_dataset('noma')['sca_solve_s_total'] / _dataset('noma')['layouts']:.0f}"
    ),
    "general-tdma-sca-s-per-layout": lambda: (
        f"{_dataset('tdma')['sca_solve_s_total'] / _dataset('tdma')['layouts']:.0f}"
    ),
    "general-noma-best-validation": lambda: (
        f"{float(_clone_best('noma')['validation_cost_ratio']):.3f}"
    ),
    "general-tdma-best-validation": lambda: (
        f"{float(_clone_best('tdma')['validation_cost_ratio']):.3f}"
    ),
    "general-noma-best-epoch": lambda: _clone_best("noma")["epoch"],
    "general-tdma-best-epoch": lambda: _clone_best("tdma")["epoch"],
    "generalise-sca-noma-s": lambda: f"{_generalise('sca', 'noma', 'solve_time_s_mean'):.1f}",
    "generalise-sca-tdma-s": lambda: f"{_generalise('sca', 'tdma', 'solve_time_s_mean'):.1f}",
    "general-noma-mean": lambda: f"{_generalise('general', 'noma', 'cost_over_sca_mean'):.3f}",
    "general-tdma-mean": lambda: f"{_generalise('general', 'tdma', 'cost_over_sca_mean'):.3f}",
    "general-sca-noma-mean": lambda: (
        f"{_generalise('general+sca', 'noma', 'cost_over_sca_mean'):.3f}"
    ),
    "general-tdma-median": lambda: f"{_generalise('general', 'tdma', 'cost_over_sca_median'):.3f}",
    "general-tdma-below-shared-hover": lambda: "{:.0f}".format(
        _generalise("general", "tdma", "below_shared_hover")
        * _generalise("general", "tdma", "layouts")
    ),
    "general-noma-above-sca": lambda: (
        f"{_above(_generalise('general', 'noma', 'cost_over_sca_mean'), 1.0):.0f}"
    ),
    "general-below-shared-hover": lambda: _both("general", "below_shared_hover", _percent),
    "general-sca-at-or-below": lambda: _both("general+sca", "at_or_below_sca", _percent),
    "general-plan-s": lambda: _both("general", "solve_time_s_mean", lambda s: f"{s:.2f} s"),
    "general-decision-us": lambda: _both(
        "general", "decision_time_us_mean", lambda us: f"{us:.0f} us"
    ),
    "general-sca-noma-time-share": lambda: (
        f"{100.0 * _generalise('general+sca', 'noma', 'time_over_sca_mean'):.0f}"
    ),
    "general-sca-tdma-time-share": lambda: (
        f"{100.0 * _generalise('general+sca', 'tdma', 'time_over_sca_mean'):.0f}"
    ),
    "general-noma-worst": lambda: f"{_generalise('general', 'noma', 'cost_over_sca_max'):.2f}",
    "general-tdma-worst": lambda: f"{_generalise('general', 'tdma', 'cost_over_sca_max'):.1f}",
    "shared-hover-tdma-within-sca": lambda: (
        f"{_above(_generalise('shared-hover', 'tdma', 'cost_over_sca_max'), 1.0):.0f}"
    ),
    # docs/sca.md and docs/bound.md: SCA/BCD on the paper scenario (docs/data/sca-paper.csv)
    "sca-paper-noma-rounds": lambda: _cell(DATA / "sca-paper.csv", "rounds", scheme="noma"),
    "sca-paper-noma-solves": lambda: _cell(DATA / "sca-paper.csv", "solves", scheme="noma"),
    "sca-from-shared-hover-noma-gap": lambda: (
        f"{_above(_claim('sca-noma-cost-from-shared-hover'), _bound('noma')):.1f}"
    ),
}


BLOCKS: dict[str, Callable[[], str]] = {
    "headline": lambda: compare_block("compare-default"),
    "compare-default": lambda: compare_block("compare-default"),
    "compare-from-scratch": lambda: compare_block("compare-from-scratch"),
    "generalise": generalise_block,
    "bound-paper": bound_block,
    "sca-random-layouts": sca_random_block,
    "sca-paper": sca_paper_block,
    "ddpg-shielded": ddpg_shielded_block,
    "ddpg-paper-agent": ddpg_paper_agent_block,
    "ddpg-shaped": ddpg_shaped_block,
}


# --- rewriting the pages -------------------------------------------------------------------------
class BlockError(ValueError):
    """A page's markers are broken or name a block this script does not know."""


def rewrite(text: str, where: str = "page") -> tuple[str, list[str], list[str]]:
    """`text` with every generated block made anew: (new text, names found, names stale)."""
    out, found, stale, position = [], [], [], 0
    for begin in BEGIN.finditer(text):
        if begin.start() < position:
            raise BlockError(f"{where}: a generated block begins inside another")
        name = begin["name"]
        if name not in BLOCKS:
            raise BlockError(f"{where}: unknown generated block {name!r}")
        end = text.find(END, begin.end())
        if end < 0:
            raise BlockError(f"{where}: block {name!r} has no {END!r}")
        # A blank line either side: the markers stay HTML comments of their own.
        made = "\n" + BLOCKS[name]().strip("\n") + "\n\n"
        if text[begin.end() : end] != made:
            stale.append(name)
        out += [text[position : begin.end()], made]
        found.append(name)
        position = end
    out.append(text[position:])
    return "".join(out), found, stale


# --- inline values: one number of a sentence, from docs/data/claims.csv -------------------------
CLAIMS = DATA / "claims.csv"
CLAIM_KINDS = ("recomputed", "measured")
VALUE = re.compile(r"<!-- value: (?P<name>[\w-]+) -->(?P<text>[^<\n]*)<!-- end value -->")
VALUE_BEGIN = "<!-- value: "


def claims() -> dict[str, dict[str, str]]:
    """claim -> its row of docs/data/claims.csv (value as printed, unit, made, pages)."""
    rows = read_rows(CLAIMS)
    by_name = {row["claim"]: row for row in rows}
    if len(by_name) != len(rows):
        raise BlockError(f"{_relative(CLAIMS)}: a claim is named twice")
    for row in rows:
        if row["made"] not in CLAIM_KINDS:
            raise BlockError(f"{_relative(CLAIMS)}: claim {row['claim']!r}: made {row['made']!r}")
    return by_name


def rewrite_values(
    text: str, where: str = "page", known: dict[str, dict[str, str]] | None = None
) -> tuple[str, list[str], list[str]]:
    """`text` with every inline value made anew from docs/data/claims.csv and `DERIVED`: (new
    text, names found, names stale)."""
    known = inline_values() if known is None else known
    found = [match["name"] for match in VALUE.finditer(text)]
    if text.count(VALUE_BEGIN) != len(found):
        raise BlockError(f"{where}: an inline value has no '<!-- end value -->' on its line")
    unknown = sorted(set(found) - set(known))
    if unknown:
        raise BlockError(f"{where}: unknown inline value(s) {', '.join(unknown)}")
    stale = [
        match["name"]
        for match in VALUE.finditer(text)
        if match["text"] != known[match["name"]]["value"]
    ]

    def made(match: re.Match) -> str:
        name = match["name"]
        return f"{VALUE_BEGIN}{name} -->{known[name]['value']}<!-- end value -->"

    return VALUE.sub(made, text), found, stale


def inline_values() -> dict[str, dict[str, str]]:
    """NAME -> ``{"value": ...}`` of every inline value: the claims of docs/data/claims.csv (their
    whole rows) and the values `DERIVED` reads from the other data files."""
    known = claims()
    both = sorted(set(known) & set(DERIVED))
    if both:
        raise BlockError(f"inline value(s) {', '.join(both)} both derived and in claims.csv")
    return {**known, **{name: {"value": make()} for name, make in DERIVED.items()}}


def run(check: bool) -> list[str]:
    """Rewrite (or with `check` only compare) every page; return ``page: name`` of the stale
    blocks and ``page: value NAME`` of the stale inline values."""
    stale_blocks, seen, known = [], set(), inline_values()
    held: dict[str, set[str]] = {name: set() for name in known}
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        where = _relative(page)
        new, found, stale = rewrite(text, where)
        new, values, stale_values = rewrite_values(new, where, known)
        seen.update(found)
        for name in values:
            held[name].add(where)
        stale_blocks += [f"{where}: {name}" for name in stale]
        stale_blocks += [f"{where}: value {name}" for name in dict.fromkeys(stale_values)]
        if (stale or stale_values) and not check:
            page.write_text(new, encoding="utf-8")
    missing = sorted(set(BLOCKS) - seen)
    if missing:
        raise BlockError(f"no page holds the generated block(s) {', '.join(missing)}")
    unshown = sorted(name for name in DERIVED if not held[name])
    if unshown:
        raise BlockError(f"no page shows the derived value(s) {', '.join(unshown)}")
    for name, pages in held.items():
        if name in DERIVED:
            continue
        listed = set(known[name]["page"].split())
        if pages != listed:
            raise BlockError(
                f"{_relative(CLAIMS)}: claim {name!r} is on {sorted(pages) or 'no page'}, "
                f"its row says {sorted(listed)}"
            )
    return stale_blocks


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--check", action="store_true", help="list the stale blocks and exit 1; write nothing"
    )
    arguments = parser.parse_args(argv)
    try:
        stale = run(arguments.check)
    except BlockError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    if arguments.check:
        for block in stale:
            print(f"stale: {block}")
        return 1 if stale else 0
    for block in stale:
        print(f"wrote: {block}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
