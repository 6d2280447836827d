"""Tests of the insertion-by-tangency random packing (ase_lsm.lattice.random_pack).

Bounds on packing fraction and coordination were measured for seeds 0-3 with radii in
[0.5, 1.0]; each assert states the measured range. Coordination counts pairs with a
gap <= 1% of R_i + R_j ("near contacts", what a bond search with a small relative gap
tolerance would bond).
"""
import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ase_lsm.lattice.random_pack import random_packing

RMIN, RMAX = 0.5, 1.0


def pair_geometry(atoms, dim):
    """All pairs (brute force): separations |d_ij| (minimum image) and R_i + R_j."""
    x = atoms.positions[:, :dim]
    R = atoms.arrays["radius"]
    i, j = np.triu_indices(len(R), k=1)
    d = x[i] - x[j]
    if atoms.pbc[0]:
        L = atoms.cell.lengths()[:dim]
        d -= L * np.round(d / L)
    return i, j, np.linalg.norm(d, axis=1), R[i] + R[j]


def packing_fraction(atoms, dim, size):
    R = atoms.arrays["radius"]
    vol = np.pi * R ** 2 if dim == 2 else 4.0 / 3.0 * np.pi * R ** 3
    return vol.sum() / np.prod(size)


def near_contacts(atoms, dim, gap=0.01):
    i, j, d, s = pair_geometry(atoms, dim)
    near = d <= s * (1.0 + gap)
    n = len(atoms)
    coord = np.bincount(np.r_[i[near], j[near]], minlength=n)
    graph = coo_matrix((np.ones(near.sum()), (i[near], j[near])), shape=(n, n))
    ncomp, _ = connected_components(graph, directed=False)
    return coord, ncomp


CASES = {   # name: (dim, size, pbc)
    "2d": (2, (40.0, 40.0), False),
    "2d_pbc": (2, (30.0, 30.0), True),
    "3d": (3, (14.0, 14.0, 14.0), False),
    "3d_pbc": (3, (10.0, 10.0, 10.0), True),
}


@pytest.fixture(scope="module", params=list(CASES))
def case(request):
    dim, size, pbc = CASES[request.param]
    atoms = random_packing(size, RMIN, RMAX, dim=dim, seed=0, pbc=pbc)
    return request.param, dim, size, pbc, atoms


def test_reproducible_by_seed():
    a = random_packing((20, 20), RMIN, RMAX, dim=2, seed=7)
    b = random_packing((20, 20), RMIN, RMAX, dim=2, seed=7)
    c = random_packing((20, 20), RMIN, RMAX, dim=2, seed=8)
    assert len(a) == len(b)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.arrays["radius"], b.arrays["radius"])
    assert len(a) != len(c) or not np.array_equal(a.positions, c.positions)


def test_atoms_layout(case):
    name, dim, size, pbc, atoms = case
    n = len(atoms)
    assert n > 250
    assert atoms.info["lsm_dim"] == dim
    np.testing.assert_array_equal(atoms.arrays["lsm_id"], np.arange(n))
    if dim == 2:
        np.testing.assert_allclose(atoms.cell.lengths(), [size[0], size[1], 2 * RMAX])
        assert tuple(atoms.pbc) == (pbc, pbc, False)
        assert np.all(atoms.positions[:, 2] == 0.0)
    else:
        np.testing.assert_allclose(atoms.cell.lengths(), size)
        assert tuple(atoms.pbc) == (pbc, pbc, pbc)
    # default mass = density (1) * volume
    R = atoms.arrays["radius"]
    vol = np.pi * R ** 2 if dim == 2 else 4.0 / 3.0 * np.pi * R ** 3
    np.testing.assert_allclose(atoms.get_masses(), vol, rtol=1e-12)


