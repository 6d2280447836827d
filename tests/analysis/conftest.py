import numpy as np
import pytest

import ase_lsm as lsm
from ase_lsm.md import LSMVerlet


def breaking_lattice(nx=16, ny=16, sigma=0.03, seed=1):
    """Triangular lattice, brittle bonds (r_cut = 1.02) + repulsion, random momenta.

    With sigma = 0.03 and dt = 0.1 about 430 of 705 bonds break within 100 steps,
    steadily (the first after ~5 steps).
    """
    atoms = lsm.lattice.triangular(nx, ny)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0, r_cut=1.02),
                                   lsm.effects.Repulsion(k=1.0)])
    rng = np.random.default_rng(seed)
    p = rng.normal(0.0, sigma, (len(atoms), 3))
    p[:, 2] = 0.0
    atoms.set_momenta(p)
    return atoms


@pytest.fixture
def lattice_run():
    """(atoms, dyn) of a fresh breaking lattice with LSMVerlet(dt = 0.1)."""
    def make(**kw):
        atoms = breaking_lattice(**kw)
        return atoms, LSMVerlet(atoms, timestep=0.1)
    return make


@pytest.fixture
def make_lattice():
    """The factory :func:`breaking_lattice` (atoms only, no dynamics)."""
    return breaking_lattice
