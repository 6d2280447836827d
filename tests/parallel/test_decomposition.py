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
