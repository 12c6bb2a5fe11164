"""Parallel speed-up of the studies harness: one worker against two on a CPU-bound grid.

    python benchmarks/bench_studies.py [--method sca] [--cells 8] [--preset quick]

Runs the same grid (one method, NOMA, seeded random layouts) in fresh study directories with one
worker and with two, prints both wall times and the speed-up (target >= 1.8x on a 2-core
machine), and checks the two tables agree in every column but the timings.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import pandas as pd

from model.scenario import Scenario
from studies.grid import Cell, Execution, prepare_study_dir, run_grid
from studies.methods import method_names, run_cell
from studies.presets import method_settings

TIMING_COLUMNS = ["solve_time_s", "decision_time_us"]


def timed_grid(study_dir: Path, cells, config, workers: int) -> tuple[float, pd.DataFrame]:
    prepare_study_dir(study_dir, Scenario(), config)
    start = time.perf_counter()
    rows = run_grid(cells, run_cell, study_dir, config, Execution(workers=workers, progress=False))
    return time.perf_counter() - start, pd.DataFrame(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--method", default="sca", choices=method_names())
    parser.add_argument("--cells", type=int, default=8)
    parser.add_argument("--preset", default="quick")
    args = parser.parse_args()
    config = {
        "study": "bench",
        "preset": args.preset,
        "methods": method_settings(args.preset, [args.method]),
    }
    cells = [Cell(args.method, "noma", f"random-{i}", 0) for i in range(args.cells)]
    with tempfile.TemporaryDirectory() as scratch:
        one, table_one = timed_grid(Path(scratch) / "one", cells, config, workers=1)
        two, table_two = timed_grid(Path(scratch) / "two", cells, config, workers=2)
    same = table_one.drop(columns=TIMING_COLUMNS).equals(table_two.drop(columns=TIMING_COLUMNS))
    print(f"grid: {args.cells} cells of {args.method} ({args.preset} settings), NOMA")
    print(f"  1 worker   {one:8.2f} s")
    print(f"  2 workers  {two:8.2f} s")
    print(f"  speed-up   {one / two:8.2f}x   target >= 1.8x")
    print(f"  tables identical apart from timings: {same}")


if __name__ == "__main__":
    main()
