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
  sca.md, bound.md, drl.md and results.md that `tests/test_readme_claims.py` checks, extracted
  from those sentences on 2026-12-22. The ``recomputed`` ones are deterministic (the heuristics,
  SCA/BCD and the bound on the paper scenario, the propulsion model, the figures' all-local
  points); the ``measured`` ones are SCA/BCD's polishes of a given start (cost after 20 rounds,
  its seconds, the tail kept), as the sentence recorded them (not rerun).

The recorded CSVs hold numbers as the page printed them (their digits are the record's
precision); the blocks print them with the same formats.
"""

from __future__ import annotations

import argparse
import csv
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
    """`text` with every inline value made anew from docs/data/claims.csv: (new text, names
    found, names stale)."""
    known = claims() if known is None else known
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


def run(check: bool) -> list[str]:
    """Rewrite (or with `check` only compare) every page; return ``page: name`` of the stale
    blocks and ``page: value NAME`` of the stale inline values."""
    stale_blocks, seen, known = [], set(), claims()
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
    for name, pages in held.items():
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
