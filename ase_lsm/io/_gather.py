"""Collect per-particle and per-bond data in global-id order (rank 0 under MPI).

Every writer goes through here, so a file is the same whatever the decomposition:
particle rows sorted by ``lsm_id``, bond rows sorted by ``(id_i, id_j)`` with bonds
that two ranks both hold (across a domain boundary) written once.

``comm`` is an mpi4py-style communicator (``rank``, ``size``, ``gather``, ``bcast``)
or None for a serial run. Under MPI each rank's ``atoms`` is an
:class:`ase_lsm.parallel.ParallelAtoms` whose arrays hold only the particles it owns
(ghosts live in the calculator), and its bond table every bond with an end it owns,
so boundary bonds come from two ranks and are merged. The collective calls are made by
every rank; only rank 0 receives the merged data (other ranks get None).
"""
import numpy as np

from ..lattice.particles import ID, OMEGA, QUAT
from ..state.bonds import BondTable
from ..state.bonds import COLUMNS as BOND_COLUMNS   # one definition of the persistent columns


def comm_of(atoms, comm=None, where="this writer"):
    """The communicator an observer works with: ``comm`` if given, else the one of
    the atoms it observes (``ParallelAtoms.comm``), else None (serial).

    So a script made parallel by ``distribute()`` needs no ``comm=`` anywhere: every
    writer, log and analysis on distributed atoms is collective over their ranks.
    A ``comm`` that is not the atoms' communicator (another size) is refused.
    """
    own = getattr(atoms, "comm", None)
    if comm is None:
        return own
    if own is not None and getattr(own, "size", 1) != getattr(comm, "size", 1):
        raise ValueError(f"{where}: comm= has {getattr(comm, 'size', 1)} ranks but the "
                         f"atoms are distributed over {own.size}; leave comm=None to "
                         "use the atoms' communicator")
    return comm


def require_lsm(atoms, where):
    """Refuse, at construction, atoms without an ase_lsm calculator (no evaluation)."""
    calc = getattr(atoms, "calc", None)
    if calc is None or not hasattr(calc, "commit"):
        raise TypeError(f"{where}: atoms.calc must be an ase_lsm.LatticeSolid; attach "
                        "the calculator before creating the writer")


def is_root(comm):
    """True on rank 0 and in serial runs."""
    return comm is None or getattr(comm, "rank", 0) == 0


def _serial(comm):
    return comm is None or getattr(comm, "size", 1) == 1


def n_owned(atoms):
    """Number of particles this rank owns: every row of ``atoms`` (ghosts are kept
    by the parallel calculator, not in ``atoms.arrays``)."""
    return len(atoms)


def merge_by_id(parts):
    """Concatenate dicts of per-particle arrays and sort the rows by ``"id"``.

    Parameters
    ----------
    parts : list of dict of name -> (n_r, ...) ndarray
        One dict per rank, each with an int ``"id"`` entry.

    Returns
    -------
    dict of name -> (N, ...) ndarray, rows in increasing id.

    Raises
    ------
    ValueError if an id occurs twice (a particle owned by two ranks).
    """
    names = parts[0].keys()
    cat = {k: np.concatenate([p[k] for p in parts]) for k in names}
    order = np.argsort(cat["id"], kind="stable")
    out = {k: v[order] for k, v in cat.items()}
    sid = out["id"]
    if len(sid) > 1 and np.any(sid[1:] == sid[:-1]):
        dup = sid[1:][sid[1:] == sid[:-1]][:5]
        raise ValueError(f"particle ids {dup.tolist()} are owned by more than one rank "
                         "(or duplicated in atoms.arrays['lsm_id'])")
    return out


