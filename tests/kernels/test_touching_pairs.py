"""The bond search ``state.neighbors.touching_pairs`` against brute force.

Brute force: every pair i < j, separation x_j - x_i wrapped with ``rint`` on periodic
axes and r = sqrt(dx^2 + dy^2 + dz^2) (the float operations of the original
NeighborList-based search), kept if r <= (1 + tol)(R_i + R_j).
"""
import numpy as np
import pytest

import ase_lsm as lsm
from ase_lsm.state import NeighborList, geometry_of
from ase_lsm.state.memory import InsufficientMemoryError
from ase_lsm.state.neighbors import touching_pairs
from tests.conftest import random_polydisperse


def brute_touching(x, r, box, per, tol):
    i, j = np.triu_indices(len(x), k=1)
    d = x[j] - x[i]
    for ax in range(3):
        if per[ax]:
            d[:, ax] -= box[ax] * np.rint(d[:, ax] / box[ax])
    dist = np.sqrt((d * d).sum(axis=1))
    keep = dist <= (1.0 + tol) * (r[i] + r[j])
    return np.stack([i[keep], j[keep]], axis=1)


def via_neighbor_list(x, radius, box, per, tol):
    """The original search (calculator.touching_pairs before issue 12)."""
    rmax = float(radius.max())
    nl = NeighborList(skin=max(2.0 * tol * 2.0 * rmax, 1e-9 * rmax))
    nl.build(x, radius, box, per)
    pi, pj = nl.pi[:nl.npairs], nl.pj[:nl.npairs]
    d = x[pj] - x[pi]
    for ax in range(3):
        if per[ax]:
            d[:, ax] -= box[ax] * np.rint(d[:, ax] / box[ax])
    r = np.sqrt((d * d).sum(axis=1))
    keep = r <= (1.0 + tol) * (radius[pi] + radius[pj])
    return np.stack([pi[keep], pj[keep]], axis=1)


def as_set(p):
    return set(map(tuple, p.tolist()))


def check(atoms, tol):
    box, per = geometry_of(atoms)
    x, r = atoms.positions, atoms.arrays["radius"]
    got = touching_pairs(x, r, box, per, tol)
    assert got.dtype == np.int64 and got.shape[1] == 2
    assert np.all(got[:, 0] < got[:, 1])
    # sorted by (i, j), each pair once
    key = got[:, 0] * len(x) + got[:, 1]
    assert np.all(np.diff(key) > 0)
    want = brute_touching(x, r, box, per, tol)
    assert as_set(got) == as_set(want)
    assert as_set(got) == as_set(via_neighbor_list(x, r, box, per, tol))
    return got


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("pbc", [False, True])
@pytest.mark.parametrize("tol", [0.0, 1e-3, 0.05, 0.3])
def test_touching_pairs_match_brute_force_random(dim, pbc, tol):
    box = [12.0, 10.0, 9.0] if dim == 3 else [30.0, 25.0, 1.0]
    pb = (pbc, pbc, pbc and dim == 3)
    atoms = random_polydisperse(700, box, 0.1, 1.0, seed=dim + 10 * pbc, dim=dim,
                                pbc=pb)
    check(atoms, tol)


@pytest.mark.parametrize("build,count", [
    # free-edged nx x ny triangular lattice: (nx-1) ny + (2 nx - 1)(ny - 1) bonds
    (lambda: lsm.lattice.triangular(13, 9), 12 * 9 + 25 * 8),
    # periodic: 3 per particle; FCC periodic: 6 per particle
    (lambda: lsm.lattice.triangular(8, 6, pbc=True), 3 * 48),
    (lambda: lsm.lattice.fcc(3, 3, 3, pbc=True), 6 * 108),
    (lambda: lsm.lattice.random_packing((12, 12), 0.4, 0.8, dim=2, seed=1), None),
    (lambda: lsm.lattice.random_packing((8, 8, 8), 0.4, 0.8, dim=3, seed=2,
                                        pbc=True), None),
])
def test_touching_pairs_on_the_builders(build, count):
    got = check(build(), 1e-3)
    if count is not None:
        assert len(got) == count


def test_touching_pairs_beyond_the_first_capacity():
    # 40 small discs touching one big disc: more than 3 pairs per particle in 2D
    # (the first buffer), so the count pass must resize and rerun
    ang = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    rb, rs = 10.0, 0.2
    pos = np.zeros((41, 3))
    pos[1:, 0] = (rb + rs) * np.cos(ang)
    pos[1:, 1] = (rb + rs) * np.sin(ang)
    rad = np.r_[rb, np.full(40, rs)]
    atoms = lsm.lattice.make_particles(pos, rad, 1.0, dim=2)
    got = check(atoms, 1e-6)
    assert len(got) >= 40


def test_touching_pairs_periodic_box_too_small_is_refused():
    atoms = random_polydisperse(10, [3.0, 3.0, 3.0], 0.5, 0.9, pbc=True)
    b, per = geometry_of(atoms)
    with pytest.raises(ValueError, match="own image"):
        touching_pairs(atoms.positions, atoms.arrays["radius"], b, per, 0.3)


def test_touching_pairs_of_fewer_than_two_particles():
    atoms = lsm.lattice.make_particles([[0.0, 0.0, 0.0]], 0.5, 1.0)
    b, per = geometry_of(atoms)
    assert touching_pairs(atoms.positions, atoms.arrays["radius"], b, per,
                          0.1).shape == (0, 2)


def test_bond_search_refused_beyond_the_memory_limit(monkeypatch):
    # 10,000 particles: binning 24 B x 1e4 + result 16 B x (3 x 1e4 + 16) ~ 0.7 MB
    atoms = lsm.lattice.triangular(100, 100)
    b, per = geometry_of(atoms)
    monkeypatch.setenv("ASE_LSM_MEMORY_LIMIT", "300000")
    with pytest.raises(InsufficientMemoryError, match="10,000 particles"):
        touching_pairs(atoms.positions, atoms.arrays["radius"], b, per, 1e-3)
