"""Decomposition geometry and the one-rank parallel path (in process, no mpiexec)."""
import numpy as np
import pytest

import ase_lsm as lsm
from ase_lsm.parallel.decomposition import Decomposition, choose_grid
from ase_lsm.parallel.exchange import layout_of, pack_rows, unpack_rows


def test_choose_grid_cuts_the_long_axis_and_never_z_in_2d():
    assert choose_grid(2, [100.0, 50.0, 1.0], dim=2) == (2, 1, 1)
    assert choose_grid(2, [50.0, 100.0, 1.0], dim=2) == (1, 2, 1)
    assert choose_grid(4, [100.0, 100.0, 1.0], dim=2) == (2, 2, 1)
    assert choose_grid(8, [10.0, 10.0, 10.0], dim=3) == (2, 2, 2)
    assert choose_grid(3, [10.0, 10.0, 10.0], dim=2)[2] == 1
    # the paper's wave lattice (64 x 55) on 4 ranks: 2 x 2 beats interior slabs
    assert choose_grid(4, [64.0, 55.4, 0.0], dim=2) == (2, 2, 1)
    assert choose_grid(2, [55.4, 64.0, 0.0], dim=2, per=(True, True, False)) == \
        (1, 2, 1)


def test_owner_wraps_periodic_axes_and_clamps_open_ones():
    d = Decomposition((2, 2, 1), lo=[0, 0, 0], hi=[10, 8, 1],
                      per=[True, False, False], rank=0)
    x = np.array([[1.0, 1.0, 0], [6.0, 1.0, 0], [11.0, 1.0, 0], [-1.0, -5.0, 0],
                  [1.0, 50.0, 0]])
    # rank = cx * 2 + cy; x = 11 wraps to 1, x = -1 wraps to 9; y clamps
    assert d.owner(x).tolist() == [0, 2, 0, 2, 1]
    assert d.neighbours == [1, 2, 3]            # diagonal included, no duplicates


def test_periodic_distance_to_a_box_uses_the_minimum_image():
    d = Decomposition((2, 1, 1), lo=[0, 0, 0], hi=[10, 1, 1],
                      per=[True, False, False], rank=0)
    xw = d.wrap(np.array([[9.5, 0, 0], [5.5, 0, 0], [2.0, 0, 0]]))
    # rank 1 owns [5, 10): 9.5 is inside, 5.5 inside, 2.0 is 2 (to 0 via 10) or 3 away
    assert np.allclose(d.distance2_to(1, xw), [0.0, 0.0, 4.0])
    assert np.allclose(d.distance2_to(0, xw), [0.25, 0.25, 0.0])


def test_pack_unpack_roundtrip_keeps_every_dtype():
    arrs = {"a": np.arange(12.0).reshape(4, 3), "b": np.array([1, 2, 3, 4], np.int64),
            "c": np.array([True, False, True, True])}
    lay = layout_of(arrs)
    out = unpack_rows(pack_rows(arrs, lay, np.array([3, 1])), lay, 2)
    for k in arrs:
        assert np.array_equal(out[k], arrs[k][[3, 1]]) and out[k].dtype == arrs[k].dtype


def test_one_rank_parallel_run_is_bitwise_the_serial_run():
    def make():
        a = lsm.lattice.triangular(16, 12, pbc=True)
        rng = np.random.default_rng(4)
        a.set_momenta(rng.normal(0, 0.02, (len(a), 3)) * [1, 1, 0])
        return a

    def effects():
        return [lsm.effects.ElasticBond(k=1.0, r_cut=1.02), lsm.effects.Repulsion(k=1.0)]

    s = make()
    s.calc = lsm.LatticeSolid(effects())
    lsm.md.LSMVerlet(s, timestep=0.05).run(100)
    p = lsm.parallel.distribute(make())
    calc = lsm.LatticeSolid(effects())
    p.calc = calc
    assert isinstance(p.calc, lsm.parallel.ParallelLatticeSolid) and p.calc is calc
    lsm.md.LSMVerlet(p, timestep=0.05).run(100)
    assert s.calc.bonds.n_broken > 0
    assert np.array_equal(p.positions, s.positions)
    assert np.array_equal(p.calc.bonds.break_step, s.calc.bonds.break_step)
    assert p.calc.get_number_of_broken_bonds() == s.calc.bonds.n_broken
    assert p.get_potential_energy() == s.get_potential_energy()
    assert p.calc.energy_released == pytest.approx(s.calc.energy_released, rel=1e-14)
    assert p.get_global_number_of_atoms() == len(s)
    g = lsm.parallel.gather_atoms(p)
    assert np.array_equal(g.arrays["lsm_id"], np.arange(len(s)))


