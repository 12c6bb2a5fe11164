"""The quick compare reproduces the numbers of the code before the refactors (commit 5090d05).

`tests/data/quick_compare_5090d05.csv` is that commit's `uavmec study compare --preset quick`
runs.csv without its timing columns, its `ddpg` rows renamed `ddpg-paper` and `ddpg-shipped`
`ddpg-paper-shipped`: the unshielded agent is what `ddpg` was then. The four SCA/BCD rows were
recorded again when collision avoidance came to hold along each slot's whole flight instead of at
its ends (SCA/BCD's trajectory now keeps every segment out of the keep-out region: its costs moved
by at most 4e-8 relative, its UAV energy by up to 1.2e-3, the route round the disk being another).
The two NOMA SCA/BCD rows were recorded again when SCA/BCD's NOMA start came to count the serial
plan of the lower bound's completion order (`SCASettings.serial_start`, issue 21), a change of
result by design: paper 20.764 -> 14.116, random-0 22.755 -> 17.554 at the quick preset's rounds.

The record was made on another machine, and numpy's, libm's and torch's kernels round the last
bit differently from one CPU to another. The heuristics and all-local are closed-form physics:
they meet the record to 1e-12 relative. SCA/BCD and the learners iterate on their own results
(subproblems solved to Clarabel's relative gap of 1e-7, DDPG's updates, a policy acting on the
state its last action made) and carry a drift of the last bit much further: they meet the record
to 1e-3 relative, and a second run on this machine meets the first to the bit. The learner that
trains in the cell (`ddpg-paper`) is compared with the record by its rows only: thirty episodes
of updates can turn a last-bit difference into another policy (a 30-episode cell of the default
compare came out 219 on one CPU and 27.4 on another), so its numbers are held to the same-machine
rerun alone.
"""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from studies.compare import run_compare
from studies.grid import Execution

BEFORE = Path(__file__).parent / "data" / "quick_compare_5090d05.csv"
KEYS = ["method", "scheme", "layout", "seed"]
CLOSED_FORM = ("local", "fly-and-serve", "shared-hover")
TRAINED = ("ddpg-paper",)
# Measured against the record: the closed-form methods to the bit here, with numpy's AVX2 kernels
# off and with libm's FMA and torch's AVX2 kernels off; 1e-12 allows a few hundred ulps for the
# drift of exp, log and pow on a CPU with AVX-512.
PHYSICS_RTOL = 1e-12
# Measured worst drift from the record over the same three kernel sets: 1.2e-6 (SCA/BCD's user
# energy, a small part of its cost; its cost 4e-8) and 1.9e-6 (the shipped policy's unfinished
# bits, a difference of two large numbers). But SCA/BCD's trust region takes its accept and reject
# decisions on the last bit too: its 20 rounds on the paper's NOMA scenario moved its cost by
# 3.5e-4 across those kernel sets (tests/test_readme_claims.py). 1e-3 covers that, and is still
# far below what a change of a method's logic moves.
ITERATED_RTOL = 1e-3


def _quick_compare(out, methods) -> pd.DataFrame:
    run_compare(
        out,
        preset="quick",
        methods=methods,
        execution=Execution(progress=False),
        echo=lambda *_: None,
    )
    return pd.read_csv(out / "runs.csv").sort_values(KEYS).reset_index(drop=True)


@pytest.mark.reference
def test_the_quick_compare_reproduces_the_code_before_the_refactors(tmp_path):
    before = pd.read_csv(BEFORE).sort_values(KEYS).reset_index(drop=True)
    methods = list(dict.fromkeys(before["method"]))
    after = _quick_compare(tmp_path / "first", methods)[before.columns]
    again = _quick_compare(tmp_path / "again", methods)[before.columns]
    pd.testing.assert_frame_equal(again, after, check_exact=True)  # this machine: to the bit
    assert after[KEYS].equals(before[KEYS])
    numbers = [c for c in before.columns if c not in KEYS and before[c].dtype.kind == "f"]
    decisions = [c for c in before.columns if c not in KEYS and c not in numbers]
    planned = ~before["method"].isin(TRAINED)
    # Slots, violation counts and feasibility are decisions: none moved in the kernel sets tried.
    pd.testing.assert_frame_equal(
        after.loc[planned, decisions], before.loc[planned, decisions], check_exact=True
    )
    closed_form = before["method"].isin(CLOSED_FORM)
    iterated = planned & ~closed_form
    for rows, rtol in ((closed_form, PHYSICS_RTOL), (iterated, ITERATED_RTOL)):
        np.testing.assert_allclose(
            after.loc[rows, numbers], before.loc[rows, numbers], rtol=rtol, atol=0.0
        )