def test_radii_within_bounds_and_near_uniform(case):
    name, dim, size, pbc, atoms = case
    R = atoms.arrays["radius"]
    assert R.min() >= RMIN and R.max() <= RMAX
    # the radius-histogram cap: no 1/16 bin holds more than 1.25x its uniform share
    # (+1, + the dim unconstrained seed particles)
    counts, _ = np.histogram(R, bins=16, range=(RMIN, RMAX))
    assert counts.max() <= 1.25 * (len(R) + 16) / 16 + 1 + dim
    assert counts.min() > 0.4 * len(R) / 16          # measured >= 0.59x
    assert 0.70 < R.mean() < 0.75                     # measured 0.714 - 0.737


def test_no_overlap_brute_force(case):
    name, dim, size, pbc, atoms = case
    _, _, d, s = pair_geometry(atoms, dim)
    assert np.all(d >= s * (1.0 - 1e-3))   # default overlap_tol = 1e-3


def test_inside_box(case):
    name, dim, size, pbc, atoms = case
    x = atoms.positions[:, :dim]
    L = np.asarray(size)
    if pbc:
        assert np.all(x >= 0.0) and np.all(x < L)
    else:
        R = atoms.arrays["radius"][:, None]
        assert np.all(x - R >= 0.0) and np.all(x + R <= L)


# measured packing fraction for seed 0 (seeds 0-3 in brackets)
PHI_MIN = {
    "2d": 0.75,      # 0.770 (0.770 - 0.779)
    "2d_pbc": 0.77,  # 0.791 (0.786 - 0.795)
    "3d": 0.49,      # 0.509 (0.508 - 0.515); a 14 rmax box, walls loosen the packing
    "3d_pbc": 0.53,  # 0.553 (0.551 - 0.561)
}

# measured mean near contacts per particle for seed 0 (seeds 0-3)
COORD_MIN = {
    "2d": 3.7,       # 3.86 (3.86 - 3.93)
    "2d_pbc": 3.9,   # 4.03 (4.03 - 4.06)
    "3d": 5.1,       # 5.32 (5.32 - 5.37)
    "3d_pbc": 5.8,   # 6.07 (6.03 - 6.09)
}


def test_packing_fraction(case):
    name, dim, size, pbc, atoms = case
    assert packing_fraction(atoms, dim, size) > PHI_MIN[name]


def test_near_contact_network(case):
    name, dim, size, pbc, atoms = case
    coord, ncomp = near_contacts(atoms, dim)
    assert coord.mean() > COORD_MIN[name]
    # guaranteed by construction: every particle touches an earlier one
    assert coord.min() >= 1          # nobody isolated (min 1 with walls, 2-3 periodic)
    assert ncomp == 1                # one connected near-contact network


def test_larger_2d_density():
    # 60 x 60 box, ~1700 particles: measured phi 0.780, coordination 3.93
    size = (60.0, 60.0)
    atoms = random_packing(size, RMIN, RMAX, dim=2, seed=1)
    assert packing_fraction(atoms, 2, size) > 0.77
    coord, ncomp = near_contacts(atoms, 2)
    assert coord.mean() > 3.8 and ncomp == 1


def test_scalar_mass_density_and_tolerance():
    a = random_packing((12, 12), RMIN, RMAX, dim=2, seed=3, mass=2.5)
    np.testing.assert_array_equal(a.get_masses(), 2.5)
    b = random_packing((12, 12), RMIN, RMAX, dim=2, seed=3, density=3.0,
                       overlap_tol=1e-6)
    R = b.arrays["radius"]
    np.testing.assert_allclose(b.get_masses(), 3.0 * np.pi * R ** 2, rtol=1e-12)
    _, _, d, s = pair_geometry(b, 2)
    assert np.all(d >= s * (1.0 - 1e-6))


