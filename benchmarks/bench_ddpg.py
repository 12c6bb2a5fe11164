"""Training throughput of uavmec's DDPG against stable-baselines3's, and the floor under it.

    python benchmarks/bench_ddpg.py [--steps 1500] [--threads 1 2] [--num-envs 16] [--only-envs]

Side by side in one run, on the same environment (the paper's scenario, NOMA) with the same
networks (64-128-256-256-128-64, ReLU), buffer (10 000), batch (128), learning start (128) and
one gradient step per environment step, for each torch thread count:

- training throughput in environment steps per second of `drl.train` and of
  `stable_baselines3.DDPG.learn`, each timed over the same number of steps once learning runs
  (after about one episode), in a fresh process per measurement (the target is >= 1.5x
  stable-baselines3's at the same thread count), and, for reference, uavmec with autograd
  forming its gradients (``DDPGConfig(backward="autograd")``) and stable-baselines3 with
  subnormal floats flushed to zero as uavmec's update runs;
- the floor: FLOPs of one training step over the GEMM throughput measured on the step's own
  matrix shapes, beside the measured step time (target: within 1.5x of the floor);
- the breakdown of uavmec's step into its update (with either backward) and its
  collect-and-store part;
- the greedy policy's decision latency per slot (target <= 200 us);
- the paper's budget (1000 episodes) extrapolated from the measured rate and episode length;
- with many environments (`--num-envs`, 16 by default; the general policy's setting: random
  layouts, the general observation), `drl.train` with ``DDPGConfig(num_envs=N)`` against
  stable-baselines3's DDPG on a `DummyVecEnv` of N of the same environments, one gradient step
  per step of all (target >= 2x, denormals flushed), the share of a training step spent
  collecting and storing (target <= 10%), and the safety layer per environment-slot batched
  over N and over 64 (target <= 100 us).
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import multiprocessing
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from drl import (
    LOG_FILE,
    DDPGAgent,
    DDPGConfig,
    ReplayBuffer,
    UavMecEnv,
    action_size,
    observation_size,
    train,
)
from model.scenario import Scenario

HIDDEN = (64, 128, 256, 256, 128, 64)
BATCH = 128
PAPER_EPISODES = 1000
WARM_UP_STEPS = 250  # about one episode: past the 128 steps before learning starts


# --- FLOPs and the floor ----------------------------------------------------------------------
def layer_sizes(num_users: int) -> tuple[list[int], list[int]]:
    """The actor's and the critic's layer widths, input to output."""
    obs, act = observation_size(num_users), action_size(num_users)
    return [obs, *HIDDEN, act], [obs + act, *HIDDEN, 1]


def step_gemms(num_users: int, *, critic_weight_grads_in_actor_step: bool) -> list[tuple]:
    """The matrix products (m, k, n) of one DDPG training step on a batch.

    Forward of layer in -> out: (B, in) x (in, out); its weight gradient (out, B) x (B, in); its
    input gradient (B, out) x (out, in), not needed for a network's first layer unless the
    gradient with respect to the input is the point (the critic's, for the actor's step).
    """
    actor, critic = layer_sizes(num_users)

    def forward(sizes):
        return [(BATCH, i, o) for i, o in itertools.pairwise(sizes)]

    def weight_grads(sizes):
        return [(o, BATCH, i) for i, o in itertools.pairwise(sizes)]

    def input_grads(sizes, first_layer: bool):
        pairs = list(itertools.pairwise(sizes))
        return [(BATCH, o, i) for i, o in (pairs if first_layer else pairs[1:])]

    gemms = forward(actor) + forward(critic)  # the target y: mu'(s'), Q'(s', mu'(s'))
    gemms += forward(critic) + weight_grads(critic) + input_grads(critic, False)  # critic step
    gemms += forward(actor) + forward(critic) + input_grads(critic, True)  # actor step ...
    if critic_weight_grads_in_actor_step:  # ... as autograd does it by default
        gemms += weight_grads(critic)
    gemms += weight_grads(actor) + input_grads(actor, False)
    return gemms


def gemm_flops(gemms) -> float:
    return float(sum(2 * m * k * n for m, k, n in gemms))


def measured_gemm_seconds(gemms, repeat: int = 50) -> float:
    """Time of the step's matrix products back to back, each on its own preallocated operands."""
    operands = [(torch.rand(m, k), torch.rand(k, n), torch.empty(m, n)) for m, k, n in gemms]

    def run():
        for a, b, out in operands:
            torch.mm(a, b, out=out)

    for _ in range(5):
        run()
    timings = []
    for _ in range(repeat):
        start = time.perf_counter()
        run()
        timings.append(time.perf_counter() - start)
    return statistics.median(timings)


