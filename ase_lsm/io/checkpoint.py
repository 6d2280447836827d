"""Checkpoint and restart: continue a run bit for bit from a file.

A checkpoint is an H5MD file (one frame, float64; ``universe()`` and MDAnalysis open it
like a trajectory) plus ``/ase_lsm/checkpoint`` with everything a fresh process needs
to continue exactly where the run stopped:

``atoms/<name>``  every ``atoms.arrays`` entry (positions, momenta, masses, numbers,
                  radius, user arrays), rows in global-id order; attrs cell, pbc, info
``bonds/<col>``   the whole bond table (state.bonds.COLUMNS: id_i, id_j, r0, k,
                  r_break, intact, break_step, r_now, r_prev, e_released)
``pairs/``        the Verlet pair list in its order (ids), positions at its build:
                  contact forces are summed in list order, so a rebuilt list would
                  change the last bits
``contacts/``     friction history of touching pairs by id pair (lo < hi): ft, d0 in
                  the lo -> hi orientation, slip
``walls/<label>`` origin, velocity, work, force, energy, evaluated_at (the wall
                  position at the last evaluation); hold_id, hold_x0 of a BondedWall
``forces``        the forces the integrator holds (of the last evaluation: an
                  observer may have moved a wall since), id order
attrs             calc_params (JSON: effects, bond_tol, skin, overlap_warning),
                  nsteps, energy_released, nevaluations, pending, e_damp,
                  e_dissipated,
                  dyn_nsteps, timestep, dynamics (class name)

Writing goes to a temporary file that replaces ``path`` only when complete
(``os.replace``), so a crash leaves the previous checkpoint intact; an existing file
is never replaced unless ``overwrite=True`` (or by the :class:`Checkpointer` that
created it). Under MPI, rows are gathered to rank 0 in global-id order, so a
checkpoint can be read at any rank count; the pair list is then not stored (it is
per rank), and the first step after such a restart rebuilds it: equal to rounding,
not bit for bit.
"""
import json
import os
from dataclasses import dataclass

import numpy as np
from ase import Atoms

from ..calculator import LatticeSolid
from ..effects.base import Effect
from ..lattice.particles import ID
from ..kernels.bond_loop import bond_lengths
from ..state import BondTable, geometry_of
from ._calc import (contact_rows, current_pair_ids, install_contacts, reevaluate,
                    restore_after, restore_walls_before, wall_state)
from ._calc import (ensure_evaluated, install_pairs, is_pending, pair_list_by_id,
                    set_pending)
from ._files import LSMFileError, atomic_path, check_new_path_on_root
from ._gather import BOND_COLUMNS, _serial, gather_bonds, gather_by_id, is_root, \
    n_owned
