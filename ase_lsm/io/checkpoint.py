"""Checkpoint and restart: continue a run bit for bit from a file.

A checkpoint is an H5MD file (one frame, float64; ``universe()`` and MDAnalysis open it
like a trajectory) plus ``/ase_lsm/checkpoint`` with everything a fresh process needs
to continue exactly where the run stopped:

``atoms/<name>``  every ``atoms.arrays`` entry (positions, momenta, masses, numbers,
                  radius, user arrays), rows in global-id order; attrs cell, pbc, info
``calc/``         the calculator's :meth:`~ase_lsm.LatticeSolid.state_dict`, as an
                  HDF5 tree (dicts are groups, arrays datasets, scalars attributes):
                  ``particle/`` (forces the integrator holds, committed orientations,
                  by id), ``pairs/`` (the positions the Verlet list was built at: a
                  load builds it again there, in its canonical order by id),
                  ``effects/<k>_<Name>/`` per listed effect its ``global`` attributes
                  and ``bond``, ``pair``, ``particle`` blocks, keyed by global ids
                  (``state.rows``)
attrs             calc_params (JSON: effects, bond_tol, skin, overlap_warning),
                  state_format, dyn_nsteps, timestep, dynamics (module.class)

Nothing here names an effect: whatever a runtime's ``state()`` holds is stored and
given back to ``load_state()``. Writing goes to a temporary file that replaces
``path`` only when complete (``os.replace``), so a crash leaves the previous
checkpoint intact; an existing file is never replaced unless ``overwrite=True`` (or by
the :class:`Checkpointer` that created it). Under MPI every block is gathered to rank 0
by global id (``state.rows.merge``), so a checkpoint can be read at any rank count; the
pair list is then not stored (it is per rank), and the first step after such a restart
rebuilds it: equal to rounding, not bit for bit. Checkpoints of the first format
(ase_lsm 0.1, no ``calc/``) are refused with a message saying so.
"""
import importlib
import json
import os
from dataclasses import dataclass

import numpy as np
from ase import Atoms

from ..calculator import LatticeSolid, READABLE_STATE_FORMATS, STATE_FORMAT
from ..effects.base import Effect
from ..lattice.particles import ID
from ..state import rows as keyed
from ._files import LSMFileError, atomic_path, check_new_path_on_root
from ._gather import _serial, comm_of, gather_by_id, is_root, n_owned
from .h5md import H5MDWriter, open_h5md
from ._calc import ensure_evaluated

GROUP = "ase_lsm/checkpoint"


def _jsonable_info(info):
    out = {}
    for k, v in info.items():
        try:
            json.dumps(v)
        except TypeError:
            raise TypeError(f"atoms.info[{k!r}] = {v!r} cannot be stored in a "
                            "checkpoint (not JSON-serialisable)") from None
        out[k] = v
    return json.dumps(out)


def _calc_params(calc):
    skin = calc.nlist.skin if calc.nlist is not None else None
    return json.dumps({"effects": [e.todict() for e in calc.scene.effects],
                       "bond_tol": calc.bond_tol, "skin": skin,
                       "overlap_warning": calc.overlap_warning})