# --- throughput ---------------------------------------------------------------------------------
def uavmec_rate(steps: int, backward: str = "manual", seed: int = 0) -> tuple[float, float]:
    """Steps per second of `drl.train` after its first episode, and the mean episode length.

    The clock runs from the end of the first episode (learning has started) to the end of the
    episode that reaches `steps` more; per-episode work (evaluation, log, checkpoints) counts.
    """
    config = DDPGConfig(episodes=10**6, seed=seed, backward=backward)
    marks: list[tuple[float, int]] = []

    def mark(row: dict) -> bool:  # stops the run once `steps` steps are timed
        taken = (marks[-1][1] if marks else 0) + int(row["steps"])
        marks.append((time.perf_counter(), taken))
        return taken - marks[0][1] < steps

    with tempfile.TemporaryDirectory() as directory:
        out = Path(directory) / "run"
        train(Scenario(), "noma", config, out, progress=False, callback=mark)
        episode_steps = float(pd.read_csv(out / LOG_FILE)["steps"].mean())
    (start, first), (end, last) = marks[0], marks[-1]
    return (last - first) / (end - start), episode_steps


def stable_baselines3_rate(steps: int, *, flush_denormal: bool, seed: int = 0) -> float:
    """Steps per second of stable-baselines3's DDPG.learn on the same problem, after a warm-up."""
    from stable_baselines3 import DDPG
    from stable_baselines3.common.noise import NormalActionNoise

    if flush_denormal:  # before any torch work, so that torch's worker threads flush too
        torch.set_flush_denormal(True)
    env = UavMecEnv(Scenario(), "noma")
    k = action_size(Scenario().num_users)
    model = DDPG(
        "MlpPolicy",
        env,
        learning_rate=1e-4,
        buffer_size=10_000,
        learning_starts=BATCH,
        batch_size=BATCH,
        tau=0.001,
        gamma=0.99,
        train_freq=1,
        gradient_steps=1,
        action_noise=NormalActionNoise(np.zeros(k), np.full(k, 0.3)),
        policy_kwargs={"net_arch": list(HIDDEN), "activation_fn": torch.nn.ReLU},
        seed=seed,
        device="cpu",
    )
    model.learn(total_timesteps=WARM_UP_STEPS)  # past learning_starts, as uavmec's first episode
    start = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    rate = steps / (time.perf_counter() - start)
    torch.set_flush_denormal(False)
    return rate


# --- many environments ------------------------------------------------------------------------
def vector_config(num_envs: int, **changes) -> DDPGConfig:
    """The general policy's training setting with `num_envs` environments: random layouts, the
    general observation, the shifted power action, the layer and its shaping."""
    return DDPGConfig(
        episodes=10**6, num_envs=num_envs, random_layout=True, observation="general",
        power_action="shifted", **changes,
    )  # fmt: skip


class _Enough(Exception):
    """Raised from inside the training loop once the timed steps are done."""


