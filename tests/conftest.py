import dataclasses
import os
import stat

import numpy as np
import pytest
import torch
from click.testing import CliRunner
from hypothesis import HealthCheck, settings

from model.scenario import Scenario
from model.transition import positions_of
from uavmec.cli import main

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
def paper_positions(scenario):
    return positions_of(scenario)


@pytest.fixture(scope="session")
def small(scenario):
    """A reduced problem for training tests: two users near the start, tasks done in about
    25 slots."""
    return dataclasses.replace(
        scenario, num_users=2, users_xy_m=((150.0, 250.0), (130.0, 300.0)), task_bits=5e7
    )


@pytest.fixture
def one_torch_thread():
    """Training is reproducible per thread count: a module that trains uses one thread
    (`pytestmark = pytest.mark.usefixtures("one_torch_thread")`)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


@pytest.fixture
def run(request):
    """The command line in this process: ``run("evaluate", plan)`` -> click's Result. An
    exception propagates, unless the test module sets ``CLI_CATCHES_EXCEPTIONS = True`` (its
    tests then read how a refusal ended, ``result.exception``)."""
    runner = CliRunner()
    catch = getattr(request.module, "CLI_CATCHES_EXCEPTIONS", False)

    def invoke(*args):
        return runner.invoke(main, [str(a) for a in args], catch_exceptions=catch)

    return invoke


@pytest.fixture(scope="session")
def tree_bytes():
    """``tree_bytes(root)``: every file under `root` (its path relative to `root`) with its
    bytes; a test compares two of them to see that a command changed nothing."""
    return _tree_bytes


def _tree_bytes(root) -> dict[str, bytes]:
    found = {}
    for folder, _, names in os.walk(root):
        for name in names:
            path = os.path.join(folder, name)
            with open(path, "rb") as handle:
                found[os.path.relpath(path, root)] = handle.read()
    return found


@pytest.fixture
def make_device():
    """``make_device(folder, name, minor)``: a character device of our own (1,3 null; 1,7 full),
    so that a writer that wrongly renames over a device never touches the machine's /dev (as
    root it would replace /dev/null). Skips where device nodes cannot be made."""

    def make(folder, name, minor):
        path = folder / name
        try:
            os.mknod(path, 0o666 | stat.S_IFCHR, os.makedev(1, minor))
        except (PermissionError, AttributeError):
            pytest.skip("cannot create a device node here")
        return path

    return make
