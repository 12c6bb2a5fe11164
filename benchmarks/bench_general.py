"""Time to a plan of the shipped general policy against SCA/BCD's solve, on held-out layouts.

    python benchmarks/bench_general.py [--layouts 5] [--sca-layouts 2] [--runs-dir runs/general]

Side by side in one run, one torch thread, for each scheme with a shipped policy
(``runs/general/<scheme>/best_policy.pt``):

- one decision: the actor's forward pass on one observation (`TrainedAgent.greedy_action`),
  median of 2000, timed as the studies time `decision_time_us` (target <= 1 ms);
- a whole plan: `drl.greedy_episode` on a held-out layout, the environment and the safety layer
  included (target <= 0.5 s), median over `--layouts` layouts;
- SCA/BCD's solve on the first `--sca-layouts` of the same layouts (`solvers.sca.optimize`, its
  default 20 rounds), and the general policy's cost over SCA/BCD's there.

The layouts are ``random-0``, ``random-1``, ...: held-out seeds (`drl.general`), never trained on.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from drl import BEST_POLICY_FILE, greedy_episode, load_agent
from drl.general import HELD_OUT_LAYOUT_SEEDS
from model.scenario import Scenario, with_random_users
from studies.methods import _decision_time_us as decision_time_us  # the studies' own timing

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layouts", type=int, default=5)
    parser.add_argument("--sca-layouts", type=int, default=2)
    parser.add_argument("--runs-dir", type=Path, default=ROOT / "runs" / "general")
    args = parser.parse_args()
    torch.set_num_threads(1)
    from solvers.sca import SCASettings, optimize

    base = Scenario()
    seeds = HELD_OUT_LAYOUT_SEEDS[: args.layouts]
    print(f"one torch thread; layouts random-{seeds[0]} .. random-{seeds[-1]} (held out)")
    header = (
        f"{'scheme':6} {'decision (us)':>14} {'plan (s)':>9} {'slots':>6} "
        f"{'SCA/BCD (s)':>12} {'plan / SCA':>11} {'cost / SCA':>11}"
    )
    print(header)
    for scheme in ("noma", "tdma"):
        path = args.runs_dir / scheme / BEST_POLICY_FILE
        if not path.exists():
            print(f"{scheme:6} no policy at {path}")
            continue
        agent = load_agent(path)
        plan_s, slots, costs = [], [], []
        for seed in seeds:
            scenario = with_random_users(base, seed)
            start = time.perf_counter()
            episode = greedy_episode(agent, scenario, scheme)
            plan_s.append(time.perf_counter() - start)
            slots.append(episode.plan.num_slots)
            costs.append(episode.evaluation.cost)
        observation = np.zeros(agent.actor.input_size, dtype=np.float32)
        for _ in range(50):  # warm torch's kernels up first
            agent.greedy_action(observation)
        decision = decision_time_us(agent.greedy_action, observation, repeat=2000)
        sca_s, ratios = [], []
        for i, seed in enumerate(seeds[: args.sca_layouts]):
            result = optimize(with_random_users(base, seed), scheme, SCASettings())
            sca_s.append(result.timings.total_s)
            ratios.append(costs[i] / result.evaluation.cost)
        sca = statistics.median(sca_s) if sca_s else float("nan")
        ratio = statistics.mean(ratios) if ratios else float("nan")
        plan = statistics.median(plan_s)
        print(
            f"{scheme:6} {decision:14.1f} {plan:9.3f} {int(np.median(slots)):6d} {sca:12.2f} "
            f"{plan / sca:11.4f} {ratio:11.3f}"
        )
    print("targets: one decision <= 1000 us; a whole plan <= 0.5 s")


if __name__ == "__main__":
    main()
