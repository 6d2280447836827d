"""Energy balance of a frictional, damped, fracturing run.

E_kin + E_elastic + E_released + E_dissipated is a constant of the dynamics. With the
discrete accounting of breaks and slips (the energy velocity Verlet's kicks transfer,
docs/physics.md) the residual is second order in dt; measured: 3.4e-5 at dt = 0.02 and
8.5e-6 at dt = 0.01 for this scene.
"""
import numpy as np

import ase_lsm as lsm


def run(dt, t_end=40.0):
    atoms = lsm.lattice.triangular(24, 24)
    E = lsm.effects
    atoms.calc = lsm.LatticeSolid([E.ElasticBond(k=1.0, r_cut=1.02),
                                   E.Friction(k_n=1.0, k_s=0.5, mu_s=0.6, mu_d=0.4),
                                   E.ViscousDamping(nu=0.05)])
    rng = np.random.default_rng(0)
    p = rng.normal(0, 0.05, (len(atoms), 3))
    p[:, 2] = 0
    y = atoms.positions[:, 1]
    p[:, 1] += 0.3 * (y - y.mean()) / np.ptp(y)     # pulled apart: it fractures
    atoms.set_momenta(p)
    dyn = lsm.md.LSMVerlet(atoms, timestep=dt)
    b0 = atoms.calc.energy_budget(atoms)
    totals = []
    dyn.attach(lambda: totals.append(atoms.calc.energy_budget(atoms)["total"]),
               interval=25)
    dyn.run(int(round(t_end / dt)))
    b = atoms.calc.energy_budget(atoms)
    return np.abs(np.array(totals) - b0["total"]).max() / b0["total"], b, atoms


def test_energy_budget_closes_and_converges_second_order():
    err1, b, atoms = run(0.02)
    # every channel took part
    assert atoms.calc.bonds.n_broken > 1000
    assert b["released"] > 0.1 and b["dissipated"] > 1.0
    assert atoms.calc.contacts.e_dissipated > 0 and atoms.calc.energy_damped > 0
    assert err1 < 1e-3                       # the bound
    err2, _, _ = run(0.01)
    assert err2 < err1 / 3                   # O(dt^2): halving dt divides it by ~4
