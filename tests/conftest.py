import os
import signal
import sys

import numpy as np
import pytest

# MPI tests start the venv's mpiexec (MPICH from PyPI), never a system one.
os.environ["PATH"] = os.path.dirname(sys.executable) + os.pathsep + os.environ["PATH"]


def _terminated(signum, frame):
    # SIGTERM (e.g. CI's `timeout` around pytest) ends the run as Ctrl-C does, so that
    # a running MPI test's clean-up (tests/mpi_helpers.py: end its own process group)
    # runs instead of leaving its job to its own timeout
    raise KeyboardInterrupt(f"signal {signum}")


signal.signal(signal.SIGTERM, _terminated)

import ase_lsm as lsm  # noqa: E402


def two_particles(r, radius=0.5, mass=1.0, axis=(1.0, 0.0, 0.0), dim=3):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    pos = np.array([[0.0, 0.0, 0.0], list(r * axis)])
    return lsm.lattice.make_particles(pos, radius, mass, dim=dim)


@pytest.fixture
def bonded_pair():
    """Two unit-mass particles of radius 0.5 at distance 1, bonded (r0 = 1)."""
    def make(k=1.0, r_cut=1.1, repulsion=None):
        atoms = two_particles(1.0)
        effects = [lsm.effects.ElasticBond(k=k, r_cut=r_cut)]
        if repulsion is not None:
            effects.append(lsm.effects.Repulsion(k=repulsion))
        atoms.calc = lsm.LatticeSolid(effects)
        atoms.get_forces()
        return atoms
    return make


def random_polydisperse(n, box, rmin, rmax, seed=0, dim=3, pbc=False):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0, 1, (n, 3)) * box
    if dim == 2:
        pos[:, 2] = 0.0
    rad = rng.uniform(rmin, rmax, n)
    return lsm.lattice.make_particles(pos, rad, 1.0, cell=box, pbc=pbc, dim=dim)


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
        return atoms, lsm.md.LSMVerlet(atoms, timestep=0.1)
    return make


@pytest.fixture
def make_lattice():
    """The factory :func:`breaking_lattice` (atoms only, no dynamics)."""
    return breaking_lattice
