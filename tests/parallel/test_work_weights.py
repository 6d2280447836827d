"""Work weights of distribute(balance="work"): each effect adds its cost of a step to
the particles it involves (Runtime.add_work), half an interaction's at each end.
The costs are the runtimes' constants (nanoseconds of the reference machine, from
``bench balance --costs``); these tests check where they land, not their values."""
import numpy as np
import pytest

import ase_lsm as lsm
from ase_lsm.effects.base import add_ends
from ase_lsm.effects.bond import BondRuntime
from ase_lsm.effects.friction import FrictionRuntime
from ase_lsm.effects.hertz_mindlin import HertzMindlinRuntime
from ase_lsm.effects.rotational_bond import RotationalBondRuntime


def test_add_ends_splits_a_cost_and_leaves_ghost_ends_to_their_owner():
    w = np.zeros(3)
    # rows 0-2 local; row 5 a ghost (its half is counted on the rank owning it)
    add_ends(w, np.array([0, 1, 0]), np.array([2, 5, 1]), 8.0)
    assert w.tolist() == [8.0, 8.0, 4.0]


def three_discs(law):
    # discs 0 and 1 overlap (0.9 apart, radii 0.5); disc 2, 1.8 from disc 1, touches
    # neither
    x = [[0.0, 0.0, 0.0], [0.9, 0.0, 0.0], [2.7, 0.0, 0.0]]
    a = lsm.lattice.make_particles(x, 0.5, 1.0, cell=(10.0, 10.0, 10.0))
    if law.rotational:
        lsm.lattice.add_rotation(a)
    a.calc = lsm.LatticeSolid([law])
    dyn = (lsm.md.RotationalVerlet if law.rotational else lsm.md.LSMVerlet)(
        a, timestep=0.01)
    dyn.run(1)                  # (the contact is committed)
    rt, = a.calc.runtimes
    return a, rt


@pytest.mark.parametrize("law, cost", [
    (lsm.effects.Friction(k_n=1.0, k_s=0.4, mu_s=0.5, mu_d=0.4),
     FrictionRuntime.touch_ns),
    (lsm.effects.RotationalFriction(k_n=1.0, k_s=0.4, mu_s=0.5, mu_d=0.4),
     FrictionRuntime.rot_touch_ns),
    (lsm.effects.HertzMindlin(E=20.0, nu=0.25, mu_s=0.5, mu_d=0.4),
     HertzMindlinRuntime.touch_ns),
])
def test_a_touching_contact_weighs_on_both_its_discs_and_nothing_else(law, cost):
    a, rt = three_discs(law)
    assert rt.table.n_active == 1
    w = np.zeros(3)
    rt.add_work(w, 3)
    assert w.tolist() == [0.5 * cost, 0.5 * cost, 0.0]
    # a contact that separated weighs nothing once committed
    a.set_momenta([[-5.0, 0, 0], [5.0, 0, 0], [0, 0, 0]])
    (lsm.md.RotationalVerlet if law.rotational else lsm.md.LSMVerlet)(
        a, timestep=0.01).run(3)
    assert rt.table.n_active == 0
    w = np.zeros(3)
    rt.add_work(w, 3)
    assert w.tolist() == [0.0, 0.0, 0.0]


def test_intact_bonds_weigh_on_their_ends_and_broken_ones_do_not():
    a = lsm.lattice.triangular(4, 4)
    a.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0, r_cut=1.05)])
    a.get_forces()
    rt, = a.calc.runtimes
    t = a.calc.bonds
    deg = np.bincount(t.i, minlength=len(a)) + np.bincount(t.j, minlength=len(a))
    w = np.zeros(len(a))
    rt.add_work(w, len(a))
    assert np.array_equal(w, 0.5 * BondRuntime.bond_ns * deg)
    # break the bonds of particle 5 (moved away in the plane): its weight and its
    # neighbours' lose those bonds
    a.positions[5] += [0.0, 3.0, 0.0]
    lsm.md.LSMVerlet(a, timestep=0.01).run(1)
    assert t.n_broken == deg[5]
    on = t.intact
    deg2 = (np.bincount(t.i[on], minlength=len(a))
            + np.bincount(t.j[on], minlength=len(a)))
    w = np.zeros(len(a))
    rt.add_work(w, len(a))
    assert w[5] == 0.0 and np.array_equal(w, 0.5 * BondRuntime.bond_ns * deg2)


def test_a_rotational_bond_weighs_its_own_figure_on_its_ends():
    a, effects = lsm.effects.RotationalBond.example()
    a.calc = lsm.LatticeSolid(effects)
    a.get_forces()
    rt, = [r for r in a.calc.runtimes if isinstance(r, RotationalBondRuntime)]
    t = a.calc.bonds
    assert len(t) and t.n_broken == 0
    deg = np.bincount(t.i, minlength=len(a)) + np.bincount(t.j, minlength=len(a))
    w = np.zeros(len(a))
    rt.add_work(w, len(a))
    assert np.array_equal(w, 0.5 * RotationalBondRuntime.bond_ns * deg)
    assert RotationalBondRuntime.bond_ns != BondRuntime.bond_ns
