"""The stable-baselines3 peers' own TensorBoard curves (issue 23, item 6): a peer given
``tensorboard_log`` writes SB3's event files there and plans as it does without."""

import dataclasses

import pytest

from model.scenario import Scenario
from studies.methods import METHODS

SETTINGS = {"timesteps": 80, "max_slots": 40}


@pytest.fixture
def small():
    return dataclasses.replace(
        Scenario(), num_users=2, users_xy_m=((150.0, 250.0), (130.0, 300.0)), task_bits=5e7
    )


def test_a_peer_writes_its_own_tensorboard_curves(small, tmp_path):
    pytest.importorskip("tensorboard", reason='needs the extra: pip install -e ".[tensorboard]"')
    logged = METHODS["td3"].run(small, "noma", 0, {**SETTINGS, "tensorboard_log": tmp_path})
    events = list(tmp_path.glob("TD3_*/events.out.tfevents.*"))
    assert len(events) == 1 and events[0].stat().st_size > 0
    plain = METHODS["td3"].run(small, "noma", 0, SETTINGS)
    assert logged.plan.to_frame().equals(plain.plan.to_frame())  # the same plan, NaN cells too


def test_tensorboard_log_is_named_among_the_allowed_settings(small):
    with pytest.raises(ValueError, match="allowed: timesteps, max_slots, tensorboard_log"):
        METHODS["td3"].run(small, "noma", 0, {**SETTINGS, "tensorboard_dir": "x"})