def uavmec_vector_rate(steps: int, num_envs: int, warm_up: int = 40) -> float:
    """Environment steps per second of `drl.train` with `num_envs` environments: the clock runs
    over `steps` environment steps (steps / num_envs steps of the batch) after `warm_up` steps of
    the batch, once learning runs; episode ends, logs and checkpoints included."""
    from drl import vector_env

    calls: list[float] = []
    vector_steps = warm_up + -(-steps // num_envs)
    step = vector_env.UavMecVectorEnv.step

    def counted(self, actions):
        calls.append(time.perf_counter())
        if len(calls) > vector_steps:
            raise _Enough
        return step(self, actions)

    vector_env.UavMecVectorEnv.step = counted  # a fresh process per measurement: no undo needed
    with tempfile.TemporaryDirectory() as directory, contextlib.suppress(_Enough):
        train(Scenario(), "noma", vector_config(num_envs), Path(directory) / "run",
              progress=False)  # fmt: skip
    return (vector_steps - warm_up) * num_envs / (calls[-1] - calls[warm_up])


def stable_baselines3_vector_rate(steps: int, num_envs: int, *, flush_denormal: bool) -> float:
    """Steps per second of stable-baselines3's DDPG on a `DummyVecEnv` of `num_envs` of the same
    environments (`drl.runs.environment_of` of the same configuration), one gradient step per
    step of all, after a warm-up."""
    from stable_baselines3 import DDPG
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.vec_env import DummyVecEnv

    from drl.runs import environment_of

    if flush_denormal:
        torch.set_flush_denormal(True)
    config = vector_config(num_envs)
    envs = DummyVecEnv(
        [lambda: environment_of(config, Scenario(), "noma", random_layout=True)] * num_envs
    )
    k = action_size(Scenario().num_users)
    model = DDPG(
        "MlpPolicy", envs, learning_rate=1e-4, buffer_size=10_000, learning_starts=BATCH,
        batch_size=BATCH, tau=0.001, gamma=0.99, train_freq=1, gradient_steps=1,
        action_noise=NormalActionNoise(np.zeros(k), np.full(k, 0.3)),
        policy_kwargs={"net_arch": list(HIDDEN), "activation_fn": torch.nn.ReLU}, seed=0,
        device="cpu",
    )  # fmt: skip
    model.learn(total_timesteps=40 * num_envs)
    start = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    rate = steps / (time.perf_counter() - start)
    torch.set_flush_denormal(False)
    return rate


@contextlib.contextmanager
def layer_timed(module, seconds: list[float]):
    """Within the block, every call of `module.shield_decision` (the safety layer as that module
    calls it) appends its wall time to `seconds`; the layer is put back after."""
    decide = module.shield_decision

    def timed_decision(*args, **kwargs):
        start = time.perf_counter()
        decision = decide(*args, **kwargs)
        seconds.append(time.perf_counter() - start)
        return decision

    module.shield_decision = timed_decision
    try:
        yield
    finally:
        module.shield_decision = decide


def vector_breakdown(num_envs: int, repeat: int = 200) -> tuple[float, float, float]:
    """Median milliseconds of one update and of one collect-and-store step of `num_envs`
    environments (the actor's batch, the batched step, the buffer's batch), and the safety
    layer's microseconds per environment-slot inside that step."""
    from drl import vector_env
    from drl.runs import stored_next_observation, vector_environment_of

    config = vector_config(num_envs)
    k = Scenario().num_users
    torch.manual_seed(0)
    inputs = observation_size(k, "general")
    agent = DDPGAgent(inputs, action_size(k), config)
    buffer = ReplayBuffer(10_000, inputs, action_size(k), np.random.default_rng(0))
    envs = vector_environment_of(config, Scenario(), "noma")
    layer_s: list[float] = []
    with layer_timed(vector_env, layer_s):
        rng = np.random.default_rng(1)
        observation, _ = envs.reset(seed=0)

        def collect():
            nonlocal observation
            action = agent.explore_batch(observation, 0.3, rng)
            next_observation, reward, terminated, truncated, info = envs.step(action)
            final = stored_next_observation(terminated | truncated, next_observation, info)
            buffer.add_batch(observation, action, reward, final, terminated)
            observation = next_observation

        for _ in range(max(1, 2 * BATCH // num_envs)):
            collect()
        for _ in range(100):
            collect()
            agent.update(buffer.sample(BATCH))
        layer_s.clear()
        update_ms, collect_ms = _timed_steps(agent, buffer, collect, repeat)
    layer_us = 1e6 * statistics.median(layer_s) / num_envs
    return update_ms, collect_ms, layer_us


def _timed_steps(agent, buffer, collect, repeat: int) -> tuple[float, float]:
    """Median milliseconds of an update and of a `collect()` over `repeat` alternations."""
    update, collecting = [], []
    for _ in range(repeat):
        start = time.perf_counter()
        agent.update(buffer.sample(BATCH))
        middle = time.perf_counter()
        collect()
        update.append(middle - start)
        collecting.append(time.perf_counter() - middle)
    return 1e3 * statistics.median(update), 1e3 * statistics.median(collecting)


def update_and_collect_ms(repeat: int = 300, backward: str = "manual") -> tuple[float, float]:
    """Median time of one update and of one collect-and-store step, in milliseconds."""
    scenario = Scenario()
    k = scenario.num_users
    torch.manual_seed(0)
    agent = DDPGAgent(observation_size(k), action_size(k), DDPGConfig(backward=backward))
    buffer = ReplayBuffer(10_000, observation_size(k), action_size(k), np.random.default_rng(0))
    env = UavMecEnv(scenario)
    rng = np.random.default_rng(1)
    observation, _ = env.reset()

    def collect():
        nonlocal observation
        action = agent.explore(observation, 0.3, rng)
        next_observation, reward, terminated, truncated, _ = env.step(action)
        buffer.add(observation, action, reward, next_observation, terminated)
        observation = env.reset()[0] if terminated or truncated else next_observation

    for _ in range(1000):
        collect()
        agent.update(buffer.sample(BATCH))
    return _timed_steps(agent, buffer, collect, repeat)


def greedy_latency_us(repeat: int = 3000) -> float:
    """Median time of the greedy policy's decision for one slot (observation in, action out)."""
    k = Scenario().num_users
    agent = DDPGAgent(observation_size(k), action_size(k), DDPGConfig())
    observation, _ = UavMecEnv().reset()
    for _ in range(100):
        agent.greedy_action(observation)
    timings = []
    for _ in range(repeat):
        start = time.perf_counter_ns()
        agent.greedy_action(observation)
        timings.append(time.perf_counter_ns() - start)
    return statistics.median(timings) / 1e3


def environment_step_us(slots: int = 3000) -> tuple[float, float, float]:
    """Median microseconds per environment step with and without the safety layer, on the same
    uniformly random actions (the paper's scenario, NOMA, K = 5), and of the layer's own call
    (`solvers.safety.shield_decision`) in the shielded steps."""

    actions = np.random.default_rng(0).uniform(size=(slots, action_size(Scenario().num_users)))
    actions = actions.astype(np.float32)
    layer_s: list[float] = []
    medians = []
    for shield in ("safe", "none"):
        env = UavMecEnv(Scenario(), "noma", shield=shield)
        env.reset(seed=0)
        per_step = []
        timing = layer_timed(sys.modules[UavMecEnv.__module__], layer_s)
        with timing if shield == "safe" else contextlib.nullcontext():
            for action in actions:
                start = time.perf_counter()
                _, _, terminated, truncated, _ = env.step(action)
                per_step.append(time.perf_counter() - start)
                if terminated or truncated:
                    env.reset()
        medians.append(1e6 * statistics.median(per_step))
    return medians[0], medians[1], 1e6 * statistics.median(layer_s)


def measure(what: str, threads: int, steps: int):
    """One measurement in this process: torch's threads are set before any torch work."""
    torch.set_num_threads(threads)
    # torch.optim's first optimiser imports torch._dynamo (seconds): not what is measured.
    torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))])
    if what == "uavmec":
        return uavmec_rate(steps)
    if what == "uavmec-autograd":
        return uavmec_rate(steps, backward="autograd")
    if what == "sb3":
        return stable_baselines3_rate(steps, flush_denormal=False)
    if what == "sb3-flushed":
        return stable_baselines3_rate(steps, flush_denormal=True)
    if what == "breakdown":
        return update_and_collect_ms()
    if what == "breakdown-autograd":
        return update_and_collect_ms(backward="autograd")
    if what == "latency":
        return greedy_latency_us()
    if what == "environment":
        return environment_step_us()
    if what.startswith(("uavmec-envs-", "sb3-envs-", "sb3-flushed-envs-", "breakdown-envs-")):
        kind, num_envs = what.rsplit("-envs-", 1)
        num_envs = int(num_envs)
        if kind == "uavmec":
            return uavmec_vector_rate(steps, num_envs)
        if kind == "breakdown":
            return vector_breakdown(num_envs)
        return stable_baselines3_vector_rate(steps, num_envs, flush_denormal=kind == "sb3-flushed")
    if what == "gemm":
        return measured_gemm_seconds(
            step_gemms(Scenario().num_users, critic_weight_grads_in_actor_step=True)
        )
    raise ValueError(what)