def write_checkpoint(path, atoms, dyn=None, overwrite=False, comm=None):
    """Write everything needed to continue the run bit for bit.

    Parameters
    ----------
    path : str or os.PathLike
    atoms : ase.Atoms with an ase_lsm.LatticeSolid calculator
    dyn : ase.md.MolecularDynamics, optional
        Its ``nsteps``, ``dt`` and class are stored so :meth:`Restart.dynamics`
        continues the step count (observer intervals stay in phase).
    overwrite : bool
        Replace an existing ``path`` (atomically). Without it, FileExistsError.
    comm : mpi4py communicator, optional
        Collective: every rank calls; rank 0 writes. Default: the atoms'
        communicator (``ParallelAtoms.comm``), so distributed runs need no comm=.

    Raises
    ------
    FileExistsError, TypeError (non-JSON ``atoms.info``), ValueError (constraints
    on a system whose rows are not in global-id order).
    """
    comm = comm_of(atoms, comm, "write_checkpoint")
    root = is_root(comm)
    path = check_new_path_on_root(path, overwrite, comm)
    calc = ensure_evaluated(atoms)
    n = n_owned(atoms)
    ids = np.asarray(atoms.arrays[ID], dtype=np.int64)
    fields = {"id": ids[:n]}
    for name, arr in atoms.arrays.items():
        if name != ID:
            fields["a:" + name] = arr[:n].copy()
    cons = None
    if atoms.constraints:
        if not (_serial(comm) and np.array_equal(ids, np.arange(len(ids)))):
            raise ValueError("constraints can be checkpointed only for a serial run "
                             "whose particles are in global-id order")
        cons = json.dumps([c.todict() for c in atoms.constraints], default=_np_json)
    data = gather_by_id(fields, comm)
    state = gather_state(calc.state_dict(), comm)
    info = _jsonable_info(atoms.info)
    if not root:
        w = H5MDWriter(None, atoms, dyn=dyn, comm=comm, energies=False)
        w.write()
        w.close()
        _written(comm)
        return None
    with atomic_path(path) as tmp:
        w = H5MDWriter(tmp, atoms, dyn=dyn, overwrite=True, comm=comm,
                       energies=False)
        try:
            w.write()
            _write_state(w.file, atoms, calc, dyn, data, state, info, cons)
        finally:
            w.close()
    _written(comm)
    return path


def gather_state(state, comm=None):
    """A calculator state_dict of the whole system on rank 0 (None elsewhere):
    particle rows concatenated in id order, every effect's keyed blocks merged by key
    (``state.rows.merge``: a boundary bond held by two ranks is kept once), globals
    from rank 0 (they are the same on every rank); the per-rank pair list dropped."""
    if _serial(comm):
        return state
    parts = comm.gather(state, root=0)
    if comm.rank != 0:
        return None
    out = dict(parts[0])
    out["pairs"] = None
    out["particle"] = keyed.merge("particle", [p["particle"] for p in parts])
    effects = []
    for k, st in enumerate(parts[0]["effects"]):
        e = dict(st)
        for kind in ("bond", "pair", "particle"):
            if kind in st:
                e[kind] = keyed.merge(kind, [p["effects"][k][kind] for p in parts])
        effects.append(e)
    out["effects"] = effects
    return out


def _written(comm):
    """Collective end of a write: no rank returns (and reads the file, as a restart
    does) before rank 0 has renamed it into place."""
    if not _serial(comm):
        comm.Barrier()


def _np_json(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"cannot store {o!r} in a checkpoint")


def _write_tree(g, d):
    """A nested dict as HDF5: dicts are groups, arrays datasets, scalars attributes
    (lists become groups with zero-padded keys, None an attribute ``<key>:none``)."""
    for k, v in d.items():
        if isinstance(v, dict):
            _write_tree(g.create_group(k), v)
        elif isinstance(v, list):
            sub = g.create_group(k)
            sub.attrs[":list"] = len(v)
            for i, x in enumerate(v):
                _write_tree(sub.create_group(f"{i:03d}"), x)
        elif v is None:
            g.attrs[f"{k}:none"] = True
        elif isinstance(v, np.ndarray):
            g.create_dataset(k, data=v)
        else:
            g.attrs[k] = v


def _read_tree(g):
    if ":list" in g.attrs:
        return [_read_tree(g[f"{i:03d}"]) for i in range(int(g.attrs[":list"]))]
    out = {}
    for k, v in g.attrs.items():
        if k.endswith(":none"):
            out[k[:-5]] = None
        else:
            out[k] = v.item() if isinstance(v, np.generic) else v
    for k in g.keys():
        x = g[k]
        out[k] = _read_tree(x) if hasattr(x, "keys") else x[()]
    return out


