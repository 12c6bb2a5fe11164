"""solvers/safety.py beyond tests/test_safety.py: what mutation testing found unpinned
(docs/mutation.md)."""

from solvers.safety import max_secrecy_passes


def test_the_pass_bound_is_k_raises_between_k_silencings_and_a_last_check():
    # K silencings, at most K raises before each and after the last, and one pass that finds
    # nothing to do: K (K + 1) + K + 1.
    assert [max_secrecy_passes(k) for k in (1, 2, 5)] == [4, 9, 36]
