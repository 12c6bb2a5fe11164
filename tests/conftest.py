import numpy as np
import pytest

from model.scenario import Scenario
from model.transition import layout


@pytest.fixture(scope="session")
def scenario() -> Scenario:
    return Scenario()


@pytest.fixture(scope="session")
def paper_layout(scenario):
    return layout(scenario)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)
