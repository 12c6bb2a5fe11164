import numpy as np
from numpy.testing import assert_allclose

from model.propulsion import flight_energy_j, propulsion_power_w


def test_hover_power_is_blade_plus_induced(scenario):
    assert_allclose(propulsion_power_w(0.0, scenario), 79.86 + 88.63)


def test_power_at_10_mps_golden(scenario):
    # P0 (1 + 3 v^2/U^2) + Pi sqrt(sqrt(1 + v^4/(4 v0^4)) - v^2/(2 v0^2)) + d0 rho s A v^3 / 2
    assert_allclose(propulsion_power_w(10.0, scenario), 126.0336867737212, rtol=1e-12)


def test_minimum_power_speed_near_10_2(scenario):
    speeds = np.linspace(0.0, 30.0, 30001)
    best = speeds[np.argmin(propulsion_power_w(speeds, scenario))]
    assert abs(best - 10.2) < 0.1


def test_flight_energy():
    assert_allclose(flight_energy_j(168.49, 0.5), 84.245)
