"""Tests of the spatial order of samples (ase_lsm.lattice.order).

The order is what gives the force loops their memory locality (the speed-ups are
measured by benchmarks, docs/benchmarks.md); here: that it is a permutation of the
same sample, that it puts touching particles near each other in the arrays, and that
a simulation depends on the particles' ids, not on their rows.
"""
import warnings

import numpy as np
import pytest
from ase.constraints import FixAtoms

import ase_lsm as lsm
from ase_lsm.lattice import random_packing, spatial_order, spatially_sorted


def touching_pairs(atoms, tol=0.01):
    x = atoms.positions
    R = atoms.arrays["radius"]
    i, j = np.triu_indices(len(R), k=1)
    d = np.linalg.norm(x[i] - x[j], axis=1)
    near = d <= (R[i] + R[j]) * (1.0 + tol)
    return i[near], j[near]


@pytest.mark.parametrize("dim,size", [(2, (30.0, 18.0)), (3, (12.0, 9.0, 10.0))])
def test_a_spatial_packing_is_the_insertion_packing_reordered(dim, size):
    ins = random_packing(size, 0.4, 0.8, dim=dim, seed=5, order="insertion")
    sp = random_packing(size, 0.4, 0.8, dim=dim, seed=5)          # the default
    p = spatial_order(ins.positions, dim)
    assert np.array_equal(np.sort(p), np.arange(len(ins)))
    assert np.array_equal(sp.positions, ins.positions[p])
    assert np.array_equal(sp.arrays["radius"], ins.arrays["radius"][p])
    assert np.array_equal(sp.get_masses(), ins.get_masses()[p])
    assert np.array_equal(sp.arrays["lsm_id"], np.arange(len(sp)))


@pytest.mark.parametrize("dim,size", [(2, (40.0, 25.0)), (3, (13.0, 10.0, 11.0))])
def test_touching_particles_are_near_in_the_arrays(dim, size):
    ins = random_packing(size, 0.4, 0.8, dim=dim, seed=2, order="insertion")
    sp = random_packing(size, 0.4, 0.8, dim=dim, seed=2)
    n = len(sp)
    # bins of the mean spacing, rows along the shortest axis: a touching pair is at
    # most two rows (2D) / two slabs (3D) of bins apart, plus a bin or two
    h = (np.prod(size) / n) ** (1.0 / dim)
    bins = np.floor(np.array(size) / h) + 1
    per_bin = n / np.prod(bins)
    reach = 3.0 * (np.prod(bins) / bins.max()) * per_bin
    i, j = touching_pairs(sp)
    gap = np.abs(i - j)
    assert gap.max() < 1.5 * reach
    assert np.median(gap) < 0.5 * reach
    # in insertion order a touching pair's rows are 0.12 n (2D) / 0.17 n (3D) apart
    # on average at these sizes (measured; it tends to n / 3, uniform random rows,
    # as the packing grows), 5.8x / 3.4x more than in the spatial order
    i0, j0 = touching_pairs(ins)
    assert np.mean(np.abs(i0 - j0)) > 0.1 * n
    assert np.mean(np.abs(i0 - j0)) > 3.0 * np.mean(gap)


def test_order_runs_the_shortest_axis_fastest():
    # a 2D strip 40 long in y and 4 wide in x: consecutive rows step along x
    rng = np.random.default_rng(0)
    x = np.column_stack([rng.uniform(0, 4, 400), rng.uniform(0, 40, 400),
                         np.zeros(400)])
    p = spatial_order(x, dim=2)
    lo = x[:, :2].min(axis=0)
    span = x[:, :2].max(axis=0) - lo
    h = np.sqrt(span.prod() / 400)               # bins of the mean spacing
    row = np.floor((x[p, 1] - lo[1]) / h)
    assert np.all(np.diff(row) >= 0)             # row after row of bins along y
    col = np.floor((x[p, 0] - lo[0]) / h)
    same_row = np.diff(row) == 0
    assert np.all(np.diff(col)[same_row] >= 0)   # and along x within a row


