"""Gather distributed data to one rank in global id order (output and tests only).

Every function is collective (call it on every rank) and returns the result on
``root`` and None elsewhere. Rows are sorted by global id (``lsm_id``; bonds by
``(id_i, id_j)``), so a parallel run's output is the same as a serial run's. Uses the
uppercase ``Gather``/``Gatherv`` on byte buffers.
"""
import numpy as np
from ase import Atoms

from ..lattice.particles import ID
from ..state.bonds import COLUMNS
from .exchange import layout_of, pack_rows, unpack_rows


def _gather_rows(comm, arrays, root=0):
    """dict of arrays with equal first dimension -> concatenated dict on root."""
    lay = layout_of(arrays)
    n = len(next(iter(arrays.values()))) if arrays else 0
    width = sum(lay_[3] for lay_ in lay)
    buf = pack_rows(arrays, lay, np.arange(n))
    counts = np.zeros(comm.Get_size(), dtype=np.int64)
    comm.Gather(np.array([n], dtype=np.int64), counts, root=root)
    if comm.Get_rank() == root:
        total = int(counts.sum())
        recv = np.empty(total * width, dtype=np.uint8)
        sizes = counts * width
        displ = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        comm.Gatherv(buf, [recv, sizes, displ, _byte()], root=root)
        return unpack_rows(recv, lay, total)
    comm.Gatherv(buf, None, root=root)
    return None


def _byte():
    from mpi4py import MPI
    return MPI.BYTE


def gather_arrays(atoms, names=None, root=0):
    """{name: array} of the whole system on ``root``, rows in global id order."""
    a = atoms.arrays
    names = sorted(a) if names is None else sorted(set(names) | {ID})
    got = _gather_rows(atoms.comm, {k: a[k] for k in names}, root)
    if got is None:
        return None
    order = np.argsort(got[ID], kind="stable")
    return {k: v[order] for k, v in got.items()}


def gather_atoms(atoms, root=0):
    """A plain serial ase.Atoms of the whole system on ``root`` (global id order)."""
    arrs = gather_arrays(atoms, root=root)
    if arrs is None:
        return None
    out = Atoms(cell=atoms.cell.copy(), pbc=atoms.pbc.copy(), info=dict(atoms.info))
    out.arrays = arrs
    return out


def gather_owner(atoms, root=0):
    """The rank owning each particle, in global id order, on ``root``."""
    own = np.full(len(atoms), atoms.comm.Get_rank(), dtype=np.int64)
    got = _gather_rows(atoms.comm, {"rank": own, ID: atoms.arrays[ID]}, root)
    if got is None:
        return None
    return got["rank"][np.argsort(got[ID], kind="stable")]


def gather_forces(atoms, root=0):
    """(ids, forces) of the last evaluation on ``root``, in global id order."""
    calc = atoms.calc
    f = calc.results["forces"]
    got = _gather_rows(atoms.comm, {"f": f, ID: atoms.arrays[ID]}, root)
    if got is None:
        return None
    order = np.argsort(got[ID], kind="stable")
    return got[ID][order], got["f"][order]


def gather_bonds(calc, root=0):
    """The bond table columns of the whole system on ``root``, sorted by id pair.

    A bond held by two ranks (one end on each) appears once; the two copies must agree
    on every column (intact, break_step, ...), which is checked: the parallel design
    makes a boundary bond break on both ranks at the same step.
    """
    t = calc.bonds
    got = _gather_rows(calc.comm, {c: t.column(c) for c in COLUMNS}, root)
    if got is None:
        return None
    order = np.lexsort((got["id_j"], got["id_i"]))
    g = {c: v[order] for c, v in got.items()}
    same = np.zeros(len(order), dtype=bool)
    same[1:] = (g["id_i"][1:] == g["id_i"][:-1]) & (g["id_j"][1:] == g["id_j"][:-1])
    for c in COLUMNS:
        v = g[c]
        dup = np.flatnonzero(same)
        nan_ok = v.dtype.kind == "f"     # r_prev is NaN before the first step
        if len(dup) and not np.array_equal(v[dup], v[dup - 1], equal_nan=nan_ok):
            bad = (v[dup] != v[dup - 1])
            if nan_ok:
                bad &= ~(np.isnan(v[dup]) & np.isnan(v[dup - 1]))
            k = dup[np.flatnonzero(bad)[0]]
            raise RuntimeError(f"bond ({g['id_i'][k]}, {g['id_j'][k]}) differs between "
                               f"the two ranks holding it in column {c!r}: "
                               f"{v[k - 1]} vs {v[k]}")
    return {c: v[~same] for c, v in g.items()}