def merge_bonds(parts):
    """Merge per-rank bond rows into one table sorted by (id_i, id_j), each bond once.

    A bond held by two ranks must agree on its state (both ranks decide breaking from
    the same data); a disagreement raises ValueError naming the bond. Extra columns
    (``load`` of a RotationalBond table) are merged as the persistent ones.
    """
    names = [k for k in parts[0] if k in BOND_COLUMNS or k in EXTRA_BOND_COLUMNS]
    cat = {k: np.concatenate([p[k] for p in parts]) for k in names}
    order = np.lexsort((cat["id_j"], cat["id_i"]))
    cat = {k: v[order] for k, v in cat.items()}
    n = len(cat["id_i"])
    if n == 0:
        return cat
    new = np.ones(n, dtype=bool)
    a, b = cat["id_i"], cat["id_j"]
    new[1:] = (a[1:] != a[:-1]) | (b[1:] != b[:-1])
    if not new.all():
        first = np.cumsum(new) - 1
        keep = np.flatnonzero(new)
        for k in ("intact", "break_step"):
            bad = cat[k] != cat[k][keep][first]
            if bad.any():
                r = np.flatnonzero(bad)[0]
                raise ValueError(f"ranks disagree on the {k} of bond "
                                 f"({cat['id_i'][r]}, {cat['id_j'][r]})")
        cat = {k: v[keep] for k, v in cat.items()}
    return cat


def gather_by_id(fields, comm=None):
    """Gather a dict of per-particle arrays (with ``"id"``) to rank 0 in id order."""
    if _serial(comm):
        return merge_by_id([fields])
    parts = comm.gather(fields, root=0)
    return merge_by_id(parts) if comm.rank == 0 else None


#: per-bond attributes outside ``COLUMNS`` that writers may ask for (public
#: attributes of a RotationalBond table: (Fn, Fs, Mt, Mb) at the last evaluation
#: of each intact bond, at the breaking evaluation of each broken one)
EXTRA_BOND_COLUMNS = {"load": (4,)}


def bond_rows(table, extra=()):
    """The bond table's columns as a dict (copies), or an empty table for None.

    ``extra``: names of :data:`EXTRA_BOND_COLUMNS` to add (zeros if the table has
    no such attribute).
    """
    if table is None:
        rows = BondTable(np.zeros(0, np.int64), np.zeros(0, np.int64), 0.0, 0.0,
                         0.0).as_dict()
    else:
        rows = table.as_dict()
    n = len(rows["id_i"])
    for k in extra:
        v = getattr(table, k, None) if table is not None else None
        rows[k] = (np.zeros((n,) + EXTRA_BOND_COLUMNS[k]) if v is None
                   else np.array(v[:n], dtype=float))
    return rows


def gather_bonds(table, comm=None, extra=()):
    """Gather the bond table to rank 0, sorted by (id_i, id_j), duplicates removed."""
    rows = bond_rows(table, extra)
    if _serial(comm):
        return merge_bonds([rows])
    parts = comm.gather(rows, root=0)
    return merge_bonds(parts) if comm.rank == 0 else None


def gather_sum(value, comm=None):
    """Sum a scalar over ranks (result on every rank)."""
    if _serial(comm):
        return value
    return comm.allreduce(value)


def particle_fields(atoms, velocities=True, energies=None, forces=None,
                    rotation=False, torques=None, arrays=False):
    """The owned particles' data as a dict for :func:`gather_by_id`.

    Keys: id, position, radius, mass, numbers, [velocity], [energy], [force];
    ``rotation``: orientation (lsm_quat) and omega (lsm_omega) if the particles
    are rotational; [torque]; ``arrays``: every other ``atoms.arrays`` entry as
    ``"a:<name>"`` (user arrays included).
    """
    n = n_owned(atoms)
    a = atoms.arrays
    m = atoms.get_masses()[:n]
    out = {"id": np.asarray(a[ID][:n], dtype=np.int64),
           "position": a["positions"][:n].copy(),
           "radius": a["radius"][:n].copy(), "mass": m.copy(),
           "numbers": a["numbers"][:n].copy()}
    if velocities:
        p = a.get("momenta")
        out["velocity"] = (np.zeros((n, 3)) if p is None else p[:n] / m[:, None])
    if energies is not None:
        out["energy"] = np.asarray(energies[:n], dtype=float)
    if forces is not None:
        out["force"] = np.asarray(forces[:n], dtype=float)
    if rotation and QUAT in a:
        out["orientation"] = a[QUAT][:n].copy()
        out["omega"] = a[OMEGA][:n].copy()
    if torques is not None:
        out["torque"] = np.asarray(torques[:n], dtype=float)
    if arrays:
        for k, v in a.items():
            if k not in ("positions", "numbers", ID):
                out["a:" + k] = v[:n].copy()
    return out
