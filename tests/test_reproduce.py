"""The quick compare reproduces the numbers of the code before the refactors (commit 5090d05).

`tests/data/quick_compare_5090d05.csv` is that commit's `uavmec study compare --preset quick`
runs.csv without its timing columns, its `ddpg` rows renamed `ddpg-paper` and `ddpg-shipped`
`ddpg-paper-shipped`: the unshielded agent is what `ddpg` was then. Everything but SCA/BCD must
agree to the bit; SCA/BCD's schedule now takes the closed-form least secure power instead of a
40-step bisection, which moves its costs by about 1e-13 relative.
"""

from pathlib import Path

import numpy as np
import pandas as pd

from studies.compare import run_compare

BEFORE = Path(__file__).parent / "data" / "quick_compare_5090d05.csv"
KEYS = ["method", "scheme", "layout", "seed"]


def test_the_quick_compare_reproduces_the_code_before_the_refactors(tmp_path):
    before = pd.read_csv(BEFORE)
    methods = list(dict.fromkeys(before["method"]))
    run_compare(tmp_path, preset="quick", methods=methods, progress=False, echo=lambda *_: None)
    after = pd.read_csv(tmp_path / "runs.csv")[before.columns]
    before = before.sort_values(KEYS).reset_index(drop=True)
    after = after.sort_values(KEYS).reset_index(drop=True)
    assert after[KEYS].equals(before[KEYS])
    exact = before["method"] != "sca"
    pd.testing.assert_frame_equal(after[exact], before[exact], check_exact=True)
    numbers = [c for c in before.columns if c not in KEYS and before[c].dtype.kind == "f"]
    np.testing.assert_allclose(
        after.loc[~exact, numbers], before.loc[~exact, numbers], rtol=1e-9, atol=0.0
    )
    assert after.loc[~exact, "feasible"].equals(before.loc[~exact, "feasible"])
