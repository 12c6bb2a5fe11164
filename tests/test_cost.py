import dataclasses

from numpy.testing import assert_allclose

from model.cost import average_cost, delay_price, energy_price


def test_average_cost_golden(scenario):
    # (w1 cE E + w2 cT T) / K = (0.5 * 2 J + 0.5 * 100 s) / 5
    assert_allclose(average_cost(2.0, 100.0, scenario), 10.2)


def test_weights_and_unit_costs(scenario):
    varied = dataclasses.replace(scenario, energy_weight=0.2, energy_unit_cost=3.0)
    assert_allclose(average_cost(2.0, 100.0, varied), (0.2 * 3.0 * 2.0 + 0.8 * 100.0) / 5)


def test_the_prices_are_the_weights_times_the_unit_costs(scenario):
    varied = dataclasses.replace(scenario, energy_weight=0.2, energy_unit_cost=3.0)
    assert_allclose([energy_price(varied), delay_price(varied)], [0.2 * 3.0, 0.8 * 1.0])
    assert (
        average_cost(2.0, 100.0, varied)
        == (energy_price(varied) * 2.0 + delay_price(varied) * 100.0) / varied.num_users
    )
