"""The greedy policies of the DDPG runs in runs/, judged by `evaluate`: runs/summary.csv.

    python runs/summarize_runs.py [RUN_DIR ...]

For each run directory (default: every runs/ddpg-*, shielded, and runs/paper-agent/ddpg-*, the
paper's unshielded agent), the final policy's greedy episode is
exported as a plan and judged by `model.evaluate.evaluate` on the run's scenario and scheme; the
table holds the cost, energy, delay, unfinished data, every violation count, the episodes and
steps trained and the training wall time; it is printed as well.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd

from drl import LOG_FILE, greedy_plan, load_agent
from model.evaluate import evaluate

RUNS = Path(__file__).resolve().parent


def summarize(run_dir: Path) -> dict:
    agent = load_agent(run_dir)
    plan = greedy_plan(agent)
    result = evaluate(agent.scenario, plan, agent.scheme)
    log = pd.read_csv(run_dir / LOG_FILE)
    row = {
        "run": str(run_dir.relative_to(RUNS)) if run_dir.is_relative_to(RUNS) else run_dir.name,
        "shield": agent.config.shield,
        "scheme": agent.scheme,
        "seed": agent.config.seed,
        "episodes": agent.episodes,
        "steps": int(log["steps"].sum()),
        "training_min": float(log["wall_time_s"].iloc[-1]) / 60,
    }
    row.update(result.table_row())  # the columns of every study table
    return row


def main() -> None:
    dirs = [Path(arg).resolve() for arg in sys.argv[1:]] or [
        *sorted(RUNS.glob("ddpg-*")),
        *sorted((RUNS / "paper-agent").glob("ddpg-*")),
    ]
    finished = []
    for run_dir in dirs:
        if not (run_dir / "policy.pt").exists():
            continue
        agent = load_agent(run_dir)
        if agent.episodes < agent.config.episodes:
            print(f"{run_dir}: {agent.episodes} of {agent.config.episodes} episodes, left out")
            continue
        finished.append(run_dir)
    table = pd.DataFrame([summarize(d) for d in finished])
    table.to_csv(RUNS / "summary.csv", index=False)
    shown = table.drop(columns=["uav_energy_J"]).round(
        {"training_min": 1, "cost": 2, "energy_J": 2, "delay_s": 1}
    )
    print(shown.to_string(index=False))


if __name__ == "__main__":
    main()
