"""Speed of one environment step, and what the constraint registry costs in it.

    python benchmarks/bench_env_step.py [--repeat 15]

Prints, for the paper's scenario (K = 5, NOMA):

- microseconds per `UavMecEnv.step` with uniformly random actions (the episode restarts when it
  ends), the median of --repeat timings;
- side by side, interleaved so that the load of the machine falls on both alike: the
  ``violates_<kind>`` info flags as the environment builds them from `model.constraints` (one
  loop over the registry) and as they were written out by hand, kind by kind, before the
  registry existed (the peer). The difference is what the registry adds to a step.
"""

from __future__ import annotations

import argparse
import statistics
import timeit

import numpy as np

from drl.env import UavMecEnv, _violation_flags
from model.transition import slot_transition


def hand_written_flags(violations, uav_energy_overrun_j) -> dict[str, bool]:
    """The info flags as `drl/env.py` wrote them before the registry (commit 5090d05)."""
    return {
        "violates_speed": bool(violations.speed > 0.0),
        "violates_altitude": bool(violations.altitude > 0.0),
        "violates_collision": bool(violations.collision > 0.0),
        "violates_secrecy": bool(violations.secrecy.any()),
        "violates_uav_cpu": bool(violations.uav_cpu > 0.0),
        "violates_uav_energy": bool(uav_energy_overrun_j > 0.0),
        "violates_power": bool(violations.power.any()),
        "violates_frequency": bool(violations.frequency.any()),
    }


def step_us(env: UavMecEnv, actions: np.ndarray, repeat: int) -> float:
    def run():
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()

    env.reset(seed=0)
    return statistics.median(timeit.repeat(run, number=1, repeat=repeat)) / len(actions) * 1e6


def flag_us(repeat: int) -> tuple[float, float]:
    env = UavMecEnv()
    env.reset(seed=0)
    state = env._state
    k = env.scenario.num_users
    outcome = slot_transition(
        env.episode_scenario, env._positions, state, state.position_m, np.full(k, 0.05),
        np.full(k, 1e8),
    )  # fmt: skip
    violations, overrun = outcome.flows.violations, outcome.uav_energy_overrun_j
    if _violation_flags(violations, overrun) != hand_written_flags(violations, overrun):
        raise SystemExit("the registry's flags differ from the hand-written ones")
    number = 5000
    registry, hand = [], []
    for _ in range(repeat):
        registry.append(timeit.timeit(lambda: _violation_flags(violations, overrun), number=number))
        hand.append(timeit.timeit(lambda: hand_written_flags(violations, overrun), number=number))
    return (statistics.median(registry) / number * 1e6, statistics.median(hand) / number * 1e6)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=15)
    args = parser.parse_args()
    env = UavMecEnv(max_slots=10**6)
    rng = np.random.default_rng(0)
    actions = rng.uniform(0.0, 1.0, (1000, env.action_space.shape[0])).astype(np.float32)
    print(f"environment step (K = 5, NOMA): {step_us(env, actions, args.repeat):.1f} us")
    registry, hand = flag_us(args.repeat)
    print(
        f"info flags: from the registry {registry:.2f} us, hand-written {hand:.2f} us "
        f"(difference {registry - hand:+.2f} us a step)"
    )


if __name__ == "__main__":
    main()