def _write_state(f, atoms, calc, dyn, data, state, info, cons):
    f["parameters/ase_lsm"].attrs["kind"] = "checkpoint"
    g = f.create_group(GROUP)
    g.attrs["calc_params"] = _calc_params(calc)
    g.attrs["state_format"] = STATE_FORMAT
    g.attrs["dyn_nsteps"] = int(dyn.nsteps) if dyn is not None else -1
    g.attrs["timestep"] = float(dyn.dt) if dyn is not None else np.nan
    g.attrs["dynamics"] = (f"{type(dyn).__module__}.{type(dyn).__qualname__}"
                           if dyn is not None else "")
    a = g.create_group("atoms")
    a.attrs["cell"] = np.asarray(atoms.cell[:], dtype=float)
    a.attrs["pbc"] = np.asarray(atoms.pbc, dtype=bool)
    a.attrs["info"] = info
    if cons is not None:
        a.attrs["constraints"] = cons
    a.create_dataset(ID, data=data["id"])
    for k, v in data.items():
        if k.startswith("a:"):
            a.create_dataset(k[2:], data=v)
    _write_tree(g.create_group("calc"), state)
    f.flush()


@dataclass
class Restart:
    """What :func:`read_checkpoint` returns.

    Attributes
    ----------
    atoms : ase.Atoms
        With a fresh ``LatticeSolid`` whose state (bonds, step count, released energy,
        pair list, forces) is that of the checkpointed run.
    dyn_nsteps : int
        ``dyn.nsteps`` at the checkpoint (-1 if no dynamics was given).
    timestep : float
        ``dyn.dt`` at the checkpoint (NaN if no dynamics was given).
    dynamics_name : str
    """
    atoms: Atoms
    dyn_nsteps: int
    timestep: float
    dynamics_name: str

    def dynamics(self, timestep=None, **kwargs):
        """A new dynamics of the checkpointed class, continuing its step count."""
        cls = _dynamics_class(self.dynamics_name or "ase_lsm.md.verlet.LSMVerlet")
        if cls is None:
            raise ValueError(f"the checkpoint was written by {self.dynamics_name}; "
                             "create that dynamics yourself and set dyn.nsteps = "
                             "restart.dyn_nsteps")
        dt = self.timestep if timestep is None else timestep
        if not np.isfinite(dt):
            raise ValueError("the checkpoint holds no time step (written without "
                             "dyn=): pass timestep=")
        dyn = cls(self.atoms, timestep=dt, **kwargs)
        dyn.nsteps = max(self.dyn_nsteps, 0)
        return dyn


def read_checkpoint(path, comm=None, balance="work"):
    """Rebuild the Atoms and a calculator in the checkpointed state.

    Parameters
    ----------
    path : str or os.PathLike
    comm : mpi4py communicator, optional
        Restart under MPI (any number of ranks, whatever the rank count that wrote
        the file): every rank reads the file, the system is distributed with
        :func:`ase_lsm.parallel.distribute` and each rank keeps the bonds of its
        particles. Collective.
    balance : "work" (default), "count", "time" or None
        Under MPI: ``distribute``'s load balancing for the resumed run (the
        trajectory is the same in every mode).

    Raises
    ------
    FileNotFoundError; LSMFileError naming the file and what is wrong (not HDF5,
    truncated, not an ase_lsm checkpoint, missing or inconsistent data).
    """
    path = os.fspath(path)
    if comm is not None:
        from .. import parallel  # noqa: F401  (installs the MPI abort hook first)
    f = open_h5md(path)
    try:
        return _read_state(f, path, comm, balance)
    except KeyError as err:
        raise LSMFileError(path, f"incomplete checkpoint: missing {err}") from None
    finally:
        f.close()


def _dynamics_class(name):
    """The dynamics class stored as ``module.qualname`` (imported by name: io does
    not depend on md), or None if it cannot be found."""
    mod, _, cls = name.rpartition(".")
    try:
        return getattr(importlib.import_module(mod), cls)
    except (ImportError, AttributeError, ValueError):
        return None


