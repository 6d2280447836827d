"""The fast lattice builders give exactly what a straightforward construction gives.

The reference builds below are the original (pre issue 12) construction: positions
from a meshgrid of integer indices, ``ase.Atoms`` from a symbol string. Every array,
the cell, pbc and info must be bit-identical, because the bit-for-bit equivalence
tests and the ESyS comparison scenes are built with these functions.
"""
import numpy as np
import pytest
from ase import Atoms

import ase_lsm as lsm
from ase_lsm.state.memory import InsufficientMemoryError


def _reference_atoms(pos, radius, mass, cell, pbc, dim):
    n = len(pos)
    atoms = Atoms("H" * n if n else "", positions=pos, cell=cell, pbc=pbc)
    atoms.set_masses(np.full(n, float(mass)))
    atoms.set_array("radius", np.full(n, float(radius)))
    atoms.set_array("lsm_id", np.arange(n, dtype=np.int64))
    atoms.info["lsm_dim"] = dim
    return atoms


def reference_triangular(nx, ny, spacing=1.0, mass=1.0, pbc=False):
    h = spacing * np.sqrt(3.0) / 2.0
    pos = []
    for iy in range(ny):             # rows along x, odd rows shifted by half a spacing
        for ix in range(nx):
            pos.append([(ix + 0.5 * (iy % 2)) * spacing, iy * h, 0.0])
    pos = np.array(pos, dtype=float).reshape(-1, 3)
    if pbc:
        pos[:, :2] += [0.25 * spacing, 0.5 * h]
    return _reference_atoms(pos, spacing / 2.0, mass, [nx * spacing, ny * h, spacing],
                            (pbc, pbc, False), 2)


def reference_fcc(nx, ny, nz, spacing=1.0, mass=1.0, pbc=False):
    a = np.sqrt(2.0) * spacing
    basis = [[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]]
    pos = [[(ix + b[0]) * a, (iy + b[1]) * a, (iz + b[2]) * a]
           for ix in range(nx) for iy in range(ny) for iz in range(nz) for b in basis]
    pos = np.array(pos) + 0.25 * a
    return _reference_atoms(pos, spacing / 2.0, mass, [nx * a, ny * a, nz * a], pbc, 3)


def assert_identical(a, b):
    assert len(a) == len(b)
    assert sorted(a.arrays) == sorted(b.arrays)
    for key in b.arrays:
        assert a.arrays[key].dtype == b.arrays[key].dtype, key
        assert np.array_equal(a.arrays[key], b.arrays[key]), key
    assert np.array_equal(a.cell[:], b.cell[:])
    assert np.array_equal(a.pbc, b.pbc)
    assert a.info == b.info
    assert a.get_chemical_symbols() == b.get_chemical_symbols()


@pytest.mark.parametrize("nx,ny,spacing,mass,pbc", [
    (1, 1, 1.0, 1.0, False), (3, 2, 1.0, 1.0, False), (10, 8, 2.0, 3.0, False),
    (8, 8, 1.0, 1.0, True), (7, 6, 0.3, 0.5, True), (40, 33, 1.0, 1.0, False)])
def test_triangular_identical_to_reference_construction(nx, ny, spacing, mass, pbc):
    assert_identical(lsm.lattice.triangular(nx, ny, spacing, mass, pbc),
                     reference_triangular(nx, ny, spacing, mass, pbc))


@pytest.mark.parametrize("n,spacing,pbc", [
    ((1, 1, 1), 1.0, False), ((3, 3, 3), 1.0, True), ((4, 5, 6), 0.7, False),
    ((2, 7, 3), 1.0, True)])
def test_fcc_identical_to_reference_construction(n, spacing, pbc):
    assert_identical(lsm.lattice.fcc(*n, spacing=spacing, pbc=pbc),
                     reference_fcc(*n, spacing=spacing, pbc=pbc))


def test_make_particles_refuses_a_formula_as_symbol():
    with pytest.raises(ValueError, match="chemical symbol"):
        lsm.lattice.make_particles([[0, 0, 0]], 0.5, 1.0, symbol="H2")


@pytest.mark.parametrize("build,size", [
    # 1e12 particles x >= 88 B (measured build peak) = 88 TB: more than any machine
    (lambda: lsm.lattice.triangular(10 ** 6, 10 ** 6), "1,000,000,000,000"),
    (lambda: lsm.lattice.fcc(10 ** 4, 10 ** 4, 10 ** 4), "4,000,000,000,000"),
])
def test_impossible_lattice_is_refused_with_its_size(build, size):
    with pytest.raises(InsufficientMemoryError, match=size) as err:
        build()
    assert "GiB" in str(err.value)
    assert isinstance(err.value, MemoryError)


def test_memory_limit_variable_lowers_the_limit(monkeypatch):
    # 100 x 100 particles x 120 B (BUILD_BYTES_PER_PARTICLE) = 1.2 MB > 1 MB
    monkeypatch.setenv("ASE_LSM_MEMORY_LIMIT", "1000000")
    with pytest.raises(InsufficientMemoryError, match="10,000 particles"):
        lsm.lattice.triangular(100, 100)
    monkeypatch.setenv("ASE_LSM_MEMORY_LIMIT", "2000000")
    assert len(lsm.lattice.triangular(100, 100)) == 10000
