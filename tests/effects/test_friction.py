"""Friction (Place & Mora 1999): static limit mu_s F_n, sliding at mu_d F_n.

Geometry: a particle (m = 1, R = 0.5) resting under gravity g = 1 on a fixed particle of
radius 1e5, so the support is flat to 1e-4 over the sliding distance and F_n = m g.
"""
import numpy as np
import pytest
from ase.constraints import FixAtoms

import ase_lsm as lsm

KN, KS, MU_S, MU_D, G = 1000.0, 500.0, 0.5, 0.3, 1.0


def block_on_plane(f_t, damping=None):
    big = 1e5
    delta = 1.0 * G / KN                       # equilibrium overlap: F_n = m g
    pos = [[0.0, -big, 0.0], [0.0, 0.5 - delta, 0.0]]
    atoms = lsm.lattice.make_particles(pos, [big, 0.5], [1e6, 1.0], dim=2)
    atoms.set_tags([0, 1])
    atoms.set_constraint(FixAtoms(indices=[0]))
    eff = [lsm.effects.Friction(k_n=KN, k_s=KS, mu_s=MU_S, mu_d=MU_D),
           lsm.effects.Gravity(g=(0.0, -G, 0.0), tags=(1,)),
           lsm.effects.ExternalForce(force=(f_t, 0.0, 0.0), tags=(1,))]
    if damping:
        eff.append(lsm.effects.ViscousDamping(nu=damping, tags=(1,)))
    atoms.calc = lsm.LatticeSolid(eff, skin=0.05)
    atoms.set_momenta(np.zeros((2, 3)))
    return atoms


def test_block_sticks_below_static_limit():
    # F_t = 0.9 mu_s F_n, loaded with critical damping (nu = 2 sqrt(k_s/m)) so the
    # spring does not overshoot: it settles at x = F_t / k_s and never slips
    f_t = 0.9 * MU_S * G
    atoms = block_on_plane(f_t, damping=2 * np.sqrt(KS))
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.002)
    slipped = []
    dyn.attach(lambda: slipped.append(bool(atoms.calc.contacts.slip.any())), interval=1)
    dyn.run(5000)
    assert not any(slipped)
    assert atoms.positions[1, 0] == pytest.approx(f_t / KS, rel=1e-2)
    assert abs(atoms.get_velocities()[1, 0]) < 1e-6


def test_block_slides_with_dynamic_friction_above_static_limit():
    # F_t = 1.5 mu_s F_n: slides; m a = F_t - mu_d F_n -> a = 0.45
    f_t = 1.5 * MU_S * G
    atoms = block_on_plane(f_t)
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.002)
    t, x = [], []
    dyn.attach(lambda: (t.append(dyn.get_time()), x.append(atoms.positions[1, 0])),
               interval=10)
    dyn.run(5000)
    t, x = np.array(t), np.array(x)
    late = t > 2.0
    a = 2 * np.polyfit(t[late], x[late], 2)[0]
    friction = f_t - 1.0 * a
    assert friction == pytest.approx(MU_D * G, rel=1e-2)
    assert atoms.calc.contacts.slip.all()


def test_contact_history_dropped_on_separation_and_keyed_by_ids():
    atoms = lsm.lattice.make_particles([[0, 0, 0], [0.99, 0, 0]], 0.5, 1.0)
    atoms.calc = lsm.LatticeSolid([lsm.effects.Friction(k_n=100, k_s=50, mu_s=0.6,
                                                        mu_d=0.4)])
    atoms.set_momenta([[0, 0.1, 0], [0, -0.1, 0]])      # shear the contact
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.001)
    dyn.run(20)
    c = atoms.calc.contacts
    assert c.n_active == 1 and np.abs(c.ft).max() > 0
    assert c.keys[c.active].tolist() == [[0, 1]]
    atoms.set_momenta([[-1.0, 0, 0], [1.0, 0, 0]])      # pull apart
    dyn.run(50)
    assert c.n_active == 0 and np.all(c.ft == 0)


def test_trial_evaluations_do_not_change_contact_history():
    from ase.calculators.fd import calculate_numerical_forces
    atoms = lsm.lattice.make_particles([[0, 0, 0], [0.95, 0.01, 0]], 0.5, 1.0)
    atoms.calc = lsm.LatticeSolid([lsm.effects.Friction(k_n=100, k_s=50, mu_s=0.6,
                                                        mu_d=0.4)])
    atoms.get_forces()
    before = atoms.calc.contacts.ft.copy()
    calculate_numerical_forces(atoms, eps=1e-4)
    atoms.get_forces()
    assert np.array_equal(atoms.calc.contacts.ft, before)
    assert atoms.calc.nsteps == 0


def test_two_contact_laws_for_the_same_pairs_are_refused():
    with pytest.raises(ValueError, match="both"):
        lsm.LatticeSolid([lsm.effects.Repulsion(k=1.0),
                          lsm.effects.Friction(k_n=1, k_s=1, mu_s=0.5, mu_d=0.5)])
    # disjoint tag selections are fine
    lsm.LatticeSolid([lsm.effects.Repulsion(k=1.0, tags=(1,)),
                      lsm.effects.Friction(k_n=1, k_s=1, mu_s=0.5, mu_d=0.5, tags=(2,))])
