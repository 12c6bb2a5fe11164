"""The certified lower bound on the paper scenario, and every method's gap to it.

    python benchmarks/bench_bound.py [--scheme noma|tdma|both] [--no-sca]
    python benchmarks/bench_bound.py --scaling [--users 5,8,10,20,50,100] [--exact-up-to 10]

For each scheme: the bound `solvers.bound.lower_bound(Scenario(), scheme)`, its delay and
energy parts, the completion order that attains it, the chain bound alone and the time the
bound took (target: <= 5 s); then the cost of SCA/BCD (`solvers.sca.optimize`, about 10 s a
scheme) and of the heuristics, each with its gap to the bound, gap = cost / bound - 1 (target
for the best method: <= 15%).

The bound's completion order also suggests a plan: serve one user at a time in that order
(`solvers.baselines.serial_plan`), which SCA/BCD counts among its NOMA starts; it is printed
with its gap, and in NOMA SCA/BCD is run once more without it (`SCASettings(serial_start=
False)`, the other heuristics' start only), to show how much of SCA/BCD's gap was its start
rather than the bound.

`--scaling`: the time and peak memory of the bound against K (random layout 0), the exact
method (every set of users, `method="exact"`, K <= `EXACT_MAX_USERS`) beside the relaxed one
(set sizes, `method="relaxed"`), each in a fresh process so that its peak resident memory is
its own (target at K = 100: <= 60 s and <= 2 GB). `--exact-up-to N` lifts the exact method's
limit in those processes, to measure what it avoids (K = 12: 34 s, K = 14: 326 s here).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import resource
import subprocess
import sys
import time

from model.evaluate import evaluate
from model.scenario import Scenario
from solvers.baselines import (
    InfeasiblePlanError,
    fly_and_serve_plan,
    local_plan,
    serial_plan,
    shared_hover_plan,
)
from solvers.bound import certified_gap, lower_bound

TARGET_SECONDS = 5.0
TARGET_GAP = 0.15
SCALING_USERS = (5, 8, 10, 20, 50, 100)
TARGET_LARGE_K_SECONDS = 60.0
TARGET_LARGE_K_MB = 2048.0


def costs_of(scenario, scheme: str, with_sca: bool, order) -> dict[str, float]:
    """Cost of each method's plan (feasible plans only), by `model.evaluate`."""
    plans = {
        "all-local": local_plan(scenario),
        "fly-and-serve": fly_and_serve_plan(scenario, scheme),
        "shared-hover": shared_hover_plan(scenario, scheme),
    }
    costs = {}
    with contextlib.suppress(InfeasiblePlanError):  # no serial plan: no row
        plans["serial (bound's order)"] = serial_plan(scenario, order, scheme)
    if with_sca:
        from solvers.sca import SCASettings, optimize

        started = time.perf_counter()
        result = optimize(scenario, scheme)
        costs[f"SCA/BCD ({time.perf_counter() - started:.1f} s)"] = result.cost
        if scheme == "noma":
            started = time.perf_counter()
            result = optimize(scenario, scheme, SCASettings(serial_start=False))
            name = f"SCA/BCD without the serial start ({time.perf_counter() - started:.1f} s)"
            costs[name] = result.cost
    for name, plan in plans.items():
        result = evaluate(scenario, plan, scheme)
        if result.feasible:
            costs[name] = result.cost
    return costs


def report(scenario, scheme: str, with_sca: bool) -> None:
    bound = lower_bound(scenario, scheme)
    print(f"paper scenario, {scheme.upper()}")
    print(
        f"  lower bound U_c >= {bound.value:.4f}   ({bound.seconds:.2f} s, target <= "
        f"{TARGET_SECONDS:.0f} s: {'met' if bound.seconds <= TARGET_SECONDS else 'NOT met'})"
    )
    print(
        f"    delay part  {bound.delay_part:.4f}   (T_c >= {bound.delay_s:.2f} s; chain bound "
        f"alone {bound.chain_delay_s:.2f} s)"
    )
    print(f"    energy part {bound.energy_part:.4f}   (the delay-energy trade-off, step A9)")
    print(
        f"    method {bound.method}, completion order {bound.order}, "
        f"{bound.details['orders_examined']} orders examined, {bound.cells} cells of "
        f"{bound.details['cell_m']:g} m, at most {bound.serving_slots_max} serving slots"
    )
    print(
        "    each user alone needs at least "
        + ", ".join(f"U{k + 1} {t:.1f} s" for k, t in enumerate(bound.user_delay_s))
    )
    costs = costs_of(scenario, scheme, with_sca, bound.order)
    best = min(costs.values())
    for name, cost in sorted(costs.items(), key=lambda item: item[1]):
        print(f"  {name:<36} cost {cost:9.4f}   gap {certified_gap(cost, bound.value):8.1%}")
    sca = [cost for name, cost in costs.items() if name.startswith("SCA/BCD (")]
    for label, cost in (("SCA/BCD's", sca[0] if sca else None), ("best plan's", best)):
        if cost is not None:
            gap = certified_gap(cost, bound.value)
            verdict = "met" if gap <= TARGET_GAP else "NOT met"
            print(f"  {label} gap {gap:.1%} (target <= {TARGET_GAP:.0%}: {verdict})")


