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


def test_pairs_find_the_first_bond_joining_them():
    # A bond table in any row order (ghost rows: i > j happens), with a duplicate
    # bond and half-missing rows (i == j), against a dictionary of bonds
    from ase_lsm.kernels.neighbors import bond_csr, mark_bonded_pairs
    rng = np.random.default_rng(6)
    n = 400
    bi = rng.integers(0, n, 3000)
    bj = rng.integers(0, n, 3000)
    bj[:50] = bi[:50]                                    # i == j rows
    bi[60], bj[60] = bi[70], bj[70]                      # a duplicate bond
    first = {}
    for b in range(len(bi)):
        first.setdefault((min(bi[b], bj[b]), max(bi[b], bj[b])), b)
    pi = rng.integers(0, n - 1, 5000)
    pj = pi + rng.integers(1, 30, 5000)
    keep = pj < n
    pi, pj = pi[keep], pj[keep]
    pi = np.concatenate([pi, np.minimum(bi[100:400], bj[100:400])])
    pj = np.concatenate([pj, np.maximum(bi[100:400], bj[100:400])])
    ok = pi < pj
    pi, pj = np.ascontiguousarray(pi[ok]), np.ascontiguousarray(pj[ok])
    start = np.empty(n + 1, np.int64)
    other = np.empty(len(bi), np.int64)
    index = np.empty(len(bi), np.int64)
    bond_csr(n, bi, bj, start, other, index)
    pb = np.empty(len(pi), np.int64)
    mark_bonded_pairs(pi, pj, len(pi), start, other, index, pb)
    ref = np.array([first.get((a, b), -1) for a, b in zip(pi, pj)])
    assert np.array_equal(pb, ref) and (ref >= 0).sum() > 250


def test_bounds_equal_numpy_min_max_with_nans():
    from ase_lsm.kernels.neighbors import bounds
    rng = np.random.default_rng(3)
    for n in (1, 2, 1000):
        x = rng.normal(0.0, 10.0, (n, 3))
        lo, hi = bounds(x, np.empty(3), np.empty(3))
        assert np.array_equal(lo, x.min(axis=0)) and np.array_equal(hi, x.max(axis=0))
        x[n // 2, 1] = np.nan            # numpy's reductions propagate a NaN
        lo, hi = bounds(x, np.empty(3), np.empty(3))
        assert np.array_equal(lo, x.min(axis=0), equal_nan=True)
        assert np.array_equal(hi, x.max(axis=0), equal_nan=True)
        assert np.isnan(lo[1]) and np.isnan(hi[1]) and np.isfinite(lo[[0, 2]]).all()


@pytest.mark.parametrize("seed", range(40))
def test_half_stencil_matches_brute_force_on_small_and_mixed_boxes(seed):
    # the half stencil by cell index visits each unordered cell pair once: also with
    # 2 cells on a periodic axis (the -1 and +1 neighbours are one cell), open axes
    # of 1-2 cells, planar samples and coincident particles; every pair as i < j
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 120))
    skin = float(rng.uniform(0.01, 0.3))
    r = rng.uniform(0.05, 0.5, n)
    h = 2 * r.max() + skin
    per = rng.random(3) < 0.6
    # periodic lengths from 2 h (2 cells) up; open extents from below one cell
    L = np.where(per, rng.uniform(2.0, 6.0, 3) * h, rng.uniform(0.3, 6.0, 3) * h)
    x = rng.random((n, 3)) * L
    if seed % 4 == 0:
        x[:, 2] = 0.0
    if seed % 5 == 0:
        x[1:4] = x[0]
    box = np.where(per, L, 1.0)
    nl = NeighborList(skin=skin)
    nl.build(x, r, box, per)
    got = listed_pairs(nl)
    assert all(i < j for i, j in got)
    assert got == brute_pairs(x, r, skin, box, per)


def test_cell_grid_of_few_particles_in_a_wide_periodic_slab_terminates():
    # regression: 10 particles, periodic x and z of 20 cells each (400 > 2N + 27
    # cells), an open y of 2 cells. The sparse-domain loop halved the open axis with
    # n // 2 + 1, which keeps 2 cells at 2: it never ended (found by the random test
    # above). Now the open axis merges to 1 cell and the periodic cells stay.
    import signal
    from ase_lsm.state.neighbors import cell_grid

    def hung(*_):
        raise TimeoutError("cell_grid did not return within 20 s")
    old = signal.signal(signal.SIGALRM, hung)
    signal.alarm(20)
    try:
        x = np.random.default_rng(0).random((10, 3)) * [20.0, 1.5, 20.0]
        origin, h, ncell = cell_grid(x, 1.0, np.array([20.0, 1.0, 20.0]),
                                     np.array([True, False, True]))
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    assert list(ncell) == [20, 1, 20]
    assert h[0] == 1.0 and h[2] == 1.0 and h[1] >= 1.0


