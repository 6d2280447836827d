"""Displacement and strain: an affine deformation is recovered exactly."""
import numpy as np
import pytest

import ase_lsm as lsm
from ase_lsm.analysis import (Displacement, deformation_gradient, green_strain,
                              to_universe)


def deformed_frames(F, dim=2):
    atoms = lsm.lattice.triangular(8, 8) if dim == 2 else lsm.lattice.fcc(2, 2, 2)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)])
    atoms.get_forces()
    b = atoms.copy()
    b.positions = atoms.positions @ F.T
    return atoms, b


def test_affine_deformation_gives_its_green_strain_2d():
    # Given a uniform 2D deformation: 1% stretch in x, 0.5% shear
    F = np.array([[1.01, 0.005, 0.0], [0.0, 0.998, 0.0], [0.0, 0.0, 1.0]])
    a, b = deformed_frames(F)
    u = to_universe([a, b], bonds=a.calc.bonds)
    # When the displacement/strain analysis runs
    d = Displacement(u, tensor=True).run()
    E = 0.5 * (F.T @ F - np.eye(3))
    # Then the displacement is (F - I) X and every particle has the strain E
    assert np.allclose(d.results.displacement[1], a.positions @ (F - np.eye(3)).T,
                       atol=2e-6)
    assert np.allclose(d.results.strain[0], 0.0, atol=1e-6)
    assert np.allclose(d.results.strain[1], E, atol=1e-5)
    # tr E = E_xx + E_yy; von Mises of the in-plane deviator
    tr = E[0, 0] + E[1, 1]
    dev = E[:2, :2] - tr / 2 * np.eye(2)
    assert np.allclose(d.results.volumetric[1], tr, atol=1e-5)
    assert np.allclose(d.results.shear[1], np.sqrt(2 / 3 * np.sum(dev * dev)),
                       atol=1e-5)


def test_deformation_gradient_exact_in_float64_3d():
    F = np.array([[1.02, 0.01, 0.0], [0.0, 0.99, 0.003], [0.004, 0.0, 1.01]])
    a, b = deformed_frames(F, dim=3)
    t = a.calc.bonds
    G = deformation_gradient(a.positions, b.positions, np.stack([t.i, t.j], 1), dim=3)
    assert np.allclose(G, F, rtol=0, atol=1e-12)
    assert np.allclose(green_strain(G), 0.5 * (F.T @ F - np.eye(3)), atol=1e-12)


def test_particle_without_enough_neighbours_gets_nan():
    X = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])
    G = deformation_gradient(X, X, np.array([[0, 1], [1, 2]]), dim=2)
    assert np.isnan(G).all()


def test_displacement_uses_the_minimum_image_on_periodic_axes():
    atoms = lsm.lattice.triangular(8, 8, pbc=True)
    b = atoms.copy()
    Lx = atoms.cell[0, 0]
    b.positions[0, 0] += 0.1 - Lx        # moved by +0.1 through the boundary
    u = to_universe([atoms, b])
    d = Displacement(u, strain=False).run()
    assert d.results.displacement[1, 0, 0] == pytest.approx(0.1, abs=1e-5)
