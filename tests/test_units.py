import numpy as np
from numpy.testing import assert_allclose

from model.units import db_to_linear, dbm_to_watt, linear_to_db, watt_to_dbm


def test_dbm_and_watt():
    assert_allclose(dbm_to_watt(-100.0), 1e-13)
    assert_allclose(dbm_to_watt(30.0), 1.0)
    assert_allclose(watt_to_dbm(0.1), 20.0)


def test_db_round_trip():
    values = np.array([-30.0, 0.0, 3.0, 23.0])
    assert_allclose(linear_to_db(db_to_linear(values)), values)
    assert_allclose(db_to_linear(3.0), 1.9952623149688795)
