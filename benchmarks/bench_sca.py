"""Speed of the SCA/BCD optimiser on the paper scenario: built once (DPP) against rebuilt.

    python benchmarks/bench_sca.py [--scheme noma|tdma] [--max-iter N]

Runs `solvers.sca.optimize` three times in one process: once with every subproblem built and
compiled once and re-solved with new parameter values (the first call pays the one-off DPP
compilation), once more the same way (the compilation is not paid again), and once with every
subproblem rebuilt from scratch for each solve. Prints, side by side, the total time, the rounds
and solves, the one-off compilation, the time per round and per solve split into cvxpy's own
work and Clarabel's, the start's time, and the cost reached against the all-local baseline and
the start; then the profile of the second call: the start, each block's windows with the
solver's, cvxpy's and the compilation's time, and the rest (model evaluations, surrogates,
Python). `benchmarks/bench_sca_starts.py --against REF` times a solve against an older commit.
"""

from __future__ import annotations

import argparse
import time

from model.evaluate import evaluate
from model.scenario import Scenario
from solvers.baselines import local_plan
from solvers.sca import SCASettings, optimize

TARGET_CVXPY_SHARE = 0.15
TARGET_TOTAL_S = 60.0


def run(scenario, scheme, settings):
    start = time.perf_counter()
    result = optimize(scenario, scheme, settings)
    return result, time.perf_counter() - start


def column(result, wall_s):
    """The figures of one run, as strings for the table."""
    t = result.timings
    resolves = max(t.solves, 1)
    rounds = max(result.iterations, 1)
    other = wall_s - t.compile_s - t.cvxpy_s - t.solver_s - t.start_s
    return [
        f"{wall_s:.2f}",
        f"{result.iterations} / {t.solves}",
        f"{t.compile_s:.2f}",
        f"{1e3 * t.cvxpy_s / resolves:.1f}",
        f"{1e3 * t.solver_s / resolves:.1f}",
        f"{100 * t.cvxpy_share:.1f}%",
        f"{t.cvxpy_s / rounds:.3f} / {t.solver_s / rounds:.3f}",
        f"{t.start_s:.2f}",
        f"{other:.2f}",
        f"{result.cost:.4f}",
    ]


ROWS = [
    "total solve time [s]",
    "rounds / solves",
    "one-off compilation [s]",
    "cvxpy per solve [ms]",
    "Clarabel per solve [ms]",
    "cvxpy share of a re-solve",
    "per round: cvxpy / Clarabel [s]",
    "the start (heuristics, bound) [s]",
    "model, surrogates, Python [s]",
    "cost U_c reached",
]


def profile(result, wall_s) -> None:
    """Where one solve's time went: the start, then per block its windows, the solver's own
    time, cvxpy's and the compilation, and what is left (the model's evaluations of every
    candidate, the surrogates' coefficients, the schedule's bisections, Python)."""
    t = result.timings
    history = result.history_frame()
    solves = history[history.block.isin(["power", "cpu", "trajectory"])]
    print(f"\nprofile of the 2nd call ({wall_s:.2f} s, {result.iterations} rounds):")
    print(f"  {'the start (heuristics, lower bound)':<40} {t.start_s:6.2f} s")
    print(f"  {'block':<12} {'windows':>8} {'failed':>7} {'Clarabel s':>11} {'cvxpy s':>8} "
          f"{'compile s':>10} {'per window ms':>14}")  # fmt: skip
    for block, rows in solves.groupby("block", sort=False):
        failed = int(rows.status.str.startswith("failed").sum())
        print(
            f"  {block:<12} {len(rows):>8} {failed:>7} {rows.solver_s.sum():>11.2f} "
            f"{rows.cvxpy_s.sum() - rows.compile_s.sum():>8.2f} {rows.compile_s.sum():>10.2f} "
            f"{1e3 * rows.solve_s.mean():>14.1f}"
        )
    schedule = history[history.block == "schedule"]
    rest = wall_s - t.start_s - solves.solve_s.sum()
    print(f"  {'schedule updates':<40} {len(schedule):6d}")
    print(f"  {'model, surrogates, Python (the rest)':<40} {rest:6.2f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scheme", choices=["noma", "tdma"], default="noma")
    parser.add_argument("--max-iter", type=int, default=SCASettings().max_iter)
    args = parser.parse_args()
    scenario = Scenario()
    settings = SCASettings(max_iter=args.max_iter)

    first, first_s = run(scenario, args.scheme, settings)
    again, again_s = run(scenario, args.scheme, settings)
    rebuilt, rebuilt_s = run(
        scenario, args.scheme, SCASettings(max_iter=args.max_iter, reuse_problems=False)
    )

    local = evaluate(scenario, local_plan(scenario)).cost
    print(
        f"paper scenario, {args.scheme.upper()}, max_iter {args.max_iter}: start "
        f"{first.start_method} at cost {first.start_cost:.4f}, all-local {local:.2f}"
    )
    headers = ["built once, 1st call", "built once, 2nd call", "rebuilt each solve"]
    columns = [column(first, first_s), column(again, again_s), column(rebuilt, rebuilt_s)]
    width = max(len(r) for r in ROWS)
    print(f"{'':<{width}}  " + "  ".join(f"{h:>22}" for h in headers))
    for i, row in enumerate(ROWS):
        print(f"{row:<{width}}  " + "  ".join(f"{c[i]:>22}" for c in columns))
    profile(again, again_s)
    share = first.timings.cvxpy_share
    print(
        f"targets: cvxpy share <= {100 * TARGET_CVXPY_SHARE:.0f}% "
        f"({'met' if share <= TARGET_CVXPY_SHARE else 'NOT met'}: {100 * share:.1f}%); "
        f"compilation once per process "
        f"({'met' if again.timings.compile_s == 0.0 else 'NOT met'}); "
        f"whole solve <= {TARGET_TOTAL_S:.0f} s "
        f"({'met' if first_s <= TARGET_TOTAL_S else 'NOT met'}: {first_s:.1f} s with compilation)"
    )
    print(
        f"cost {first.cost:.4f} against all-local {local:.2f} ({first.cost / local:.1%}) and "
        f"the start {first.start_cost:.4f} ({first.cost / first.start_cost - 1:+.1%}); "
        f"stopped: {first.stop_reason}"
    )


if __name__ == "__main__":
    main()
