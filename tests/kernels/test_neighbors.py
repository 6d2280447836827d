"""Neighbour search against brute force (the paper verified its search the same way)."""
import numpy as np
import pytest

from ase_lsm.state import NeighborList, geometry_of
from tests.conftest import random_polydisperse


def brute_pairs(x, r, skin, box, per):
    d = x[None, :, :] - x[:, None, :]
    for ax in range(3):
        if per[ax]:
            d[..., ax] -= box[ax] * np.rint(d[..., ax] / box[ax])
    dist = np.sqrt((d ** 2).sum(-1))
    rc = r[:, None] + r[None, :] + skin
    i, j = np.nonzero(np.triu(dist < rc, 1))
    return set(zip(i.tolist(), j.tolist()))


def listed_pairs(nl):
    p = set(zip(nl.pi[:nl.npairs].tolist(), nl.pj[:nl.npairs].tolist()))
    assert len(p) == nl.npairs, "a pair is listed twice"
    return p


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("pbc", [False, True])
def test_pairs_match_brute_force_polydisperse(dim, pbc):
    box = [12.0, 10.0, 9.0] if dim == 3 else [30.0, 25.0, 1.0]
    pb = (pbc, pbc, pbc and dim == 3)
    atoms = random_polydisperse(600, box, 0.1, 1.0, seed=dim + 10 * pbc, dim=dim,
                                pbc=pb)
    b, per = geometry_of(atoms)
    nl = NeighborList(skin=0.3)
    nl.build(atoms.positions, atoms.arrays["radius"], b, per)
    assert listed_pairs(nl) == brute_pairs(atoms.positions, atoms.arrays["radius"],
                                           0.3, b, per)


def test_particles_exactly_on_cell_boundaries_and_box_faces():
    # particles on a grid of exact multiples of the cell size, including x = L (which
    # must wrap to cell 0, half-open [0, L)) and x = 0
    g = np.arange(0, 9) * 1.3
    pos = np.array([[a, b, c] for a in g for b in g[:5] for c in g[:4]], float)
    box = np.array([g[-1], 6.5, 5.2])
    from ase_lsm.lattice import make_particles
    atoms = make_particles(pos, 0.5, 1.0, cell=box, pbc=(True, False, True))
    b, per = geometry_of(atoms)
    nl = NeighborList(skin=0.3)     # h_min = 1.3: cell faces coincide with particles
    nl.build(atoms.positions, atoms.arrays["radius"], b, per)
    assert listed_pairs(nl) == brute_pairs(atoms.positions, atoms.arrays["radius"],
                                           0.3, b, per)
    # x = L and x = 0 are the same plane: those particles coincide -> listed as pairs
    assert nl.npairs > 0


def test_sparse_open_domain_does_not_allocate_dense_grid():
    # two clusters 1e6 apart: a dense grid of cell size ~2 would need 5e5 cells per axis
    pos = np.concatenate([np.random.default_rng(1).uniform(0, 5, (50, 3)),
                          np.random.default_rng(2).uniform(0, 5, (50, 3)) + 1e6])
    from ase_lsm.lattice import make_particles
    atoms = make_particles(pos, 0.5, 1.0)
    b, per = geometry_of(atoms)
    nl = NeighborList(skin=0.2)
    nl.build(atoms.positions, atoms.arrays["radius"], b, per)
    assert listed_pairs(nl) == brute_pairs(atoms.positions, atoms.arrays["radius"],
                                           0.2, b, per)


def test_periodic_box_too_small_is_refused():
    atoms = random_polydisperse(10, [3.0, 3.0, 3.0], 0.5, 0.9, pbc=True)
    b, per = geometry_of(atoms)
    with pytest.raises(ValueError, match="own image"):
        NeighborList(skin=0.3).build(atoms.positions, atoms.arrays["radius"], b, per)


def test_rebuild_only_after_half_skin_displacement():
    atoms = random_polydisperse(200, [10.0, 10.0, 10.0], 0.2, 0.5)
    b, per = geometry_of(atoms)
    nl = NeighborList(skin=0.4)
    x = atoms.positions.copy()
    nl.build(x, atoms.arrays["radius"], b, per)
    x[7, 0] += 0.199
    assert not nl.needs_rebuild(x)
    x[7, 0] += 0.002
    assert nl.needs_rebuild(x)
