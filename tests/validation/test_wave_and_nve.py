"""The paper's verification: wave speeds in the 2D triangular lattice; NVE energy.

Expected numbers: v_p = sqrt(9/8) = 1.0607, v_s = sqrt(3/8) = 0.6124 for k = m =
spacing = 1 (Abe, Place & Mora 2004, eq. 8; lsm-physics.md 4.1). Tolerances 3% and 4%
are the issue's acceptance bands; ESyS-Particle 2.3.5 on this exact test measures
1.0336 and 0.5984, and its P/S peak times are the reference for the arrival check.
"""
import numpy as np
import pytest
from ase.md.verlet import VelocityVerlet

import ase_lsm as lsm
from ase_lsm.verification import wave_test, V_P, V_S


@pytest.fixture(scope="module")
def wave():
    return wave_test(n=64, dt=0.05, t_end=45.0)


def test_p_and_s_wave_speeds_match_lattice_theory(wave):
    assert wave["v_p"] == pytest.approx(V_P, rel=0.03)
    assert wave["v_s"] == pytest.approx(V_S, rel=0.04)


def test_arrival_times_match_esys_particle_run(wave):
    # ESyS-Particle 2.3.5, same test (lsm-physics.md 4.1): P peaks 11.15, 15.00, 18.90,
    # 22.75; S peaks 18.10, 24.80, 31.50, 38.15, read to 0.05 (the time step)
    assert wave["t_p"] == pytest.approx([11.15, 15.00, 18.90, 22.75], abs=0.06)
    assert wave["t_s"] == pytest.approx([18.10, 24.80, 31.50, 38.15], abs=0.06)


def test_nve_energy_drift_bonded_fcc_plain_ase_verlet():
    atoms = lsm.lattice.fcc(5, 5, 5, spacing=1.0, mass=1.0)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)])
    rng = np.random.default_rng(0)
    atoms.set_momenta(rng.normal(0, 0.05, (len(atoms), 3)))
    e0 = atoms.get_potential_energy() + atoms.get_kinetic_energy()
    energies = []
    dyn = VelocityVerlet(atoms, timestep=0.02)
    dyn.attach(lambda: energies.append(atoms.get_potential_energy()
                                       + atoms.get_kinetic_energy()), interval=50)
    dyn.run(5000)
    drift = np.abs(np.array(energies) - e0).max() / e0
    assert drift < 5e-4