def _read_state(f, path, comm=None, balance="work"):
    if f["parameters/ase_lsm"].attrs.get("kind") != "checkpoint" or GROUP not in f:
        raise LSMFileError(path, "an ase_lsm trajectory, not a checkpoint (no "
                           f"/{GROUP}); write one with write_checkpoint")
    g = f[GROUP]
    if "calc" not in g or g.attrs.get("state_format") not in READABLE_STATE_FORMATS:
        raise LSMFileError(path, "a checkpoint of another format (state format "
                           f"{g.attrs.get('state_format', 1)}); this version reads "
                           f"formats {READABLE_STATE_FORMATS}: restart the run from its "
                           "input, or continue it with the version that wrote it")
    a = g["atoms"]
    ids = a[ID][()]
    n = len(ids)
    arrays = {k: a[k][()] for k in a.keys() if k != ID}
    for k, v in arrays.items():
        if len(v) != n:
            raise LSMFileError(path, f"atoms/{k} has {len(v)} rows for {n} particles")
    for k in ("positions", "numbers"):
        if k not in arrays:
            raise LSMFileError(path, f"incomplete checkpoint: no atoms/{k}")
    atoms = Atoms(numbers=arrays.pop("numbers"), positions=arrays.pop("positions"),
                  cell=a.attrs["cell"], pbc=a.attrs["pbc"])
    for k, v in arrays.items():
        atoms.set_array(k, v)
    atoms.set_array(ID, ids)
    atoms.info.update(json.loads(a.attrs["info"]))
    if "constraints" in a.attrs:
        from ase.constraints import dict2constraint
        atoms.set_constraint([dict2constraint(d)
                              for d in json.loads(a.attrs["constraints"])])
    try:
        prm = json.loads(g.attrs["calc_params"])
        effects = [Effect.fromdict(d) for d in prm["effects"]]
    except (ValueError, TypeError) as err:
        raise LSMFileError(path, f"unreadable calculator parameters ({err})") from None
    calc = LatticeSolid(effects, bond_tol=prm["bond_tol"], skin=prm["skin"],
                        overlap_warning=prm["overlap_warning"])
    state = _read_tree(g["calc"])
    _check_state(path, state, ids)
    if comm is not None:
        from ..parallel import distribute
        atoms = distribute(atoms, comm, balance=balance)
        atoms.calc = calc          # becomes a ParallelLatticeSolid
        calc = atoms.calc
    else:
        atoms.calc = calc
    try:
        calc.load_state_dict(state, atoms)
    except ValueError as err:
        raise LSMFileError(path, f"incomplete checkpoint, or one whose state does "
                           f"not fit its particles: {err}") from None
    return Restart(atoms, int(g.attrs["dyn_nsteps"]), float(g.attrs["timestep"]),
                   str(g.attrs["dynamics"]))


def _check_state(path, state, ids):
    """Every keyed row of the stored state refers to a stored particle."""
    part = state.get("particle", {})
    if "id" in part and not np.array_equal(np.sort(part["id"]), np.sort(ids)):
        raise LSMFileError(path, "calc/particle ids do not match atoms/lsm_id")
    for e in state.get("effects", []):
        for kind, cols in keyed.KEYS.items():
            blk = e.get(kind)
            if not blk:
                continue
            sizes = {len(v) for v in blk.values()}
            if len(sizes) != 1:
                raise LSMFileError(path, f"{e.get('name')} {kind} columns of different "
                                   f"lengths {sorted(sizes)}")
            for c in cols:
                if c not in blk:
                    raise LSMFileError(path, f"{e.get('name')} {kind} rows lack "
                                       f"their key {c!r}")
                missing = np.setdiff1d(blk[c], ids)
                if len(missing):
                    raise LSMFileError(path, f"{e.get('name')} {kind} rows refer to "
                                       f"particle ids {missing[:5].tolist()} that are "
                                       "not in atoms/")


class Checkpointer:
    """Observer writing a checkpoint every ``interval`` steps, atomically.

    >>> dyn.attach(Checkpointer("run.ckpt.h5", atoms, dyn), interval=10000)

    The first write refuses an existing file unless ``overwrite=True``; later writes
    replace the checkpoint this object wrote (temporary file + ``os.replace``).
    """

    #: it changes nothing (it reads): after it the next step compares no arrays
    #: (``ase_lsm.md.verlet.declared_changes``)
    changes = ()

    def __init__(self, path, atoms, dyn=None, overwrite=False, comm=None):
        comm = comm_of(atoms, comm, "Checkpointer")
        check_new_path_on_root(path, overwrite, comm)
        self.path, self.atoms, self.dyn, self.comm = path, atoms, dyn, comm
        self.nwritten = 0

    def __call__(self):
        write_checkpoint(self.path, self.atoms, self.dyn, overwrite=True,
                         comm=self.comm)
        self.nwritten += 1
