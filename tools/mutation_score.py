"""Mutation score per file from mutmut's results and the equivalent mutants of docs/mutation.md.

Run after `mutmut run` (see docs/mutation.md):

    python tools/mutation_score.py [model.rates model.geometry ...]

A mutant counts as detected when it is killed or times out. The score of a file is
detected / (mutants - equivalent), where the equivalent ones are those listed in
docs/mutation.md (a line "- `model.<file>.x_<function>__mutmut_<n>` — why" in its section
"Equivalent mutants"). The script exits with 1 when a listed equivalent mutant is not a survivor
(the list is stale) or a score is below the target given with --target.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from collections import Counter, defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "mutation.md"
DETECTED = ("killed", "timeout")
LISTED = re.compile(r"^- `((?:model|solvers|drl|studies)\.[\w.]+__mutmut_\d+)`")
RESULT = re.compile(r"^\s*((?:model|solvers|drl|studies)\.[\w.]+__mutmut_\d+): (.+)$")


def equivalent_mutants(doc: Path = DOC) -> set[str]:
    """The mutant names listed in the "Equivalent mutants" section of docs/mutation.md."""
    names = set()
    inside = False
    for line in doc.read_text().splitlines():
        if line.startswith("## "):
            inside = line.strip() == "## Equivalent mutants"
        elif inside and (m := LISTED.match(line)):
            names.add(m.group(1))
    return names


def mutant_results() -> dict[str, str]:
    """Every mutant's status, from `mutmut results --all true`."""
    out = subprocess.run(
        ["mutmut", "results", "--all", "true"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    found = (RESULT.match(line) for line in out.splitlines())
    return {m.group(1): m.group(2).strip() for m in found if m}


def module_of(mutant: str) -> str:
    """model.rates.x_rate_bps__mutmut_3 -> model.rates (the function is the last dotted part)."""
    return mutant.rsplit(".", 1)[0]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("modules", nargs="*", help="modules to report, e.g. model.rates")
    parser.add_argument("--target", type=float, default=None, help="least score, e.g. 0.95")
    args = parser.parse_args(argv)

    results = mutant_results()
    equivalent = equivalent_mutants()
    by_module: dict[str, Counter] = defaultdict(Counter)
    survivors: dict[str, list[str]] = defaultdict(list)
    stale = []
    for name, status in sorted(results.items()):
        module = module_of(name)
        if args.modules and module not in args.modules:
            continue
        by_module[module][status] += 1
        if name in equivalent:
            if status != "survived":
                stale.append(f"{name} is listed as equivalent but is {status}")
            by_module[module]["equivalent"] += 1
        elif status == "survived":
            survivors[module].append(name)

    header = f"{'file':<28}{'mutants':>8}{'killed':>8}{'timeout':>8}{'survived':>9}"
    header += f"{'equiv.':>7}{'other':>7}{'score':>8}"
    print(header)
    failing = False
    totals: Counter = Counter()
    for module in sorted(by_module):
        c = by_module[module]
        total = sum(v for k, v in c.items() if k != "equivalent")
        detected = sum(c[s] for s in DETECTED)
        other = total - detected - c["survived"]
        denominator = total - c["equivalent"]
        score = detected / denominator if denominator else 1.0
        totals.update({k: v for k, v in c.items()} | {"total": total, "other": other})
        path = module.replace(".", "/") + ".py"
        print(
            f"{path:<28}{total:>8}{c['killed']:>8}{c['timeout']:>8}{c['survived']:>9}"
            f"{c['equivalent']:>7}{other:>7}{score:>8.1%}"
        )
        if args.target is not None and score < args.target:
            failing = True
    if len(by_module) > 1:
        detected = sum(totals[s] for s in DETECTED)
        denominator = totals["total"] - totals["equivalent"]
        print(
            f"{'all of the above':<28}{totals['total']:>8}{totals['killed']:>8}"
            f"{totals['timeout']:>8}{totals['survived']:>9}{totals['equivalent']:>7}"
            f"{totals['other']:>7}{detected / denominator:>8.1%}"
        )
    for module, names in sorted(survivors.items()):
        print(f"\nsurvivors of {module} not listed as equivalent ({len(names)}):")
        for name in names:
            print(f"  {name}")
    for line in stale:
        print(f"stale: {line}", file=sys.stderr)
    return 1 if failing or stale else 0


if __name__ == "__main__":
    sys.exit(main())
