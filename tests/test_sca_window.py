"""Windows and the remaining-data part every window subproblem shares (solvers/sca/window)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from solvers.sca.window import FUTURE_PIECES, Window, future_cost_pieces, window_starts


@pytest.mark.parametrize("plan_slots", [1, 5, 32, 33, 100, 129])
@pytest.mark.parametrize("offset", [0, 1, 17, 31])
def test_windows_cover_every_slot_with_full_windows(plan_slots, offset):
    size = 32
    starts = window_starts(plan_slots, size, offset)
    covered = np.zeros(plan_slots, dtype=bool)
    for start in starts:
        window = Window(start, size, plan_slots)
        covered[window.start : window.stop] = True
        assert window.live == min(size, plan_slots)  # full wherever the plan is long enough
    assert covered.all()
    assert starts == sorted(set(starts))


def future_cost(weights, deliveries, x):
    reached = np.cumsum(deliveries) - deliveries
    return float(weights @ np.maximum(x - reached, 0.0))


@settings(max_examples=100)
@given(
    seed=st.integers(0, 2**32 - 1),
    slots=st.integers(0, 40),
    now_fraction=st.floats(0.0, 1.0),
)
def test_future_cost_pieces_bound_the_future_cost_and_are_exact_at_the_iterate(
    seed, slots, now_fraction
):
    rng = np.random.default_rng(seed)
    weights = rng.uniform(0.0, 1.0, (slots, 1))
    deliveries = rng.uniform(0.0, 5.0, (slots, 1))
    x_max = np.array([rng.uniform(0.0, 100.0)])
    x_now = now_fraction * x_max
    slopes, intercepts = future_cost_pieces(weights, deliveries, x_max, x_now)
    assert slopes.shape == (FUTURE_PIECES, 1)

    def pieces(x):
        return float(np.max(slopes[:, 0] * x + intercepts[:, 0]))

    scale = 1e-9 * max(1.0, future_cost(weights[:, 0], deliveries[:, 0], x_max[0]))
    for x in np.linspace(0.0, x_max[0], 25):
        assert pieces(x) >= future_cost(weights[:, 0], deliveries[:, 0], x) - scale
    # Exact at the iterate (nodes closer than 1e-12 of the range merge, hence the tolerance).
    assert_allclose(
        pieces(x_now[0]), future_cost(weights[:, 0], deliveries[:, 0], x_now[0]), atol=scale
    )
    assert_allclose(pieces(0.0), 0.0, atol=scale)