def test_max_particles_monodisperse_and_tiny_box():
    a = random_packing((20, 20, 20), RMIN, RMAX, dim=3, seed=0, max_particles=50)
    assert len(a) == 50
    mono = random_packing((15, 15), 0.5, 0.5, dim=2, seed=0)
    assert np.all(mono.arrays["radius"] == 0.5)
    assert packing_fraction(mono, 2, (15, 15)) > 0.75       # measured 0.775
    tiny = random_packing((2.0, 2.0), RMIN, RMAX, dim=2, seed=0)
    assert len(tiny) >= 1
    x, R = tiny.positions[:, :2], tiny.arrays["radius"][:, None]
    assert np.all(x - R >= 0) and np.all(x + R <= 2.0)


@pytest.mark.parametrize("kwargs, match", [
    (dict(size=(10, 10), rmin=0.0, rmax=1.0, dim=2), "rmin"),
    (dict(size=(10, 10), rmin=-1.0, rmax=1.0, dim=2), "rmin"),
    (dict(size=(10, 10), rmin=1.0, rmax=0.5, dim=2), "rmax"),
    (dict(size=(10, 10), rmin=0.5, rmax=1.0, dim=3), "3 entries"),
    (dict(size=(10, 10, 10), rmin=0.5, rmax=1.0, dim=2), "2 entries"),
    (dict(size=(10, 10), rmin=0.5, rmax=1.0, dim=4), "dim"),
    (dict(size=(1.5, 10), rmin=0.5, rmax=1.0, dim=2), "2 \\* rmax"),
    (dict(size=(10, 0), rmin=0.5, rmax=1.0, dim=2), "> 0"),
    (dict(size=(5, 10), rmin=0.5, rmax=1.0, dim=2, pbc=True), "6 \\* rmax"),
    (dict(size=(10, 10), rmin=0.5, rmax=1.0, dim=2, overlap_tol=0.0), "overlap_tol"),
    (dict(size=(10, 10), rmin=0.5, rmax=1.0, dim=2, mass=-1.0), "mass"),
    (dict(size=(10, 10), rmin=0.5, rmax=1.0, dim=2, density=0.0), "density"),
    (dict(size=(10, 10), rmin=0.5, rmax=1.0, dim=2, max_particles=0),
     "max_particles"),
    (dict(size="abc", rmin=0.5, rmax=1.0, dim=2), "size"),
])
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        random_packing(**kwargs)


@pytest.mark.parametrize("case", [
    ((40.0, 40.0), 2, False, 0), ((30.0, 30.0), 2, True, 1),
    ((14.0, 14.0, 14.0), 3, False, 0), ((10.0, 10.0, 10.0), 3, True, 2),
    ((60.0, 12.0), 2, False, 5), ((20.0, 8.0, 9.0), 3, False, 3)])
def test_block_search_gives_the_ring_search_packing(case, monkeypatch):
    """The nearest-particle search by occupied blocks (default, issue 12) must give
    bit for bit the packing of the original ring search: ESyS comparison scenes and
    tests are built with these seeds."""
    import ase_lsm.lattice.random_pack as rp
    size, dim, pbc, seed = case
    fast = random_packing(size, RMIN, RMAX, dim=dim, seed=seed, pbc=pbc)
    monkeypatch.setattr(rp, "_SEARCH", "rings")
    ref = random_packing(size, RMIN, RMAX, dim=dim, seed=seed, pbc=pbc)
    assert len(fast) == len(ref)
    np.testing.assert_array_equal(fast.positions, ref.positions)
    np.testing.assert_array_equal(fast.arrays["radius"], ref.arrays["radius"])
    np.testing.assert_array_equal(fast.get_masses(), ref.get_masses())


def test_impossible_packing_is_refused_with_its_size():
    from ase_lsm.state.memory import InsufficientMemoryError
    # a 1000^3 box of radii >= 0.05: up to 0.7405 * 1e9 / (4/3 pi 0.05^3) * 1.05
    # ~ 1.5e12 particles, x 136 B of capacity ~ 200 TB
    with pytest.raises(InsufficientMemoryError, match="random packing of up to") as e:
        random_packing((1000.0, 1000.0, 1000.0), 0.05, 0.1, dim=3)
    assert "GiB" in str(e.value) and "max_particles" in str(e.value)


