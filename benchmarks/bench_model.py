"""Speed of the shared model: one slot transition, a batch of environments, and `evaluate`.

    python benchmarks/bench_model.py [--repeat 7]

Prints microseconds per slot transition for K = 5 (one environment, and per environment-slot in a
batch of 1024 environments with their own random layouts) and the time of `evaluate` on 400-slot
plans, each beside its target. Times are the median of --repeat timings of many calls.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import timeit

import numpy as np

from model.evaluate import evaluate
from model.plan import Plan
from model.scenario import Scenario, random_users
from model.transition import (
    SlotState,
    initial_state,
    positions_of,
    slot_transition,
    stack_positions,
)


def median_seconds(call, number: int, repeat: int) -> float:
    return statistics.median(timeit.repeat(call, number=number, repeat=repeat)) / number


def random_walk_plan(scenario: Scenario, rng: np.random.Generator, slots: int) -> Plan:
    """A 400-slot plan inside the flight envelope, every user transmitting and computing."""
    steps = rng.normal(size=(slots, 3))
    steps *= rng.uniform(0, 9.5, (slots, 1)) / np.linalg.norm(steps, axis=1, keepdims=True)
    steps[:, 2] *= 0.1
    positions = scenario.uav_start + np.vstack([np.zeros(3), np.cumsum(steps, axis=0)])
    positions[:, 2] = np.clip(positions[:, 2], scenario.min_altitude_m, scenario.max_altitude_m)
    k = scenario.num_users
    return Plan(positions, rng.uniform(0, 0.1, (slots, k)), rng.uniform(0, 1e8, (slots, k)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    scenario = Scenario()
    k = scenario.num_users

    # One environment: the call an environment's step makes.
    pos = positions_of(scenario)
    state = initial_state(scenario)
    next_position = state.position_m + np.array([6.0, -4.0, 1.0])
    power, cpu = np.full(k, 0.08), np.full(k, 0.9e8)
    single = median_seconds(
        lambda: slot_transition(scenario, pos, state, next_position, power, cpu),
        number=4000,
        repeat=args.repeat,
    )

    # A batch of 1024 environments, each with its own random layout.
    batch = 1024
    batch_positions = stack_positions(
        positions_of(scenario, random_users(scenario, rng)) for _ in range(batch)
    )
    base = initial_state(scenario, (batch,))
    batch_state = SlotState(
        base.position_m + rng.uniform(-5, 5, (batch, 3)) * [40, 40, 0],
        base.remaining_bits * rng.uniform(0.2, 1.0, (batch, k)),
        base.uav_energy_left_j,
    )
    batch_next = batch_state.position_m + rng.uniform(-7, 7, (batch, 3))
    batch_power = rng.uniform(0, 0.1, (batch, k))
    batch_cpu = rng.uniform(0, 1e8, (batch, k))
    batched = median_seconds(
        lambda: slot_transition(
            scenario, batch_positions, batch_state, batch_next, batch_power, batch_cpu
        ),
        number=50,
        repeat=args.repeat,
    )

    # evaluate of 400-slot plans: full-size tasks (few users finish), and tasks sized so that
    # every user finishes at its own slot, the fixed point's hardest case.
    plan = random_walk_plan(scenario, rng, 400)
    small = dataclasses.replace(scenario, task_bits=2.5e7)
    results = {}
    for name, judged in (("L_k = 100 Mbit", scenario), ("L_k = 25 Mbit", small)):
        result = evaluate(judged, plan)
        seconds = median_seconds(lambda judged=judged: evaluate(judged, plan), 10, args.repeat)
        finished = int((result.user_unfinished_bits == 0).sum())
        results[name] = (seconds, result.trace.passes, finished)

    print(f"uavmec model benchmark (K = {k}, median of {args.repeat} timings)")
    print(f"  one slot transition, one environment      {single * 1e6:8.1f} us   target <= 30 us")
    print(
        f"  one slot transition, batch of {batch}         {batched * 1e6 / batch:8.3f} us per "
        "environment-slot   target <= 1 us"
    )
    print(f"    (whole batch step {batched * 1e3:.2f} ms)")
    for name, (seconds, passes, finished) in results.items():
        print(
            f"  evaluate, 400-slot plan, {name:<15}  {seconds * 1e3:8.2f} ms   target <= 15 ms"
            f"   ({passes} passes, {finished}/{k} users finish)"
        )
    print(f"  for reference, 400 sequential slot transitions: {400 * single * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