def in_fresh_process(pool, what: str, threads: int, steps: int, repeat: int):
    """The median of `repeat` measurements, each in a fresh process.

    torch keeps the worker threads it starts first, with the floating-point mode they were
    started in, so each measurement gets a process of its own.
    """
    results = [pool.apply(measure, (what, threads, steps)) for _ in range(repeat)]
    if isinstance(results[0], tuple):
        return tuple(statistics.median(r[i] for r in results) for i in range(len(results[0])))
    return statistics.median(results)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1500, help="training steps per measurement")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--repeat", type=int, default=3, help="measurements per figure (median)")
    parser.add_argument(
        "--num-envs", type=int, nargs="*", default=[16],
        help="environments of the vectorised comparison (none: skip it)",
    )  # fmt: skip
    parser.add_argument(
        "--only-envs", action="store_true", help="only the vectorised comparison"
    )  # fmt: skip
    args = parser.parse_args()
    if args.only_envs:
        vector_comparison(args)
        return
    k = Scenario().num_users
    ours_gemms = step_gemms(k, critic_weight_grads_in_actor_step=False)
    full_gemms = step_gemms(k, critic_weight_grads_in_actor_step=True)
    print(
        f"one training step, batch {BATCH}: {gemm_flops(full_gemms) / 1e9:.3f} GFLOP as autograd "
        f"computes it (stable-baselines3), {gemm_flops(ours_gemms) / 1e9:.3f} GFLOP in uavmec "
        "(no critic weight gradients in the actor's step)"
    )
    context = multiprocessing.get_context("spawn")
    for threads in args.threads:
        with context.Pool(1, maxtasksperchild=1) as pool:
            measured = {
                what: in_fresh_process(pool, what, threads, args.steps, args.repeat)
                for what in (
                    "gemm",
                    "uavmec",
                    "uavmec-autograd",
                    "sb3",
                    "sb3-flushed",
                    "breakdown",
                    "breakdown-autograd",
                    "latency",
                    "environment",
                )
            }
        seconds, (ours, episode_steps) = measured["gemm"], measured["uavmec"]
        ours_autograd, _ = measured["uavmec-autograd"]
        theirs, theirs_flushed = measured["sb3"], measured["sb3-flushed"]
        update_ms, collect_ms = measured["breakdown"]
        update_autograd_ms, _ = measured["breakdown-autograd"]
        latency_us = measured["latency"]
        shielded_us, unshielded_us, layer_us = measured["environment"]
        throughput = gemm_flops(full_gemms) / seconds
        floor_full_ms = 1e3 * seconds
        floor_ours_ms = 1e3 * gemm_flops(ours_gemms) / throughput
        step_ms = 1e3 / ours
        budget_h = PAPER_EPISODES * episode_steps / ours / 3600
        print(f"\n--- {threads} torch thread(s), medians of {args.repeat} fresh processes ---")
        print(f"GEMM throughput on the step's shapes      {throughput / 1e9:7.1f} GFLOP/s")
        print(
            f"floor (FLOPs / throughput)                {floor_full_ms:7.2f} ms (0.42 GFLOP), "
            f"{floor_ours_ms:.2f} ms (uavmec's GFLOP)"
        )
        print(f"uavmec DDPG                               {ours:7.1f} steps/s")
        print(f"uavmec DDPG, autograd backward            {ours_autograd:7.1f} steps/s")
        print(f"stable-baselines3 DDPG                    {theirs:7.1f} steps/s")
        print(f"stable-baselines3 DDPG, denormals flushed {theirs_flushed:7.1f} steps/s")
        print(f"speed-up over stable-baselines3           {ours / theirs:7.2f}x (target >= 1.5x)")
        print(f"  with the autograd backward              {ours_autograd / theirs:7.2f}x")
        print(
            f"uavmec step time                          {step_ms:7.2f} ms = "
            f"{step_ms / floor_full_ms:.2f}x the floor of 0.42 GFLOP, "
            f"{step_ms / floor_ours_ms:.2f}x that of uavmec's (target <= 1.5x)"
        )
        print(
            f"  of which the update                     {update_ms:7.2f} ms "
            f"({update_ms / floor_ours_ms:.2f}x uavmec's floor; "
            f"{update_autograd_ms:.2f} ms with the autograd backward)"
        )
        print(f"  of which collect and store              {collect_ms:7.2f} ms")
        print(f"greedy decision per slot                  {latency_us:7.1f} us (target <= 200 us)")
        print(
            f"environment step, random actions          {shielded_us:7.1f} us with the safety "
            f"layer, {unshielded_us:.1f} us without; the layer's call {layer_us:.1f} us "
            "(target <= 100 us)"
        )
        print(
            f"paper budget, {PAPER_EPISODES} episodes x {episode_steps:.0f} slots  "
            f"{budget_h:7.2f} h at this rate"
        )
    vector_comparison(args)


