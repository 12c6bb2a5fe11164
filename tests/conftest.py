import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from model.scenario import Scenario
from model.transition import layout

# Property tests draw the same cases on every run and every machine ("ci", the default), so a
# failure in CI is a failure here; no test has a wall-clock deadline (a loaded 2-core machine is
# not a bug). A failing case prints its reproduction blob either way. To explore new cases:
# `python -m pytest --hypothesis-profile=explore` (random cases, each test's own number of them;
# a test that sets no number gets 1000).
settings.register_profile(
    "ci",
    derandomize=True,
    deadline=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile(
    "explore",
    derandomize=False,
    deadline=None,
    print_blob=True,
    max_examples=1000,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("ci")


@pytest.fixture(scope="session")
def scenario() -> Scenario:
    return Scenario()


@pytest.fixture(scope="session")
def paper_layout(scenario):
    return layout(scenario)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)