def test_distributed_atoms_refuse_index_based_operations():
    p = lsm.parallel.distribute(lsm.lattice.triangular(4, 4))
    with pytest.raises(NotImplementedError):
        del p[0]
    from ase.constraints import FixAtoms
    with pytest.raises(NotImplementedError, match="constraints"):
        p.set_constraint(FixAtoms([0]))


def test_moved_cuts_give_owners_and_boxes_that_agree():
    d = Decomposition((3, 2, 1), lo=[0, 0, 0], hi=[30, 10, 1],
                      per=[True, False, False], rank=4)
    d.set_cuts([[0.0, 4.0, 21.0, 30.0], [0.0, 7.0, 10.0], [0.0, 1.0]])
    assert not d.uniform and d.min_width() == 3.0
    rng = np.random.default_rng(0)
    x = rng.uniform([-30, -5, 0], [60, 15, 1], (2000, 3))
    own = d.owner(x)
    xw = d.wrap(x)
    for r in range(6):
        inside = d.distance2_to(r, xw) == 0.0
        # a position is in the box of its owner, and of no other rank's
        assert np.array_equal(inside, own == r), r
    # rank 4 = (cx 2, cy 0): x in [21, 30), y below 7 (open axis: down to -inf)
    assert d.box_lo[0] == 21.0 and d.box_hi[0] == 30.0 and d.box_hi[1] == 7.0
    with pytest.raises(ValueError, match="4 increasing values"):
        d.set_cuts([[0.0, 22.0, 21.0, 30.0], [0.0, 7.0, 10.0], [0.0, 1.0]])


def test_balanced_cuts_reach_the_quantiles_within_their_limits():
    from ase_lsm.parallel.decomposition import balanced_cuts
    d = Decomposition((4, 1, 1), lo=[0, 0, 0], hi=[40, 1, 1],
                      per=[False] * 3, rank=0)
    x = np.random.default_rng(1).uniform(0, 1, 40000) ** 3 * 40    # dense near 0
    hist = [np.histogram(x, bins=4000, range=(0, 40))[0], None, None]
    ranges = [(0.0, 40.0), None, None]
    passes = 0
    while True:
        old = d.cuts[0].copy()
        c = balanced_cuts(d, hist, 4000, w_min=0.5, ranges=ranges)
        if c is None:
            break
        # a cut stays between its old neighbours (a particle moves by one slab at
        # most; the outer bounds of an open axis are no neighbours); no slab < w_min
        assert np.all(c[0][2:-1] > old[1:-2]) and np.all(c[0][1:-2] < old[2:-1])
        assert np.diff(c[0]).min() >= 0.5 * (1 - 1e-12)
        d.set_cuts(c)
        passes += 1
    counts = np.bincount(d.owner(np.c_[x, np.zeros((len(x), 2))]), minlength=4)
    # the sample's quantiles (about 40 q^3: 0.625, 5, 16.875; to the bin width
    # 0.01); the edge slab below the first is unbounded (open axis): its nominal
    # bound, the particles' extent 0, is at least w_min below the first cut
    assert passes >= 2
    assert np.allclose(d.cuts[0][1:4], np.quantile(x, [0.25, 0.5, 0.75]), atol=0.02)
    assert d.cuts[0][0] == min(0.0, d.cuts[0][1] - 0.5)
    assert np.all(np.abs(counts - 10000) < 150), counts
    # nothing moves once the cuts are there
    assert balanced_cuts(d, hist, 4000, w_min=0.5, ranges=ranges) is None


def test_periodic_cuts_keep_every_slab_at_w_min():
    from ase_lsm.parallel.decomposition import balanced_cuts
    d = Decomposition((4, 1, 1), lo=[0, 0, 0], hi=[40, 1, 1],
                      per=[True, False, False], rank=0)
    x = np.random.default_rng(1).uniform(0, 1, 40000) ** 3 * 40
    hist = [np.histogram(x, bins=4000, range=(0, 40))[0], None, None]
    for _ in range(10):
        c = balanced_cuts(d, hist, 4000, w_min=1.5)
        if c is None:
            break
        d.set_cuts(c)
    # the first slab [0, c1) is a real one here: held at w_min (the quantile ~0.63
    # is narrower); the others reach the sample's quantiles 1/2 and 3/4
    assert d.cuts[0][0] == 0.0 and d.cuts[0][-1] == 40.0
    assert np.isclose(d.cuts[0][1], 1.5)
    assert np.allclose(d.cuts[0][2:4], np.quantile(x, [0.5, 0.75]), atol=0.02)