def _keyed(nl, keys):
    m = nl.npairs
    a, b = keys[nl.pi[:m]], keys[nl.pj[:m]]
    return np.stack([np.minimum(a, b), np.maximum(a, b)], axis=1)


@pytest.mark.parametrize("kind", ["rows", "permuted", "sparse"])
def test_pairs_come_in_canonical_order_by_key(kind):
    # the list is sorted by (lower key, higher key) whatever the cells: contact sums
    # (in list order) then depend only on the touching set and the ids
    atoms = random_polydisperse(500, [12.0, 10.0, 9.0], 0.2, 0.8, seed=3, dim=3,
                                pbc=(True, False, True))
    b, per = geometry_of(atoms)
    n = len(atoms)
    rng = np.random.default_rng(0)
    keys = {"rows": None, "permuted": rng.permutation(n),
            "sparse": rng.permutation(n) * 1000003 + 7}[kind]
    nl = NeighborList(skin=0.3)
    nl.build(atoms.positions, atoms.arrays["radius"], b, per, keys=keys)
    k = _keyed(nl, np.arange(n) if keys is None else keys)
    assert len(k) > 1000
    order = np.lexsort((k[:, 1], k[:, 0]))
    assert np.array_equal(order, np.arange(len(k))), "not in (lower, higher) key order"
    # still every pair once, as (min, max) rows
    assert listed_pairs(nl) == brute_pairs(atoms.positions, atoms.arrays["radius"],
                                           0.3, b, per)
    assert np.all(nl.pi[:nl.npairs] < nl.pj[:nl.npairs])


def test_order_does_not_depend_on_positions_cells_or_rows():
    # the same pairs from a translated sample (other cells, other traversal) and from
    # permuted rows: the same list, pair by pair, in ids
    atoms = random_polydisperse(400, [20.0, 16.0, 1.0], 0.2, 0.8, seed=4, dim=2)
    x, r = atoms.positions, atoms.arrays["radius"]
    b, per = geometry_of(atoms)
    ids = np.arange(len(x))
    ref = NeighborList(skin=0.3)
    ref.build(x, r, b, per, keys=ids)
    moved = NeighborList(skin=0.3)
    moved.build(x + [0.37, -0.61, 0.0], r, b, per, keys=ids)   # open box: same pairs
    assert np.array_equal(_keyed(ref, ids), _keyed(moved, ids))
    perm = np.random.default_rng(5).permutation(len(x))
    shuffled = NeighborList(skin=0.3)
    shuffled.build(x[perm], r[perm], b, per, keys=ids[perm])
    assert np.array_equal(_keyed(ref, ids), _keyed(shuffled, ids[perm]))


def test_duplicate_keys_order_by_rows():
    # a rank may hold one id twice (a periodic image): equal keys tie-break by row
    from ase_lsm.kernels.neighbors import canonical_pair_order
    key = np.array([5, 3, 5, 3, 9], dtype=np.int64)
    pi = np.array([0, 2, 1, 0, 3, 1], dtype=np.int64)
    pj = np.array([4, 4, 2, 1, 4, 4], dtype=np.int64)
    oi, oj = np.empty(6, np.int64), np.empty(6, np.int64)
    canonical_pair_order(pi, pj, 6, key, 3, 7, oi, oj)
    # lower-key end, then the other's key, then rows
    got = [(int(a), int(b)) for a, b in zip(oi, oj)]
    assert got == [(0, 1), (1, 2), (1, 4), (3, 4), (0, 4), (2, 4)]



def test_too_small_buffers_keep_the_first_pairs_and_report_the_count():
    # build_pairs writes every candidate where the next pair goes and counts only
    # the pairs: with buffers too small it must still hold exactly the first pairs
    # (the caller grows the buffers and calls again) and return the full count
    from ase_lsm.kernels.neighbors import build_pairs
    from ase_lsm.state.neighbors import _binned, cell_grid
    atoms = random_polydisperse(400, [8.0, 8.0, 8.0], 0.3, 0.6, seed=3, pbc=True)
    x, r = atoms.positions, atoms.arrays["radius"]
    box, per = geometry_of(atoms)
    skin = 0.2
    origin, h, ncell = cell_grid(x, 2 * r.max() + skin, box, per)
    binned = _binned(x, origin, h, ncell, box, per)
    big_i, big_j = np.zeros(20 * len(x), np.int64), np.zeros(20 * len(x), np.int64)
    m = build_pairs(x, r, skin, ncell, per, box, *binned, big_i, big_j)
    assert set(zip(big_i[:m].tolist(), big_j[:m].tolist())) == brute_pairs(
        x, r, skin, box, per)
    cap = m // 3
    small_i, small_j = np.full(cap, -1, np.int64), np.full(cap, -1, np.int64)
    assert build_pairs(x, r, skin, ncell, per, box, *binned, small_i, small_j) == m
    assert np.array_equal(small_i, big_i[:cap]) and np.array_equal(small_j, big_j[:cap])
