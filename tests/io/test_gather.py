"""The MPI merge logic, serially: per-rank pieces merge into the serial rows."""
import numpy as np
import pytest

from ase_lsm.io._gather import (bond_rows, merge_bonds, merge_by_id,
                                particle_fields)
from ase_lsm.io.events import merge_events, empty_events


def test_particle_pieces_merge_in_global_id_order(lattice_run):
    atoms, _ = lattice_run()
    atoms.get_forces()
    serial = merge_by_id([particle_fields(atoms)])
    perm = np.random.default_rng(0).permutation(len(atoms))
    a, b = atoms[perm[:100]], atoms[perm[100:]]
    merged = merge_by_id([particle_fields(a), particle_fields(b)])
    for k in serial:
        assert np.array_equal(merged[k], serial[k]), k


def test_a_particle_on_two_ranks_is_an_error(lattice_run):
    atoms, _ = lattice_run()
    with pytest.raises(ValueError, match=r"ids \[3\] are owned by more than one"):
        merge_by_id([particle_fields(atoms[[1, 3]]), particle_fields(atoms[[3, 4]])])


def test_boundary_bonds_held_by_two_ranks_are_written_once(lattice_run):
    atoms, dyn = lattice_run()
    dyn.run(20)
    rows = bond_rows(atoms.calc.bonds)
    n = len(rows["id_i"])
    rng = np.random.default_rng(1)
    # rank pieces overlap on 100 bonds, in scrambled order
    pa = rng.permutation(n)[: n // 2 + 50]
    pb = np.setdiff1d(np.arange(n), pa[:-100])
    parts = [{k: v[p] for k, v in rows.items()} for p in (pa, pb[::-1])]
    merged = merge_bonds(parts)
    for k in rows:
        assert np.array_equal(merged[k], rows[k]), k
    parts[1]["intact"] = parts[1]["intact"].copy()
    common = np.flatnonzero(np.isin(pb[::-1], pa))[0]
    parts[1]["intact"][common] ^= True
    with pytest.raises(ValueError, match="ranks disagree on the intact of bond"):
        merge_bonds(parts)


def test_events_from_two_ranks_merge_sorted_and_unique():
    ev = empty_events()
    a = {"step": np.array([3, 5]), "id_i": np.array([1, 2]), "id_j": np.array([2, 9]),
         "position": np.ones((2, 3)), "length": np.ones(2), "energy": np.ones(2)}
    b = {"step": np.array([5, 4]), "id_i": np.array([2, 0]), "id_j": np.array([9, 7]),
         "position": np.ones((2, 3)), "length": np.ones(2), "energy": np.ones(2)}
    m = merge_events([a, ev, b])
    assert m["step"].tolist() == [3, 4, 5]
    assert m["id_i"].tolist() == [1, 0, 2]


def test_writers_take_the_communicator_of_the_atoms():
    from types import SimpleNamespace
    from ase_lsm.io._gather import comm_of
    world2 = SimpleNamespace(size=2, rank=0)
    atoms = SimpleNamespace(comm=world2)
    assert comm_of(atoms) is world2                      # default: the atoms' own
    assert comm_of(SimpleNamespace()) is None            # plain Atoms: serial
    assert comm_of(atoms, world2) is world2
    with pytest.raises(ValueError, match="H5MDWriter: comm= has 3 ranks but the "
                       "atoms are distributed over 2; leave comm=None"):
        comm_of(atoms, SimpleNamespace(size=3, rank=0), "H5MDWriter")