def vector_comparison(args) -> None:
    """uavmec's vectorised training against stable-baselines3's DDPG on a `DummyVecEnv` of as
    many of the same environments (the general policy's setting), side by side."""
    context = multiprocessing.get_context("spawn")
    for threads in args.threads:
        for num_envs in args.num_envs:
            steps = args.steps * 4  # environment steps: a few hundred steps of the batch
            with context.Pool(1, maxtasksperchild=1) as pool:
                measured = {
                    what: in_fresh_process(
                        pool, f"{what}-envs-{num_envs}", threads, steps, args.repeat
                    )
                    for what in ("uavmec", "sb3", "sb3-flushed", "breakdown")
                }
                layer_64 = in_fresh_process(pool, "breakdown-envs-64", threads, steps, 1)[2]
            ours, theirs, flushed = measured["uavmec"], measured["sb3"], measured["sb3-flushed"]
            update_ms, collect_ms, layer_us = measured["breakdown"]
            print(
                f"\n--- {num_envs} environments (general policy's setting), {threads} torch "
                f"thread(s), medians of {args.repeat} fresh processes ---"
            )
            print(f"uavmec DDPG, UavMecVectorEnv           {ours:8.1f} steps/s")
            print(f"stable-baselines3 DDPG, DummyVecEnv    {theirs:8.1f} steps/s")
            print(f"  with denormals flushed               {flushed:8.1f} steps/s")
            print(
                f"speed-up over stable-baselines3        {ours / flushed:8.2f}x flushed, "
                f"{ours / theirs:.2f}x unflushed (target >= 2x)"
            )
            print(
                f"one step of all: update {update_ms:.2f} ms, collect and store {collect_ms:.2f} "
                f"ms = {collect_ms / (update_ms + collect_ms):.1%} of the step (target <= 10%)"
            )
            print(
                f"safety layer per environment-slot      {layer_us:8.1f} us batched over "
                f"{num_envs}, {layer_64:.1f} us over 64 (target <= 100 us)"
            )


if __name__ == "__main__":
    main()
