"""The transmit schedule between solves (solvers/sca/schedule)."""

import numpy as np
import pytest

from model.scenario import Scenario
from model.transition import slot_flows
from solvers.sca.context import Context, make_iterate
from solvers.sca.schedule import add_transmissions, least_secure_power_w, restore_secrecy
from solvers.sca.settings import SCASettings
from solvers.sca.start import starting_plan


@pytest.fixture(scope="module")
def start():
    context = Context.build(Scenario(), "noma", SCASettings())
    return context, make_iterate(context, starting_plan(context).plan)


def secrecy_at(context, positions, power, active, user):
    flows = slot_flows(
        context.scenario, context.positions, positions, positions, power, 0 * power, True, active
    )
    return flows.secrecy_rate_bps[:, user]


def test_least_secure_power_is_the_threshold(start):
    """At the power found the model's secrecy rate reaches the floor (to float rounding: it is
    the closed form's exact threshold); a little below, not."""
    context, iterate = start
    s = context.scenario
    slots = np.arange(40)
    positions = iterate.plan.positions_m[slots]
    power = np.zeros((40, s.num_users))  # the user alone
    active = np.ones((40, s.num_users), dtype=bool)
    floor = s.min_secrecy_rate_bps * 1.0001
    least = least_secure_power_w(context, positions, power, active, 0, floor)
    found = ~np.isnan(least)
    assert found.any()
    at = power.copy()
    at[:, 0] = np.where(found, least, 0.0)
    reached = secrecy_at(context, positions, at, active, 0)[found]
    np.testing.assert_allclose(reached, floor, rtol=1e-12)
    below = power.copy()
    below[:, 0] = np.where(found, least * (1 - 1e-6), 0.0)
    assert (secrecy_at(context, positions, below, active, 0)[found] < floor).all()
    # Where it is NaN even P_max is not secure.
    full = power.copy()
    full[:, 0] = s.max_tx_power_w
    assert (secrecy_at(context, positions, full, active, 0)[~found] < floor).all()


def test_added_transmissions_keep_the_plan_feasible_and_lower_the_merit(start):
    context, iterate = start
    updated, added = add_transmissions(context, iterate)
    assert updated.feasible
    if added:
        assert updated.merit < iterate.merit
        assert updated.transmitting.sum() >= iterate.transmitting.sum()
    else:
        assert updated is iterate


def test_restore_secrecy_raises_insecure_powers(start):
    """A user turned almost silent is insecure; restoring raises it to the least secure power."""
    context, iterate = start
    power = iterate.plan.tx_power_w.copy()
    power[:, 0] *= 1e-6
    weak = make_iterate(context, iterate.plan.with_changes(tx_power_w=power))
    insecure = weak.flows.violations.secrecy[:, 0] > 0.0
    assert insecure.any()
    restored = make_iterate(context, restore_secrecy(context, weak))
    assert not (restored.flows.violations.secrecy[:, 0] > 0.0)[insecure].any()
    assert (restored.plan.tx_power_w[insecure, 0] <= context.scenario.max_tx_power_w).all()
