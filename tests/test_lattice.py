"""Regular lattice builders: counts, nearest-neighbour distance, coordination."""
import numpy as np
from scipy.spatial import cKDTree

import ase_lsm as lsm


def _coordination(atoms, d):
    tree = cKDTree(atoms.positions)
    pairs = tree.query_pairs(d * 1.001)
    return len(pairs), tree


def test_triangular_has_spacing_and_six_neighbours_inside():
    atoms = lsm.lattice.triangular(10, 8, spacing=2.0, mass=3.0)
    assert len(atoms) == 80
    assert np.all(atoms.positions[:, 2] == 0.0)
    assert np.allclose(atoms.arrays["radius"], 1.0)
    assert np.allclose(atoms.get_masses(), 3.0)
    assert np.array_equal(atoms.arrays["lsm_id"], np.arange(80))
    assert atoms.info["lsm_dim"] == 2
    tree = cKDTree(atoms.positions)
    d, _ = tree.query(atoms.positions, k=2)
    assert np.allclose(d[:, 1], 2.0)
    # bonds of a free-edged nx x ny triangular lattice: (nx-1)ny + (2nx-1)(ny-1)
    assert len(tree.query_pairs(2.0 * 1.001)) == 9 * 8 + 19 * 7


def test_periodic_triangular_every_particle_has_six_neighbours():
    atoms = lsm.lattice.triangular(8, 8, pbc=True)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)])
    atoms.get_forces()
    assert len(atoms.calc.bonds) == 3 * 64        # 6 per particle, each counted twice
    counts = np.bincount(np.concatenate([atoms.calc.bonds.i, atoms.calc.bonds.j]))
    assert np.all(counts == 6)


def test_fcc_nearest_neighbour_distance_and_twelve_neighbours():
    atoms = lsm.lattice.fcc(3, 3, 3, spacing=1.0, pbc=True)
    assert len(atoms) == 108
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)])
    atoms.get_forces()
    counts = np.bincount(np.concatenate([atoms.calc.bonds.i, atoms.calc.bonds.j]))
    assert np.all(counts == 12)
    assert np.allclose(atoms.calc.bonds.r0, 1.0)
