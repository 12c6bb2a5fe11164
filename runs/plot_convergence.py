"""Fig. 3 at the paper's budget: return and cost per episode of the DDPG runs in runs/.

    python runs/plot_convergence.py [RUN_DIR ...]

Reads each run's training log (default: every runs/ddpg-*, the shielded agent, and
runs/paper-agent/ddpg-*, the paper's unshielded one; w1 = 0.5, 1000 episodes, seeds 0-2, NOMA and
TDMA, trained by runs/train_paper_budget.sh) and writes runs/convergence.csv and
docs/figures/convergence-paper-budget.png (shown in docs/results.md), drawn as by
`uavmec study convergence`.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd

from drl import LOG_FILE
from studies.figures import plot_convergence
from studies.tables import write_csv

RUNS = Path(__file__).resolve().parent
PICTURE = RUNS.parent / "docs" / "figures" / "convergence-paper-budget.png"


def main() -> None:
    dirs = [Path(arg) for arg in sys.argv[1:]] or [
        *sorted(RUNS.glob("ddpg-*")),
        *sorted((RUNS / "paper-agent").glob("ddpg-*")),
    ]
    logs = []
    for run_dir in dirs:
        if not (run_dir / LOG_FILE).exists():
            continue
        log = pd.read_csv(run_dir / LOG_FILE)
        _, scheme, seed = run_dir.name.split("-")
        agent = "ddpg-paper" if run_dir.parent.name == "paper-agent" else "ddpg"
        label = f"{agent} {scheme.upper()}, seed {seed.removeprefix('seed')}"
        log.insert(0, "label", label)
        logs.append(log[["label", "episode", "return", "cost"]])
    table = pd.concat(logs, ignore_index=True)
    write_csv(table, RUNS / "convergence.csv")
    plot_convergence(table, PICTURE)
    print(f"wrote {RUNS / 'convergence.csv'} and {PICTURE}")


if __name__ == "__main__":
    main()