@pytest.mark.parametrize("size, dim, pbc", [((16.0, 16.0, 16.0), 3, False),
                                            ((12.0, 12.0, 12.0), 3, True),
                                            ((30.0, 30.0), 2, True)])
def test_same_seed_same_packing_every_call(size, dim, pbc):
    """Determinism: repeated calls with one seed give one packing (3D, periodic)."""
    ref = random_packing(size, RMIN, RMAX, dim=dim, seed=4, pbc=pbc)
    for _ in range(2):
        again = random_packing(size, RMIN, RMAX, dim=dim, seed=4, pbc=pbc)
        np.testing.assert_array_equal(again.positions, ref.positions)
        np.testing.assert_array_equal(again.arrays["radius"], ref.arrays["radius"])


@pytest.mark.parametrize("case", [((14.0, 14.0, 14.0), 3, False, 0),
                                  ((10.0, 10.0, 10.0), 3, True, 2),
                                  ((40.0, 40.0), 2, False, 0)])
def test_prefetch_and_slots_do_not_change_the_packing(case, monkeypatch):
    """Prefetching the next attempt's cells (its random numbers drawn ahead) and the
    number of inline cell slots are memory-access choices only: without prefetching
    and with linked lists only (no slots) the packing is the same bit for bit."""
    import ase_lsm.lattice.random_pack as rp
    size, dim, pbc, seed = case
    fast = random_packing(size, RMIN, RMAX, dim=dim, seed=seed, pbc=pbc)
    monkeypatch.setattr(rp, "_PF_LINES", -1)
    nopf = random_packing(size, RMIN, RMAX, dim=dim, seed=seed, pbc=pbc)
    monkeypatch.setattr(rp, "_SLOTS", 0)
    plain = random_packing(size, RMIN, RMAX, dim=dim, seed=seed, pbc=pbc)
    for other in (nopf, plain):
        assert len(other) == len(fast)
        np.testing.assert_array_equal(other.positions, fast.positions)
        np.testing.assert_array_equal(other.arrays["radius"], fast.arrays["radius"])


def test_slots_are_cache_line_aligned():
    from ase_lsm.lattice.random_pack import _aligned_empty
    for n in (1, 7, 1000):
        a = _aligned_empty((n, 6, 4))
        assert a.shape == (n, 6, 4) and a.flags.c_contiguous
        assert a.ctypes.data % 64 == 0


def test_isotropic_and_uniform(case):
    """Contact normals without a preferred direction (mean |n_a| = 0.5 in 3D,
    2/pi = 0.637 in 2D for isotropic normals) and no density layering between
    the halves of the box. Measured for seeds 0-3: |n_a| within 0.013 of the
    isotropic value; the packing fractions of two halves differ by 0.002 - 0.034
    (seed 0: <= 0.031, 3d_pbc; 0.075 for 3d_pbc seed 3: ~330 particles)."""
    name, dim, size, pbc, atoms = case
    i, j, d, s = pair_geometry(atoms, dim)
    near = d <= s * 1.01
    x = atoms.positions[:, :dim]
    dv = x[j[near]] - x[i[near]]
    if pbc:
        L = np.asarray(size)
        dv -= L * np.round(dv / L)
    nabs = np.abs(dv / np.linalg.norm(dv, axis=1)[:, None]).mean(axis=0)
    iso = 0.5 if dim == 3 else 2.0 / np.pi
    assert np.all(np.abs(nabs - iso) < 0.03), nabs
    R = atoms.arrays["radius"]
    vol = np.pi * R ** 2 if dim == 2 else 4.0 / 3.0 * np.pi * R ** 3
    for a in range(dim):
        lo = x[:, a] < size[a] / 2
        phi_lo = vol[lo].sum() / (np.prod(size) / 2)
        phi_hi = vol[~lo].sum() / (np.prod(size) / 2)
        assert abs(phi_lo - phi_hi) < 0.04, (a, phi_lo, phi_hi)