def measure_one(num_users: int, scheme: str, method: str, exact_up_to: int) -> dict:
    """The bound of random layout 0 with K users, its time and this process's memory; meant to
    run alone in a fresh process (`--one`)."""
    import solvers.bound
    from model.scenario import with_random_users

    solvers.bound.EXACT_MAX_USERS = max(solvers.bound.EXACT_MAX_USERS, exact_up_to)
    scenario = with_random_users(Scenario(), 0, num_users=num_users)
    before_mb = _resident_mb()
    started = time.perf_counter()
    bound = lower_bound(scenario, scheme, method=method)
    seconds = time.perf_counter() - started
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return {
        "value": bound.value,
        "method": bound.method,
        "seconds": seconds,
        "peak_mb": peak_mb,
        "added_mb": max(peak_mb - before_mb, 0.0),
        "cell_m": bound.details["cell_m"],
    }


def _resident_mb() -> float:
    """This process's resident memory now (Linux /proc), MB."""
    with open("/proc/self/statm") as statm:
        pages = int(statm.read().split()[1])
    return pages * resource.getpagesize() / 2**20


def scaling(scheme: str, users, exact_up_to: int) -> None:
    from solvers.bound import EXACT_MAX_USERS

    limit = max(EXACT_MAX_USERS, exact_up_to)
    print(f"bound against K, random layout 0, {scheme.upper()} (each run in a fresh process)")
    print(
        f"  {'K':>4} | {'exact':>9} {'s':>7} {'peak MB':>8} {'cell m':>6} | "
        f"{'relaxed':>9} {'s':>7} {'peak MB':>8} | relaxed/exact"
    )
    for k in users:
        rows = {}
        for method in ("exact", "relaxed"):
            if method == "exact" and k > limit:
                continue
            command = [sys.executable, __file__, "--one", str(k), scheme, method, str(exact_up_to)]
            done = subprocess.run(command, capture_output=True, text=True, check=True)
            rows[method] = json.loads(done.stdout.splitlines()[-1])
        relaxed = rows["relaxed"]
        if "exact" in rows:
            exact = rows["exact"]
            left = (
                f"{exact['value']:9.4f} {exact['seconds']:7.2f} {exact['peak_mb']:8.0f} "
                f"{exact['cell_m']:6.1f}"
            )
            ratio = f"{relaxed['value'] / exact['value']:.3f}"
        else:
            left, ratio = f"{'(K > ' + str(limit) + ': refused)':>32}", "-"
        print(
            f"  {k:>4} | {left} | {relaxed['value']:9.4f} {relaxed['seconds']:7.2f} "
            f"{relaxed['peak_mb']:8.0f} | {ratio}"
        )
        if k == 100:
            met = (
                relaxed["seconds"] <= TARGET_LARGE_K_SECONDS
                and relaxed["peak_mb"] <= TARGET_LARGE_K_MB
            )
            print(
                f"  K = 100: {relaxed['seconds']:.1f} s, {relaxed['peak_mb']:.0f} MB peak "
                f"({relaxed['added_mb']:.0f} MB over the imports); target <= "
                f"{TARGET_LARGE_K_SECONDS:.0f} s and <= {TARGET_LARGE_K_MB:.0f} MB: "
                f"{'met' if met else 'NOT met'}"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scheme", choices=["noma", "tdma", "both"], default="both")
    parser.add_argument("--no-sca", action="store_true", help="skip SCA/BCD (about 10 s each)")
    parser.add_argument(
        "--scaling", action="store_true", help="time and memory against K, exact vs relaxed"
    )
    parser.add_argument(
        "--users",
        default=",".join(map(str, SCALING_USERS)),
        help="K values of --scaling, comma-separated",
    )
    parser.add_argument(
        "--exact-up-to",
        type=int,
        default=0,
        help="run the exact method up to this K in --scaling (beyond its limit: slow)",
    )
    parser.add_argument("--one", nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        k, scheme, method, exact_up_to = args.one
        print(json.dumps(measure_one(int(k), scheme, method, int(exact_up_to))))
        return
    schemes = ["noma", "tdma"] if args.scheme == "both" else [args.scheme]
    if args.scaling:
        users = [int(k) for k in args.users.split(",")]
        for scheme in schemes:
            scaling(scheme, users, args.exact_up_to)
        return
    scenario = Scenario()
    for scheme in schemes:
        report(scenario, scheme, with_sca=not args.no_sca)


if __name__ == "__main__":
    main()