def test_spatially_sorted_permutes_every_array_and_renumbers():
    atoms = random_packing((10.0, 10.0, 10.0), 0.4, 0.8, seed=1, order="insertion")
    lsm.lattice.add_rotation(atoms, omega=np.random.default_rng(3).normal(
        size=(len(atoms), 3)))
    atoms.set_momenta(np.random.default_rng(4).normal(size=(len(atoms), 3)))
    atoms.arrays["lsm_id"] = np.arange(len(atoms))[::-1].copy() + 100
    out = spatially_sorted(atoms)
    p = spatial_order(atoms.positions)
    for name in ("positions", "momenta", "radius", "masses", "lsm_quat",
                 "lsm_omega", "numbers"):
        assert np.array_equal(out.arrays[name], atoms.arrays[name][p]), name
    assert np.array_equal(out.arrays["lsm_id"], np.arange(len(out)))
    kept = spatially_sorted(atoms, renumber=False)
    assert np.array_equal(kept.arrays["lsm_id"], atoms.arrays["lsm_id"][p])
    assert out.calc is None and out.info == atoms.info
    assert np.array_equal(out.cell[:], atoms.cell[:])


def test_spatially_sorted_refuses_constraints():
    atoms = random_packing((8.0, 8.0, 8.0), 0.4, 0.8, seed=1)
    atoms.set_constraint(FixAtoms(indices=[0, 1]))
    with pytest.raises(ValueError, match="constraints.*sort the sample first"):
        spatially_sorted(atoms)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="shape"):
        spatial_order(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="NaN"):
        spatial_order(np.array([[0.0, 0, 0], [np.nan, 0, 0]]))
    with pytest.raises(ValueError, match="dim"):
        spatial_order(np.zeros((4, 3)), dim=1)
    with pytest.raises(ValueError, match="order must be"):
        random_packing((8.0, 8.0), 0.4, 0.8, dim=2, order="morton")
    assert np.array_equal(spatial_order(np.zeros((1, 3))), [0])
    assert np.array_equal(spatial_order(np.zeros((3, 3))), [0, 1, 2])   # ties


def run_rotating_friction(atoms, steps=150):
    """Grains with RotationalFriction under gravity on a floor (a settling pile)."""
    lsm.lattice.add_rotation(atoms)
    v = np.random.default_rng(0).normal(0, 0.05, (len(atoms), 3))   # by id
    atoms.set_momenta(v[atoms.arrays["lsm_id"]] * atoms.get_masses()[:, None])
    atoms.calc = lsm.LatticeSolid([
        lsm.effects.RotationalFriction(k_n=2000.0, k_s=600.0, mu_s=0.5, mu_d=0.4),
        lsm.effects.Gravity(g=(0.0, 0.0, -1.0)),
        lsm.effects.ElasticWall(label="floor", origin=(0, 0, 0), normal=(0, 0, 1),
                                k=2000.0)], skin=0.1)
    lsm.md.RotationalVerlet(atoms, timestep=0.002).run(steps)
    return atoms


def test_a_run_depends_on_the_ids_not_the_rows():
    # The same grains in insertion order and in spatial order with their ids kept:
    # contact forces are summed in the order of the ids (canonical pair order), so
    # the two runs are the same bit for bit, particle by particle (by id); the
    # energy is summed over the rows (gravity, the floor), so it agrees to round-off
    base = random_packing((8.0, 8.0, 8.0), 0.4, 0.8, seed=9, order="insertion")
    base.positions[:, 2] += 0.8
    base.cell[2, 2] += 4.0
    base.pbc = (True, True, False)
    a = run_rotating_friction(base.copy())
    b = run_rotating_friction(spatially_sorted(base, renumber=False))
    ia = np.argsort(a.arrays["lsm_id"])
    ib = np.argsort(b.arrays["lsm_id"])
    assert a.calc.contacts is not None
    for name in ("positions", "momenta", "lsm_quat", "lsm_omega"):
        assert np.array_equal(a.arrays[name][ia], b.arrays[name][ib]), name
    assert a.get_potential_energy() == pytest.approx(b.get_potential_energy(),
                                                      rel=1e-14)


