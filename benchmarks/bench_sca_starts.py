"""SCA/BCD's starts: each start's result, the certified gap, and today's solve against an older one.

    python benchmarks/bench_sca_starts.py [--starts 3] [--max-iter 20] [--layouts 2]
    python benchmarks/bench_sca_starts.py --against REF [--scheme noma]

The first form runs `solvers.sca.optimize` from several starts (`SCASettings.starts`: the
heuristics' start, which with NOMA counts the serial plan of the lower bound's completion order,
then serial plans of the bound's next ranked orders) on the paper layout and the default
compare's random layouts (``random-0``, ``random-1``; `--layouts`), both schemes, and prints for
each start where it began and where SCA/BCD took it, the best, the bound
(`solvers.bound.lower_bound`) and the certified gap (best / bound - 1; targets: <= 5 % on the
paper layout, mean <= 10 % over the layouts).

`--against REF` times a single-start paper solve at default settings side by side with the same
solve at git revision REF (a worktree of it, in a temporary directory): each in a fresh process
that solves once to pay cvxpy's one-off compilation and then times a second solve, so the two
are compared on equal terms in one run (target: at least 2x faster at a cost no higher).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

TIMED_SOLVE = """
import json, sys, time
from model.scenario import Scenario
from solvers.sca import optimize
scheme = sys.argv[1]
optimize(Scenario(), scheme)  # the one-off DPP compilation
times, cost = [], None
for _ in range(int(sys.argv[2])):
    started = time.perf_counter()
    result = optimize(Scenario(), scheme)
    times.append(time.perf_counter() - started)
    cost = result.cost
print(json.dumps({"times": times, "cost": cost, "start": result.start_method,
                  "rounds": result.iterations, "solves": result.timings.solves}))
"""


def starts_table(starts: int, max_iter: int, layouts: int) -> None:
    from model.scenario import Scenario, with_random_users
    from solvers.bound import certified_gap, lower_bound
    from solvers.sca import SCASettings, optimize

    settings = SCASettings(starts=starts, max_iter=max_iter)
    for scheme in ("noma", "tdma"):
        gaps = []
        print(f"\n--- {scheme.upper()}, {starts} starts, at most {max_iter} rounds ---")
        for name in ["paper"] + [f"random-{i}" for i in range(layouts)]:
            scenario = Scenario()
            if name != "paper":
                scenario = with_random_users(scenario, int(name.removeprefix("random-")))
            bound = lower_bound(scenario, scheme)
            result = optimize(scenario, scheme, settings)
            gap = certified_gap(result.cost, bound.value)
            gaps.append(gap)
            print(
                f"{name:<9} best {result.cost:8.3f} ({result.start_method}), bound "
                f"{bound.value:.3f}, certified gap {gap:6.1%}, {result.timings.total_s:.1f} s"
            )
            for outcome in result.starts:
                reached = (
                    "no feasible start"
                    if outcome.cost != outcome.cost
                    else f"{outcome.start_cost:8.3f} -> {outcome.cost:8.3f}"
                )
                print(
                    f"    {outcome.method:<28} {reached}, {outcome.iterations:2d} rounds, "
                    f"{outcome.seconds:5.1f} s"
                )
        print(
            f"certified gap: paper {gaps[0]:.1%} (target <= 5%), mean over the layouts "
            f"{statistics.mean(gaps):.1%} (target <= 10%)"
        )


def timed_solve(tree: Path, scheme: str, repeat: int) -> dict:
    """The paper solve timed in a fresh process importing the project from `tree`."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    output = subprocess.run(
        [sys.executable, "-c", TIMED_SOLVE, scheme, str(repeat)],
        cwd=tree, env=env, check=True, capture_output=True, text=True,
    ).stdout  # fmt: skip
    return json.loads(output.strip().splitlines()[-1])


def against(revision: str, scheme: str, repeat: int) -> None:
    with tempfile.TemporaryDirectory() as directory:
        tree = Path(directory) / "then"
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), revision],
            check=True, capture_output=True,
        )  # fmt: skip
        try:
            then = timed_solve(tree, scheme, repeat)
            now = timed_solve(ROOT, scheme, repeat)
        finally:
            subprocess.run(
                ["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], check=True
            )
    print(f"paper layout, {scheme.upper()}, default settings, one start, median of {repeat}:")
    for label, run in ((f"at {revision}", then), ("now", now)):
        print(
            f"  {label:<16} {statistics.median(run['times']):6.2f} s, cost {run['cost']:.4f} "
            f"(start {run['start']}, {run['rounds']} rounds, {run['solves']} solves)"
        )
    speedup = statistics.median(then["times"]) / statistics.median(now["times"])
    no_higher = now["cost"] <= then["cost"]
    print(
        f"  speed-up {speedup:.2f}x (target >= 2x), cost "
        f"{'no higher' if no_higher else 'HIGHER'} ({now['cost'] / then['cost'] - 1:+.1%})"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=3)
    parser.add_argument("--max-iter", type=int, default=20)
    parser.add_argument("--layouts", type=int, default=2, help="random layouts beside the paper's")
    parser.add_argument("--against", metavar="REF", help="time the paper solve against REF")
    parser.add_argument("--scheme", default="noma", help="with --against")
    parser.add_argument("--repeat", type=int, default=3, help="with --against: timed solves")
    args = parser.parse_args()
    if args.against:
        against(args.against, args.scheme, args.repeat)
    else:
        starts_table(args.starts, args.max_iter, args.layouts)


if __name__ == "__main__":
    main()
