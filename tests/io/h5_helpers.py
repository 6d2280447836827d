"""Shared test helper (not a test module)."""
import h5py


def datasets(path):
    """{name: array} of every numeric dataset in an HDF5 file."""
    out = {}
    with h5py.File(path) as f:
        f.visititems(lambda n, o: out.__setitem__(n, o[()])
                     if isinstance(o, h5py.Dataset) and o.dtype.kind != "O" else None)
    return out