def test_a_bonded_run_with_breaks_depends_on_the_ids_not_the_rows():
    # A bonded 2D packing shaken until 347 of its bonds break (measured), with
    # frictional contacts between freed particles: bonds and contacts alike are
    # summed in the order of the ids
    def run(atoms):
        v = np.random.default_rng(0).normal(0, 0.6, (len(atoms), 3))   # by id
        v[:, 2] = 0.0
        atoms.set_momenta(v[atoms.arrays["lsm_id"]] * atoms.get_masses()[:, None])
        atoms.calc = lsm.LatticeSolid([
            lsm.effects.ElasticBond(k=100.0, r_cut=1.02),
            lsm.effects.Friction(k_n=100.0, k_s=30.0, mu_s=0.5, mu_d=0.4)], skin=0.1)
        lsm.md.LSMVerlet(atoms, timestep=0.01).run(300)
        return atoms

    base = random_packing((20.0, 14.0), 0.4, 0.8, dim=2, seed=3, order="insertion")
    a = run(base.copy())
    b = run(spatially_sorted(base, renumber=False))
    assert a.calc.get_number_of_broken_bonds() == 347
    assert b.calc.get_number_of_broken_bonds() == 347
    ia = np.argsort(a.arrays["lsm_id"])
    ib = np.argsort(b.arrays["lsm_id"])
    for name in ("positions", "momenta"):
        assert np.array_equal(a.arrays[name][ia], b.arrays[name][ib]), name


def shuffled_lattice(nx=220, ny=200, seed=0):
    """A triangular lattice (44,000 discs) with its rows and ids shuffled."""
    atoms = lsm.lattice.triangular(nx, ny)
    p = np.random.default_rng(seed).permutation(len(atoms))
    out = atoms[p]
    out.arrays["lsm_id"] = np.arange(len(out))
    return atoms, out


def attach(atoms):
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)])
    atoms.get_forces()


def test_a_scattered_sample_gets_one_warning_that_says_what_to_do():
    ordered, shuffled = shuffled_lattice()
    with pytest.warns(lsm.LSMPerformanceWarning,
                      match=r"44,000 particles are in random order.*"
                            r"spatially_sorted\(atoms\)"):
        attach(shuffled)
    # rows in order but ids random: the pair rows are visited by id, also scattered
    ids_random = ordered.copy()
    ids_random.arrays["lsm_id"] = np.random.default_rng(1).permutation(len(ordered))
    with pytest.warns(lsm.LSMPerformanceWarning):
        attach(ids_random)
    # once per calculator: a new preparation (the cell changed: everything is
    # validated and rebuilt again) does not warn again
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        shuffled.cell = shuffled.cell * 1.01
        shuffled.positions += 1e-3
        shuffled.get_forces()
    # while a new calculator, once more
    with pytest.warns(lsm.LSMPerformanceWarning):
        attach(shuffled)


@pytest.mark.parametrize("make", ["lattice", "sorted", "small"])
def test_ordered_or_small_samples_do_not_warn(make):
    ordered, shuffled = shuffled_lattice()
    atoms = {"lattice": ordered, "sorted": spatially_sorted(shuffled),
             "small": shuffled_lattice(100, 100)[1]}[make]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        attach(atoms)
    # (the measure itself: a lattice steps ~1 spacing between rows; shuffled, 108
    # spacings, measured: ~0.5 sqrt(N) for random points in a square)
    from ase_lsm.lattice.order import scattered
    assert scattered(ordered.positions, ordered.arrays["lsm_id"], 2) is None
    assert 90 < scattered(shuffled.positions, shuffled.arrays["lsm_id"], 2) < 130


@pytest.mark.parametrize("jitter", [0.0, 1e-6, 1e-2])
def test_a_flat_sample_marked_3d_is_ordered_as_2d(jitter):
    # a planar lattice with dim 3 (z equal, or nearly): z is thinner than a spacing,
    # so it does not shrink the bins; the lattice is ordered, its shuffle is not
    from ase_lsm.lattice.order import scattered
    atoms = lsm.lattice.triangular(210, 210)
    x = atoms.positions.copy()
    x[:, 2] += np.random.default_rng(0).normal(0.0, jitter, len(x))
    ids = np.arange(len(x))
    assert scattered(x, ids, 3) is None
    p = np.random.default_rng(1).permutation(len(x))
    assert scattered(x[p], ids, 3) > 90
    q = spatial_order(x[p], dim=3)
    assert scattered(x[p][q], ids, 3) is None
    # the same order as the planar one
    assert np.array_equal(q, spatial_order(x[p], dim=2))