def test_distribute_refuses_an_unknown_balance_mode_and_keeps_equal_slabs_without():
    a = lsm.lattice.triangular(8, 8)
    with pytest.raises(ValueError, match=r"balance='fast'; use one of 'work', 'count', 'time', None"):
        lsm.parallel.distribute(a, balance="fast")
    p = lsm.parallel.distribute(a, balance=None)
    assert p.domain.uniform and p.domain.balance is None and len(p) == len(a)


def test_open_axis_cuts_follow_particles_that_left_the_distribution_box():
    from ase_lsm.parallel.decomposition import balanced_cuts
    # distributed over [0, 10); the particles then moved to [8, 30)
    d = Decomposition((2, 1, 1), lo=[0, 0, 0], hi=[10, 1, 1], per=[False] * 3, rank=0)
    x = np.linspace(8.0, 30.0, 2201)
    hist = [np.histogram(x, bins=220, range=(8.0, 30.0))[0], None, None]
    for _ in range(6):
        c = balanced_cuts(d, hist, 220, w_min=1.0, ranges=[(8.0, 30.0), None, None])
        if c is None:
            break
        assert c[0][0] == 8.0 and c[0][-1] == 30.0     # nominal outer bounds
        d.set_cuts(c)
    # the cut went past the old upper bound 10, to the median 19
    assert np.isclose(d.cuts[0][1], 19.0, atol=0.02)
    own = d.owner(np.c_[x, np.zeros((len(x), 2))])
    assert abs(int((own == 0).sum()) - int((own == 1).sum())) <= 3


def test_a_particle_outside_its_box_moves_one_slab_at_most():
    # (review of the balancing) open x, 3 slabs, the middle one at w_min; a particle
    # of rank 0 has drifted 0.49 (< skin / 2) into rank 1's slab since the last
    # rebuild. With the halo as margin, no cut passes within it of an old cut, so
    # its new owner is still a neighbour of rank 0 (ranks 0 and 1), never rank 2
    from ase_lsm.parallel.decomposition import balance_min_width, balanced_cuts
    R, skin = 0.5, 1.0
    halo = 2 * R + skin
    w_min = balance_min_width(R, halo)
    d = Decomposition((3, 1, 1), lo=[0, 0, 0], hi=[30, 1, 1], per=[False] * 3, rank=0)
    d.set_cuts([[0.0, 10.0, 10.0 + w_min, 30.0], [0, 1], [0, 1]])
    xp = np.array([[10.44, 0.5, 0.5]])
    x = np.concatenate([np.random.default_rng(0).uniform(0, 10, 9000),
                        np.linspace(10, 30, 1000)])
    hist = [np.histogram(x, bins=1024, range=(0, 30))[0], None, None]
    c = balanced_cuts(d, hist, 1024, w_min, ranges=[(0.0, 30.0), None, None],
                      margin=halo)
    assert c is not None
    old = d.cuts[0].copy()
    d.set_cuts(c)
    assert d.owner(xp)[0] in (0, 1)
    assert np.all(c[0][1:-1] >= old[:-2] + halo - 1e-12)


def test_open_axis_with_three_slabs_follows_particles_past_every_cut():
    # (review) every particle beyond the old last cut: the outer bounds are nominal,
    # so the cuts are not held at w_min from them and keep moving
    from ase_lsm.parallel.decomposition import balanced_cuts
    d = Decomposition((3, 1, 1), lo=[0, 0, 0], hi=[30, 1, 1], per=[False] * 3, rank=0)
    x = np.random.default_rng(2).uniform(25, 60, 3501)
    for _ in range(12):
        rng_ = (x.min(), x.max())
        hist = [np.histogram(x, bins=1024, range=rng_)[0], None, None]
        c = balanced_cuts(d, hist, 1024, 3.0, ranges=[rng_, None, None], margin=2.0)
        if c is None:
            break
        d.set_cuts(c)
    counts = np.bincount(d.owner(np.c_[x, np.zeros((len(x), 2))]), minlength=3)
    assert counts.min() > 0.95 * len(x) / 3, counts
