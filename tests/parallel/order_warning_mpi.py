"""Run under mpiexec -n 2 by test_order_warning_mpi.py.

A triangular lattice of 300 x 300 = 90,000 discs, its rows and ids shuffled, on two
ranks of ~45,000 each: rank 0 (alone) warns once that its particles are scattered
in space; the lattice in its own order warns on no rank.
"""
import json
import warnings

import numpy as np

import ase_lsm as lsm
from ase_lsm.parallel import distribute, world


def warnings_of(shuffle):
    atoms = lsm.lattice.triangular(300, 300)
    if shuffle:
        atoms = atoms[np.random.default_rng(0).permutation(len(atoms))]
        atoms.arrays["lsm_id"] = np.arange(len(atoms))
    atoms = distribute(atoms, grid=(world().Get_size(), 1, 1))
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)])
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        atoms.get_forces()
        atoms.positions[:5] += 1e-4
        atoms.get_forces()
    mine = [w for w in got if issubclass(w.category, lsm.LSMPerformanceWarning)]
    return len(atoms), len(mine), [str(w.message) for w in mine]


comm = world()
out = {}
for shuffle in (True, False):
    n, count, text = warnings_of(shuffle)
    counts = comm.gather(count, root=0)
    sizes = comm.gather(n, root=0)
    if comm.Get_rank() == 0:
        assert min(sizes) >= 40_000, sizes
        expected = [1, 0] if shuffle else [0, 0]
        assert counts == expected, (shuffle, counts, text)
        if shuffle:
            assert "particles are in random order" in text[0], text
        out["shuffled" if shuffle else "ordered"] = counts
if comm.Get_rank() == 0:
    print("RESULT order_warning " + json.dumps(out), flush=True)
