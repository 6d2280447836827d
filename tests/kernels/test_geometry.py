"""The positions check of ``LatticeSolid.calculate`` (kernels.geometry)."""
import numpy as np
import pytest

from ase_lsm.kernels.geometry import finite_and_planar


def _numpy(x, planar):
    # what calculate tested before, with temporaries
    return bool(np.isfinite(x).all() and not (planar and np.ptp(x[:, 2]) != 0.0))


@pytest.mark.parametrize("planar", [False, True])
@pytest.mark.parametrize("row,col,value", [
    (None, None, None), (7, 0, np.nan), (9, 1, np.inf), (3, 2, -np.inf),
    (50, 2, 0.3), (0, 2, 0.3), (99, 2, 0.25 + 1e-16), (99, 0, 1e300)])
def test_finite_and_planar_agrees_with_numpy(planar, row, col, value):
    x = np.random.default_rng(1).random((100, 3))
    x[:, 2] = 0.25
    if row is not None:
        x[row, col] = value
    assert finite_and_planar(x, planar) == _numpy(x, planar)


def test_finite_and_planar_edge_cases():
    assert finite_and_planar(np.zeros((0, 3)), True)
    x = np.ones((4, 3))
    x[2, 2] = 2.0
    assert finite_and_planar(x, False) and not finite_and_planar(x, True)
    # a large finite coordinate is finite (v - v = 0), a NaN z is caught planar or not
    x[:, 2] = 1.0
    x[1, 0] = 1.7e308
    assert finite_and_planar(x, True)
    x[3, 2] = np.nan
    assert not finite_and_planar(x, False) and not finite_and_planar(x, True)
