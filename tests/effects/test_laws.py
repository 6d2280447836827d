"""Force laws: analytic two- and three-particle cases, gradients, invariances.

Expected numbers are derived by hand from eq. (1) F = k (r - r0) e (bond) and eq. (2)
F = k (r - R_i - R_j) e for r < R_i + R_j (repulsion) of Abe, Place & Mora (2004).
"""
import numpy as np
import pytest
from ase.calculators.fd import calculate_numerical_forces

import ase_lsm as lsm
from tests.conftest import two_particles


def bonded(atoms, k=2.0, r_cut=1.2, rep=None, **kw):
    eff = [lsm.effects.ElasticBond(k=k, r_cut=r_cut)]
    if rep:
        eff.append(lsm.effects.Repulsion(k=rep))
    atoms.calc = lsm.LatticeSolid(eff, **kw)
    atoms.get_forces()      # bonds made at this geometry: r0 = current lengths
    return atoms


def test_stretched_bond_force_and_energy():
    atoms = bonded(two_particles(1.0), k=2.0)
    atoms.positions[1, 0] = 1.1          # stretch by 0.1
    f = atoms.get_forces()
    # F_0 = +k (r - r0) e_01 = 2 * 0.1 along +x; F_1 opposite
    assert f[0] == pytest.approx([0.2, 0, 0], abs=1e-14)
    assert f[1] == pytest.approx([-0.2, 0, 0], abs=1e-14)
    assert atoms.get_potential_energy() == pytest.approx(0.5 * 2.0 * 0.1 ** 2, rel=1e-12)
    assert atoms.get_potential_energies() == pytest.approx([0.005, 0.005], rel=1e-12)


def test_compressed_bond_pushes_apart():
    atoms = bonded(two_particles(1.0), k=3.0)
    atoms.positions[1] = [0.0, 0.9, 0.0]  # rotate and compress by 0.1
    f = atoms.get_forces()
    assert f[1] == pytest.approx([0, 0.3, 0], abs=1e-14)


def test_bond_acts_at_exactly_r_cut_and_not_beyond():
    atoms = bonded(two_particles(1.0), k=1.0, r_cut=1.25)
    atoms.positions[1, 0] = 1.25          # exactly r_cut * r0: still intact
    assert atoms.get_forces()[0, 0] == pytest.approx(0.25, abs=1e-14)
    atoms.positions[1, 0] = 1.25 + 1e-12
    assert np.all(atoms.get_forces() == 0.0)
    assert atoms.get_potential_energy() == 0.0


def test_repulsion_only_while_overlapping():
    atoms = two_particles(1.2, radius=0.5)
    atoms.calc = lsm.LatticeSolid([lsm.effects.Repulsion(k=4.0)])
    assert np.all(atoms.get_forces() == 0.0)
    atoms.positions[1, 0] = 0.9           # overlap 0.1
    f = atoms.get_forces()
    assert f[1] == pytest.approx([0.4, 0, 0], abs=1e-14)
    assert atoms.get_potential_energy() == pytest.approx(0.5 * 4 * 0.01, rel=1e-12)
    atoms.positions[1, 0] = 1.0           # exactly touching: no force
    assert np.all(atoms.get_forces() == 0.0)


def test_polydisperse_repulsion_uses_sum_of_radii():
    pos = [[0, 0, 0], [2.5, 0, 0]]
    atoms = lsm.lattice.make_particles(pos, [0.6, 2.0], [1.0, 5.0])
    atoms.calc = lsm.LatticeSolid([lsm.effects.Repulsion(k=10.0)])
    # gap = 2.5 - 2.6 = -0.1 -> |F| = 1.0
    assert atoms.get_forces()[0] == pytest.approx([-1.0, 0, 0], abs=1e-13)


def test_three_particle_chain_newton_third_law():
    pos = [[0, 0, 0], [1, 0, 0], [2, 0, 0]]
    atoms = lsm.lattice.make_particles(pos, 0.5, 1.0)
    bonded(atoms, k=1.0)
    atoms.positions[:] = [[0, 0, 0], [1.05, 0.02, 0], [2.0, 0.0, 0.01]]
    f = atoms.get_forces()
    assert np.abs(f.sum(axis=0)).max() < 1e-15
    # middle particle: bond 0-1 stretched, 1-2 compressed -> both pull it back (-x)
    assert f[1, 0] < 0


@pytest.mark.parametrize("rep", [None, 1.5])
def test_forces_are_minus_energy_gradient(rep):
    atoms = lsm.lattice.fcc(2, 2, 2, spacing=1.0)
    bonded(atoms, k=1.7, r_cut=1.5, rep=rep)
    rng = np.random.default_rng(3)
    atoms.positions += rng.normal(0, 0.03, atoms.positions.shape)
    if rep:   # break a bond and push that pair into overlap so repulsion acts
        atoms.calc.bonds.intact[0] = False
        i, j = atoms.calc.bonds.i[0], atoms.calc.bonds.j[0]
        atoms.positions[j] = atoms.positions[i] + 0.9 * (
            atoms.positions[j] - atoms.positions[i])
    f = atoms.get_forces()
    fd = calculate_numerical_forces(atoms, eps=1e-6)
    assert np.abs(f - fd).max() < 1e-8
    if rep:
        assert atoms.calc.results["energy_contributions"]["Repulsion"] > 0


def test_translation_and_rotation_invariance():
    atoms = lsm.lattice.fcc(2, 2, 2)
    bonded(atoms, k=1.0, rep=1.0)
    rng = np.random.default_rng(4)
    atoms.positions += rng.normal(0, 0.05, atoms.positions.shape)
    e = atoms.get_potential_energy()
    f = atoms.get_forces()
    atoms.positions += [1e3, -2e3, 5e2]
    assert atoms.get_potential_energy() == pytest.approx(e, rel=1e-9)
    assert np.abs(atoms.get_forces() - f).max() < 1e-9
    atoms.positions -= [1e3, -2e3, 5e2]
    c, s = np.cos(0.7), np.sin(0.7)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    atoms.positions = atoms.positions @ rot.T
    assert atoms.get_potential_energy() == pytest.approx(e, rel=1e-12)
    assert np.abs(atoms.get_forces() - f @ rot.T).max() < 1e-12


def test_stress_is_strain_derivative_of_energy():
    atoms = lsm.lattice.triangular(6, 6, pbc=True)
    bonded(atoms, k=1.0)
    rng = np.random.default_rng(5)
    atoms.positions[:, :2] += rng.normal(0, 0.02, (len(atoms), 2))
    s = atoms.get_stress(voigt=False)
    # sigma_xx = (1/A) dE/d eps_xx (2D: stress per unit length)
    area = atoms.cell[0, 0] * atoms.cell[1, 1]
    def energy_at(eps):
        a = atoms.copy()
        a.calc = atoms.calc
        a.set_cell(a.cell * [1 + eps, 1, 1], scale_atoms=True)
        return a.get_potential_energy()
    h = 1e-6
    dEde = (energy_at(h) - energy_at(-h)) / (2 * h)
    assert s[0, 0] == pytest.approx(dEde / area, rel=1e-6)
