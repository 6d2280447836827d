"""Domain-decomposition kernels used at an MPI rebuild."""
import numpy as np
import pytest


@pytest.mark.parametrize("dtype,shape", [(np.float64, (50, 3)), (np.float64, (50,)),
                                         (np.int64, (50,)), (np.int32, (50, 2)),
                                         (np.bool_, (50,)), (np.float32, (50, 4)),
                                         ("U3", (50,)), (np.float64, (50, 2, 2)),
                                         (object, (50,))])
def test_take_rows_is_numpy_take(dtype, shape):
    # the rows a rank keeps at a migration: numba for 1D/2D numbers, numpy otherwise
    from ase_lsm.kernels.domain import take_rows
    rng = np.random.default_rng(0)
    src = (rng.random(shape) * 100).astype(dtype)
    rows = np.flatnonzero(rng.random(shape[0]) > 0.3)
    out = np.empty((len(rows),) + shape[1:], dtype=src.dtype)
    got = take_rows(src, rows, out)
    assert got is out and out.dtype == src.dtype
    assert np.array_equal(out, np.take(src, rows, axis=0))
    if src.dtype.kind == "f":
        src.flat[0] = np.nan            # bits copied, NaN included
        nan_out = take_rows(src, np.array([0]), np.empty((1,) + shape[1:], src.dtype))
        assert np.isnan(nan_out.flat[0])