from .h5md import H5MDWriter, open_h5md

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
        Collective: every rank calls; rank 0 writes.

    Raises
    ------
    FileExistsError, TypeError (non-JSON ``atoms.info``), ValueError (constraints
    on a system whose rows are not in global-id order).
    """
    root = is_root(comm)
    path = check_new_path_on_root(path, overwrite, comm)
    calc = ensure_evaluated(atoms)
    n = n_owned(atoms)
    ids = np.asarray(atoms.arrays[ID], dtype=np.int64)
    fields = {"id": ids[:n], "forces": np.array(calc._f[:n], dtype=float)}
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
    bonds = gather_bonds(calc.bonds, comm) if calc.bonds is not None else None
    pairs = pair_list_by_id(calc, ids) if _serial(comm) else None
    contacts = contact_rows(calc, comm)
    walls = wall_state(calc, comm)
    rotation = _rotation_state(calc, ids, comm)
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
            _write_state(w._f, atoms, calc, dyn, data, bonds, pairs, info, cons,
                         contacts, walls, rotation)
        finally:
            w.close()
    _written(comm)
    return path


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


def _rotation_state(calc, ids, comm):
    """RotationalBond body frames and loads (bond rows in (id_i, id_j) order) and the
    orientations the rotational laws measure increments from (id order); serial."""
    t = calc.bonds
    has_frames = t is not None and hasattr(t, "frame")
    q_ref = getattr(calc, "_q_ref", None)
    if not has_frames and q_ref is None:
        return None
    if not _serial(comm):
        raise NotImplementedError("checkpoints of rotational scenes are serial only "
                                  "(the per-rank frames and reference orientations "
                                  "are not gathered yet)")
    out = {}
    if has_frames:
        order = np.lexsort((t.id_j, t.id_i))
        for k in ("frame", "load", "e_now", "e_prev"):
            out["bond_" + k] = np.asarray(getattr(t, k))[order]
    by_id = np.argsort(ids)
    for k in ("_q_ref", "_q_eval"):
        v = getattr(calc, k, None)
        if v is not None:
            out[k.lstrip("_")] = np.asarray(v)[by_id]
    return out


def _write_state(f, atoms, calc, dyn, data, bonds, pairs, info, cons, contacts=None,
                 walls=None, rotation=None):
    f["parameters/ase_lsm"].attrs["kind"] = "checkpoint"
    g = f.create_group(GROUP)
    g.attrs["calc_params"] = _calc_params(calc)
    g.attrs["nsteps"] = int(calc.nsteps)
    g.attrs["energy_released"] = float(calc.energy_released)
    g.attrs["nevaluations"] = int(calc.nevaluations)
    g.attrs["pending"] = is_pending(calc)
    g.attrs["dyn_nsteps"] = int(dyn.nsteps) if dyn is not None else -1
    g.attrs["timestep"] = float(dyn.dt) if dyn is not None else np.nan
    g.attrs["dynamics"] = type(dyn).__name__ if dyn is not None else ""
    a = g.create_group("atoms")
    a.attrs["cell"] = np.asarray(atoms.cell[:], dtype=float)
    a.attrs["pbc"] = np.asarray(atoms.pbc, dtype=bool)
    a.attrs["info"] = info
    if cons is not None:
        a.attrs["constraints"] = cons
    a.create_dataset(ID, data=data["id"])
    g.create_dataset("forces", data=data["forces"])
    for k, v in data.items():
        if k.startswith("a:"):
            a.create_dataset(k[2:], data=v)
    if bonds is not None:
        b = g.create_group("bonds")
        for k in BOND_COLUMNS:
            b.create_dataset(k, data=bonds[k])
    if pairs is not None:
        p = g.create_group("pairs")
        p.attrs["nbuilds"] = int(pairs["nbuilds"])
        for k in ("pair_i", "pair_j", "x_build"):
            p.create_dataset(k, data=pairs[k])
    if rotation is not None:
        r = g.create_group("rotation")
        for k, v in rotation.items():
            r.create_dataset(k, data=v)
    if contacts is not None:
        c = g.create_group("contacts")
        for k, v in contacts.items():
            c.create_dataset(k, data=v)
    if walls is not None:
        g.attrs["e_damp"] = walls["e_damp"]
        g.attrs["e_dissipated"] = walls["e_dissipated"]
        wg = g.create_group("walls")
        for label, st in walls["walls"].items():
            x = wg.create_group(label)
            x.create_dataset("origin", data=st["origin"])
            x.create_dataset("velocity", data=st["velocity"])
            x.attrs["work"] = st["work"]
            x.attrs["energy"] = st["energy"]
            x.create_dataset("force", data=st["force"])
            x.create_dataset("evaluated_at", data=st["evaluated_at"])
            h = walls["hold"].get(label)
            if h is not None:
                x.create_dataset("hold_id", data=h["id"])
                x.create_dataset("hold_x0", data=h["x0"])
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
        from ase.md.verlet import VelocityVerlet
        from ..md import LSMVerlet, RotationalVerlet
        classes = {"LSMVerlet": LSMVerlet, "VelocityVerlet": VelocityVerlet,
                   "RotationalVerlet": RotationalVerlet}
        cls = classes.get(self.dynamics_name or "LSMVerlet")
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


def read_checkpoint(path, comm=None):
    """Rebuild the Atoms and a calculator in the checkpointed state.

    Parameters
    ----------
    path : str or os.PathLike
    comm : mpi4py communicator, optional
        Restart under MPI (any number of ranks, whatever the rank count that wrote
        the file): every rank reads the file, the system is distributed with
        :func:`ase_lsm.parallel.distribute` and each rank keeps the bonds of its
        particles. Collective.

    Raises
    ------
    FileNotFoundError; LSMFileError naming the file and what is wrong (not HDF5,
    truncated, not an ase_lsm checkpoint, missing or inconsistent data).
    """
    path = os.fspath(path)
    f = open_h5md(path)
    try:
        return _read_state(f, path, comm)
    except KeyError as err:
        raise LSMFileError(path, f"incomplete checkpoint: missing {err}") from None
    finally:
        f.close()


def _longest_unbreakable(t, ids, x, atoms):
    """Length of the longest intact bond with r_break = inf (0 if none)."""
    sel = t.intact & ~np.isfinite(t.r_break)
    if not sel.any():
        return 0.0
    box, per = geometry_of(atoms)
    ln = np.empty(int(sel.sum()))
    bond_lengths(x, np.searchsorted(ids, t.id_i[sel]), np.searchsorted(ids, t.id_j[sel]),
                 box, per, ln)
    return float(ln.max())


def _read_state(f, path, comm=None):
    if f["parameters/ase_lsm"].attrs.get("kind") != "checkpoint" or GROUP not in f:
        raise LSMFileError(path, "an ase_lsm trajectory, not a checkpoint (no "
                           f"/{GROUP}); write one with write_checkpoint")
    g = f[GROUP]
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
    x_file = atoms.positions.copy()       # every particle, rows in file (id) order
    if comm is not None:
        from ..parallel import distribute
        atoms = distribute(atoms, comm)
        atoms.calc = calc          # becomes a ParallelLatticeSolid
        calc = atoms.calc
    if "bonds" in g:
        b = {k: g["bonds"][k][()] for k in BOND_COLUMNS}
        nb = {len(v) for v in b.values()}
        if len(nb) != 1:
            raise LSMFileError(path, "bond columns of different lengths "
                               f"{sorted(nb)}")
        t = BondTable.from_columns(b)
        missing = np.setdiff1d(np.concatenate([t.id_i, t.id_j]), ids)
        if len(missing):
            raise LSMFileError(path, f"bonds refer to particle ids "
                               f"{missing[:5].tolist()} that are not in atoms/")
        if comm is not None:     # a rank holds every bond with an end it owns
            # the first ghost halo must reach the longest intact unbreakable bond
            # (the parallel calculator measures it at each rebuild, from the previous
            # one; a restored table has none): measured here from the file
            calc._inf_len = _longest_unbreakable(t, ids, x_file, atoms)
            mine = atoms.arrays[ID]
            keep = np.isin(t.id_i, mine) | np.isin(t.id_j, mine)
            t = _subset(t, keep)
        calc.bonds = t
    if "rotation" in g:      # serial only (see _rotation_state); table and atoms are
        r = g["rotation"]    # both in id order here
        if "bond_frame" in r and calc.bonds is not None:
            for k in ("frame", "load", "e_now", "e_prev"):
                setattr(calc.bonds, k, r["bond_" + k][()])
        for k in ("q_ref", "q_eval"):
            if k in r:
                setattr(calc, "_" + k, r[k][()])
    calc.nsteps = int(g.attrs["nsteps"])
    calc.energy_released = float(g.attrs["energy_released"])
    walls = _read_walls(g, path, calc)
    contacts = ({k: g["contacts"][k][()] for k in ("lo", "hi", "ft", "d0", "slip")}
                if "contacts" in g else None)
    restore_walls_before(calc, walls, atoms.arrays[ID] if comm is not None else None)
    if comm is None:
        atoms.calc = calc
    atoms.get_forces()      # builds the neighbour list (a fresh calc never commits)
    has_contacts = contacts is not None and calc.contacts is not None
    if "pairs" in g and calc.nlist is not None and comm is None:
        p = g["pairs"]
        install_pairs(atoms, {"pair_i": p["pair_i"][()], "pair_j": p["pair_j"][()],
                              "x_build": p["x_build"][()],
                              "nbuilds": p.attrs["nbuilds"]},
                      contacts=contacts if has_contacts else None)
    elif has_contacts:       # no saved list (MPI): attach history by id pair
        install_contacts(calc, contacts, current_pair_ids(atoms))
        reevaluate(atoms)
    set_pending(calc, bool(g.attrs["pending"]))
    forces = g["forces"][()]
    if len(forces) != n:
        raise LSMFileError(path, f"forces has {len(forces)} rows for {n} particles")
    local = np.searchsorted(ids, atoms.arrays[ID])      # ids are sorted in the file
    restore_after(calc, walls, forces[local])
    calc.nevaluations = int(g.attrs["nevaluations"])
    return Restart(atoms, int(g.attrs["dyn_nsteps"]), float(g.attrs["timestep"]),
                   str(g.attrs["dynamics"]))


def _read_walls(g, path, calc):
    """Wall states, held particles and dissipated energies stored in ``g``."""
    out = {"walls": {}, "hold": {}, "e_damp": float(g.attrs.get("e_damp", 0.0)),
           "e_dissipated": float(g.attrs.get("e_dissipated", 0.0))}
    labels = set(getattr(calc, "walls", {}))
    stored = set(g["walls"].keys()) if "walls" in g else set()
    if labels != stored:
        raise LSMFileError(path, f"walls {sorted(stored)} stored for a scene with walls "
                           f"{sorted(labels)}")
    for label in stored:
        x = g["walls"][label]
        out["walls"][label] = {"origin": x["origin"][()],
                               "velocity": x["velocity"][()],
                               "work": float(x.attrs["work"]),
                               "force": x["force"][()],
                               "energy": float(x.attrs["energy"]),
                               "evaluated_at": x["evaluated_at"][()]}
        if "hold_id" in x:
            out["hold"][label] = {"id": x["hold_id"][()], "x0": x["hold_x0"][()]}
    return out


def _subset(t, keep):
    return BondTable.from_columns({c: v[keep] for c, v in t.as_dict().items()})


class Checkpointer:
    """Observer writing a checkpoint every ``interval`` steps, atomically.

    >>> dyn.attach(Checkpointer("run.ckpt.h5", atoms, dyn), interval=10000)

    The first write refuses an existing file unless ``overwrite=True``; later writes
    replace the checkpoint this object wrote (temporary file + ``os.replace``).
    """

    def __init__(self, path, atoms, dyn=None, overwrite=False, comm=None):
        check_new_path_on_root(path, overwrite, comm)
        self.path, self.atoms, self.dyn, self.comm = path, atoms, dyn, comm
        self.nwritten = 0

    def __call__(self):
        write_checkpoint(self.path, self.atoms, self.dyn, overwrite=True,
                         comm=self.comm)
        self.nwritten += 1
