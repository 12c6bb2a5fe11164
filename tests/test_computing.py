import numpy as np
from numpy.testing import assert_allclose

from model.computing import (
    FINISHED_BELOW_BITS,
    local_bits,
    local_energy_j,
    offloaded_bits,
    remaining_bits,
    transmit_energy_j,
    uav_computing_energy_j,
    uav_cpu_hz,
    uav_energy_left_j,
)


def test_local_computing_golden():
    # delta f / C = 0.5 s * 1e8 Hz / 1000 = 5e4 bit; delta phi f^3 = 0.5 * 1e-28 * 1e24 = 5e-5 J
    assert_allclose(local_bits(1e8, 0.5, 1000.0), 5e4)
    assert_allclose(local_energy_j(1e8, 0.5, 1e-28), 5e-5)


def test_offloading_golden():
    assert_allclose(offloaded_bits(2e6, 0.5), 1e6)
    assert_allclose(transmit_energy_j(0.1, 0.5), 0.05)
    assert_allclose(transmit_energy_j(0.1, 0.5, 1 / 5), 0.01)  # a TDMA share of 1/K


def test_uav_computing_golden():
    # f_Sk = L_off C_S / delta = 1e6 * 1000 / 0.5 = 2e9 Hz; E = 0.5 * 1e-28 * 8e27 = 0.4 J
    f = uav_cpu_hz(1e6, 0.5, 1000.0)
    assert_allclose(f, 2e9)
    assert_allclose(uav_computing_energy_j(f, 0.5, 1e-28), 0.4)


def test_remaining_bits_clips_and_drops_residues():
    left = remaining_bits(
        np.array([100.0, 10.0, 5e4]),
        np.array([30.0, 20.0, 0.0]),
        np.array([20.0, 0.0, 5e4 - 0.5 * FINISHED_BELOW_BITS]),
    )
    assert_allclose(left, [50.0, 0.0, 0.0])


def test_uav_energy_left():
    assert_allclose(uav_energy_left_j(20000.0, 84.245, 1.5), 20000.0 - 84.245 - 1.5)
