"""H5MD trajectories (h5py): float64 on disk, opened by stock MDAnalysis as they are.

Layout (H5MD 1.1, https://nongnu.org/h5md/; particle rows in global-id order)::

    /h5md                         version, author, creator (ase_lsm)
    /particles/trajectory/        (the group name MDAnalysis's reader looks for)
        box/                      attrs dimension=3, boundary (periodic|none) x 3
            edges/{step,time,value}     (F, 3) orthorhombic or (F, 3, 3) [length]
        position/{step,time,value}      (F, N, 3) float64 [length]
        velocity/{step,time,value}      (F, N, 3) float64 [length / time]
        force/{step,time,value}         (F, N, 3) float64 [force]      (forces=True)
        radius/{step,time,value}        (F, N) float64 [length]
        orientation/{step,time,value}   (F, N, 4) unit quaternion (w, x, y, z),
                                        body -> world            (rotational particles)
        angular_velocity/{...}          (F, N, 3) world frame [1 / time]   (idem)
        torque/{step,time,value}        (F, N, 3) [force length]   (rotational scene)
        id                              (N,) int64, lsm_id of each row
        mass                            (N,) float64 [mass]
        species                         (N,) atomic numbers (ASE labels)
    /observables/
        dt/{step,time,value}            (F,) time between frames (MDAnalysis reads it
                                        as u.trajectory.dt)
        kinetic_energy, potential_energy, energy_released   {step,time,value} (F,)
        lsm/energies/{step,time,value}  (F, N) per-particle potential energy
        lsm/stresses/{step,time,value}  (F, N, 6) per-particle virial stress
                                        (xx yy zz yz xz xy; with stresses=True)
        lsm/bond_intact/{step,time,value} (F, B) bool, rows of /connectivity/bonds
        lsm/bond_load/{step,time,value} (F, B, 4) RotationalBond (Fn, Fs, Mt, Mb)
        lsm/calc_step/{step,time,value} (F,) calc.nsteps at the frame
        wall_<label>/{origin,force,work}/{step,time,value}  (F, 3), (F, 3), (F,)
    /connectivity/bonds             (B, 2) int64 global ids (id_i < id_j), sorted
    /parameters/ase_lsm/            attrs format, format_version, kind, dim, pbc,
                                    n_frames (frames complete), effects (JSON),
                                    units (JSON: the model's units, see io.fields)
        bonds/{r0,k,r_break,break_step} (B,); break_step as of the last frame
        bonds/break_mode              (B,) int8 RotationalBond: 0 tension, 1 shear,
                                      2 torsion, 3 bending, -1 intact (last frame)
    /ase_lsm/break_events/{step,id_i,id_j,position,length,energy}  (E,) (events=)

Every value dataset (and every ``time``) has a ``unit`` attribute: the labels of
:data:`ase_lsm.io.fields.UNITS`, MDAnalysis's own base units, so that
``MDAnalysis.Universe("run.h5md")`` opens the file with no argument, converts
nothing and shows the run's numbers (the model has no physical units; see
:mod:`ase_lsm.io.fields`). MDAnalysis reads position, velocity, force, box, time
and step, ``dt`` and every observable into ``ts.data``
(``ts.data["lsm/bond_intact"]``); :func:`ase_lsm.analysis.universe` adds ids,
masses, radii and bonds. The ``step`` of a frame is ``dyn.nsteps`` if the writer
was given ``dyn``, else ``calc.nsteps``; ``time`` is ``dyn.get_time()`` or the step.

Files written before this layout (``/particles/all``, no units) are still read by
:func:`open_h5md`, :func:`~ase_lsm.io.read_frames` and
:func:`ase_lsm.analysis.universe`; stock MDAnalysis needs the new layout.
"""
import json
import os
import warnings

import numpy as np

from ._files import LSMFileError, check_new_path_on_root
from ._gather import (_serial, comm_of, gather_by_id, gather_bonds, gather_sum,
                      is_root, n_owned, particle_fields)
from ._calc import ensure_evaluated, peek_energies, peek_forces
from .fields import UNITS, break_modes, rotational_bond, torques_of

FORMAT = "ase_lsm-h5md"
#: 2: /particles/trajectory, unit attributes, observables/dt, rotation, walls
FORMAT_VERSION = 2
#: the particles group MDAnalysis's H5MDReader needs (``parse_n_atoms``)
PARTICLES = "trajectory"


def particles_group(f):
    """The particles group of an H5MD file: ``trajectory`` (this format), else the
    first one (``all`` in files of format version 1, other writers)."""
    p = f["particles"]
    return p[PARTICLES] if PARTICLES in p else p[list(p)[0]]


def _h5py():
    try:
        import h5py
    except ImportError:   # pragma: no cover - h5py is a dependency
        raise ImportError("H5MD files need h5py: pip install h5py") from None
    return h5py


def effects_json(calc):
    return json.dumps([e.todict() for e in calc.scene.effects])


class _Series:
    """One H5MD time series (step, time, value), appended frame by frame."""

    def __init__(self, group, name, shape=None, dtype=None, unit=None):
        if shape is None:            # an existing series (append mode)
            g = group[name]
            self.step, self.time, self.value = g["step"], g["time"], g["value"]
            return
        g = group.create_group(name)
        self.step = g.create_dataset("step", (0,), maxshape=(None,), dtype="i8",
                                     chunks=(1024,))
        self.time = g.create_dataset("time", (0,), maxshape=(None,), dtype="f8",
                                     chunks=(1024,))
        self.time.attrs["unit"] = UNITS["time"]
        chunks = (1,) + tuple(shape) if shape else (1024,)
        self.value = g.create_dataset("value", (0,) + tuple(shape),
                                      maxshape=(None,) + tuple(shape), dtype=dtype,
                                      chunks=chunks)
        if unit is not None:
            self.value.attrs["unit"] = UNITS[unit]

    def append(self, step, time, value):
        n = self.step.shape[0]
        for d in (self.step, self.time, self.value):
            d.resize(n + 1, axis=0)
        self.value[n] = value
        self.time[n] = time
        self.step[n] = step

    def truncate(self, n):
        for d in (self.step, self.time, self.value):
            d.resize(n, axis=0)


SUFFIXES = (".h5md",)


def wall_group(label):
    """Observables group of a wall: ``wall_<label>`` ('/' would nest groups, which
    MDAnalysis's observable reader cannot read, so it becomes '_')."""
    return "wall_" + str(label).replace("/", "_")


def _check_suffix(path):
    """MDAnalysis (and other tools) recognise H5MD by the ``.h5md`` extension: warn
    for another one; temporary files (``.name``, the checkpoints') are exempt."""
    p = os.fspath(path)
    if not p.lower().endswith(SUFFIXES) and not os.path.basename(p).startswith("."):
        warnings.warn(f"{p}: MDAnalysis recognises H5MD files by the .h5md "
                      "extension; with another name it needs format='H5MD' (name "
                      "the file *.h5md)", UserWarning, stacklevel=3)


def box_of(atoms):
    """(edges, orthorhombic) for the H5MD box: the diagonal, or the full cell."""
    cell = np.asarray(atoms.cell[:], dtype=float)
    if np.all(cell == np.diag(np.diag(cell))):
        return np.diag(cell).copy(), True
    return cell, False


class H5MDWriter:
    """Write frames of a lattice solid run to an H5MD file; an ASE observer.

    >>> writer = H5MDWriter("run.h5md", atoms, dyn=dyn)
    >>> dyn.attach(writer, interval=100)
    >>> dyn.run(10000); writer.close()

    Parameters
    ----------
    path : str or os.PathLike
        Output file. Refused if it exists unless ``overwrite=True``.
    atoms : ase.Atoms with an ase_lsm.LatticeSolid calculator
    dyn : ase.md.MolecularDynamics, optional
        Gives each frame's step (``dyn.nsteps``) and time (``dyn.get_time()``).
    overwrite : bool
    comm : mpi4py communicator, optional
        Default: the communicator of ``atoms`` (``ParallelAtoms.comm`` after
        ``distribute``), so the same script runs serially and under ``mpiexec``.
        Every rank calls the writer; rank 0 alone opens and writes the file, rows
        gathered in global-id order.
    stresses : bool
        Store per-particle virial stresses (``atoms.get_stresses()``: they sum to
        the global stress; one extra unrolled evaluation per frame).
    energies : bool
        Store per-particle potential energies (one extra evaluation per frame, no
        effect on the run) and the total potential energy.
    forces : bool
        Store forces (already computed, free).
    rotation : bool
        Store orientations and angular velocities of rotational particles, and the
        torques of a rotational scene (free).
    bond_loads : bool
        RotationalBond scenes: store the loads (Fn, Fs, Mt, Mb) of every bond per
        frame (32 bytes per bond and frame) and the break mode of each broken bond.
    walls : bool
        Store each wall's origin, force and work per frame (``wall_<label>``).
    events : ase_lsm.io.BreakEventLog, optional
        Its break events are appended to ``/ase_lsm/break_events`` at every frame.
    append : bool
        Continue an existing trajectory after a restart: frames after the current
        step (``dyn.nsteps``, else ``calc.nsteps``) and events from the current
        ``calc.nsteps`` on are dropped first (written after the checkpoint by the
        run that stopped; the restarted run writes them again). ``energies`` and
        ``forces`` follow the file. A missing file is created.

    Notes
    -----
    The file is flushed after every frame and ``n_frames`` is updated last, so readers
    can tell a complete frame from one cut by a crash. Call :meth:`close` (or use the
    writer as a context manager) at the end; HDF5 locks a file open for writing.
    """

    #: it changes nothing (it reads): after it the next step compares no arrays
    #: (``ase_lsm.md.verlet.declared_changes``)
    changes = ()

    def __init__(self, path, atoms, dyn=None, overwrite=False, comm=None,
                 energies=True, forces=True, events=None, append=False,
                 rotation=True, bond_loads=True, walls=True, stresses=False):
        comm = comm_of(atoms, comm, "H5MDWriter")
        if path is not None and is_root(comm):
            _check_suffix(path)
        exists = os.path.exists(path) if is_root(comm) else None
        if not _serial(comm):
            exists = comm.bcast(exists, root=0)
        if append and exists:
            self.path = os.fspath(path) if is_root(comm) else None
        else:
            append = False
            self.path = check_new_path_on_root(path, overwrite, comm)
        self.append = append
        self.atoms = atoms
        self.dyn = dyn
        self.comm = comm
        self.energies = bool(energies)
        self.stresses = bool(stresses)
        self.forces = bool(forces)
        self.rotation = bool(rotation)
        self.bond_loads = bool(bond_loads)
        self.walls = bool(walls)
        self.events = events
        self.nframes = 0
        self._f = None
        if is_root(comm) and append:
            open_h5md(self.path).close()      # validates: complete ase_lsm frames
            self._f = _h5py().File(self.path, "a")
            self._reopen()
            calc = ensure_evaluated(atoms)
            self._drop_after(dyn.nsteps if dyn is not None else calc.nsteps,
                             calc.nsteps)
        elif is_root(comm):
            self._f = _h5py().File(self.path, "w")

    def _reopen(self):
        """Append mode: attach to the series of an existing trajectory."""
        f = self._f
        prm = f["parameters/ase_lsm"]
        if prm.attrs.get("kind") != "trajectory":
            raise LSMFileError(self.path, "append=True needs a trajectory, not a "
                               f"{prm.attrs.get('kind')}")
        if int(prm.attrs.get("format_version", 1)) != FORMAT_VERSION:
            raise LSMFileError(self.path, "append=True: written in ase_lsm H5MD format "
                               f"version {prm.attrs.get('format_version', 1)}, this "
                               f"writer writes version {FORMAT_VERSION}; continue in a "
                               "new file")
        part = particles_group(f)
        obs = f["observables"]
        self.N = part["position/value"].shape[1]
        self._ortho = part["box/edges/value"].ndim == 2
        self.forces = "force" in part
        self.energies = "lsm/energies" in obs
        self.stresses = "lsm/stresses" in obs
        self.rotation = "orientation" in part
        self._torque = "torque" in part
        self.bond_loads = "lsm/bond_load" in obs
        self._walls = [lab for lab in getattr(ensure_evaluated(self.atoms), "walls", {})
                       if wall_group(lab) in obs]
        self.s = {"edges": _Series(part["box"], "edges")}
        names = ["position", "velocity", "radius"]
        names += ["force"] if self.forces else []
        names += ["orientation", "angular_velocity"] if self.rotation else []
        names += ["torque"] if self._torque else []
        for k in names:
            self.s[k] = _Series(part, k)
        self.s["dt"] = _Series(obs, "dt")
        if self.bond_loads:
            self.s["bond_load"] = _Series(obs, "lsm/bond_load")
        for lab in self._walls:
            for q in ("origin", "force", "work"):
                self.s[f"wall:{lab}:{q}"] = _Series(obs[wall_group(lab)], q)
        for k, name in (("kinetic_energy", "kinetic_energy"),
                        ("energy_released", "energy_released"),
                        ("calc_step", "lsm/calc_step")):
            self.s[k] = _Series(obs, name)
        if self.energies:
            self.s["potential_energy"] = _Series(obs, "potential_energy")
            self.s["energies"] = _Series(obs, "lsm/energies")
        if self.stresses:
            self.s["stresses"] = _Series(obs, "lsm/stresses")
        bonds = f["connectivity/bonds"][()]
        self.B = len(bonds)
        self._bond_key = (bonds[:, 0].copy(), bonds[:, 1].copy())
        if self.B:
            self.s["bond_intact"] = _Series(obs, "lsm/bond_intact")
        if self.events is not None:
            if "ase_lsm/break_events" in f:
                g = f["ase_lsm/break_events"]
                self._ev = {k: g[k] for k in g.keys()}
            else:
                self._ev = self._create_events(f)
        self.nframes = int(prm.attrs["n_frames"])

    def _drop_after(self, step, calc_step):
        """Append mode: forget what was written after the restart point (frames after
        ``step``, events after ``calc_step``): the restarted run writes it again."""
        steps = self.s["position"].step[()]
        keep = int(np.searchsorted(steps, step, side="right"))
        if keep < len(steps):
            for ser in self.s.values():
                ser.truncate(keep)
            self.nframes = keep
            self._f["parameters/ase_lsm"].attrs["n_frames"] = keep
        if self.events is not None and len(self._ev["step"]):
            ev_keep = int(np.count_nonzero(self._ev["step"][()] <= calc_step))
            for d in self._ev.values():
                d.resize(ev_keep, axis=0)

    # --------------------------------------------------------------- observer
    def __call__(self):
        self.write()

    def write(self, atoms=None):
        """Append one frame (collective under MPI)."""
        if is_root(self.comm) and self._f is None:
            raise ValueError(f"{self.path}: this H5MDWriter is closed")
        atoms = self.atoms if atoms is None else atoms
        calc = ensure_evaluated(atoms)
        e = peek_energies(atoms) if self.energies else None
        f = peek_forces(atoms) if self.forces else None
        tq = torques_of(atoms) if self.rotation else None
        fields = particle_fields(atoms, True, e, f, self.rotation, tq)
        if self.stresses:
            fields["stress"] = np.asarray(atoms.calc.peek(atoms, ["stresses"])
                                          ["stresses"], dtype=float)
        data = gather_by_id(fields, self.comm)
        rb = rotational_bond(calc)
        loads = self.bond_loads and rb is not None and calc.bonds is not None
        bonds = gather_bonds(calc.bonds, self.comm, ("load",) if loads else ())
        n = n_owned(atoms)
        p = atoms.arrays.get("momenta")
        ekin = 0.0 if p is None else float(
            0.5 * np.sum(p[:n] ** 2 / atoms.get_masses()[:n, None]))
        ekin = gather_sum(ekin, self.comm)
        events = self.events.drain() if self.events is not None else None
        if not is_root(self.comm):
            self.nframes += 1          # the same count on every rank
            return
        step = self.dyn.nsteps if self.dyn is not None else calc.nsteps
        time = self.dyn.get_time() if self.dyn is not None else float(step)
        if self.nframes == 0 and not self.append:
            self._create(atoms, calc, data, bonds)
        self._append(atoms, calc, step, time, data, bonds, ekin, events)

    # ------------------------------------------------------------- structure
    def _create(self, atoms, calc, data, bonds):
        f = self._f
        h = f.create_group("h5md")
        h.attrs["version"] = np.array([1, 1])
        h.create_group("author").attrs["name"] = "ase_lsm user"
        c = h.create_group("creator")
        c.attrs["name"] = "ase_lsm"
        from .. import __version__
        c.attrs["version"] = __version__
        N = len(data["id"])
        self.N = N
        part = f.create_group("particles/" + PARTICLES)
        box = part.create_group("box")
        box.attrs["dimension"] = 3
        box.attrs["boundary"] = np.array(
            [b"periodic" if p else b"none" for p in atoms.pbc])
        edges, self._ortho = box_of(atoms)
        self.s = {"edges": _Series(box, "edges", edges.shape, "f8", "length"),
                  "position": _Series(part, "position", (N, 3), "f8", "length"),
                  "velocity": _Series(part, "velocity", (N, 3), "f8", "velocity"),
                  "radius": _Series(part, "radius", (N,), "f8", "length")}
        if self.forces:
            self.s["force"] = _Series(part, "force", (N, 3), "f8", "force")
        self.rotation = self.rotation and "orientation" in data
        if self.rotation:
            self.s["orientation"] = _Series(part, "orientation", (N, 4), "f8",
                                            "dimensionless")
            self.s["angular_velocity"] = _Series(part, "angular_velocity", (N, 3),
                                                 "f8", "angular_velocity")
        self._torque = "torque" in data
        if self._torque:
            self.s["torque"] = _Series(part, "torque", (N, 3), "f8", "torque")
        part.create_dataset("id", data=data["id"])
        part.create_dataset("mass", data=data["mass"])
        part["mass"].attrs["unit"] = UNITS["mass"]
        part.create_dataset("species", data=data["numbers"])
        obs = f.create_group("observables")
        self.s["dt"] = _Series(obs, "dt", (), "f8", "time")
        self.s["kinetic_energy"] = _Series(obs, "kinetic_energy", (), "f8", "energy")
        self.s["energy_released"] = _Series(obs, "energy_released", (), "f8",
                                            "energy")
        self.s["calc_step"] = _Series(obs, "lsm/calc_step", (), "i8",
                                      "dimensionless")
        if self.energies:
            self.s["potential_energy"] = _Series(obs, "potential_energy", (), "f8",
                                                 "energy")
            self.s["energies"] = _Series(obs, "lsm/energies", (N,), "f8", "energy")
        if self.stresses:
            self.s["stresses"] = _Series(obs, "lsm/stresses", (N, 6), "f8",
                                         "stress")
        self._walls = list(getattr(calc, "walls", {})) if self.walls else []
        for lab in self._walls:
            g = obs.create_group(wall_group(lab))
            self.s[f"wall:{lab}:origin"] = _Series(g, "origin", (3,), "f8", "length")
            self.s[f"wall:{lab}:force"] = _Series(g, "force", (3,), "f8", "force")
            self.s[f"wall:{lab}:work"] = _Series(g, "work", (), "f8", "energy")
        prm = f.create_group("parameters/ase_lsm")
        prm.attrs["format"] = FORMAT
        prm.attrs["format_version"] = FORMAT_VERSION
        prm.attrs["kind"] = "trajectory"
        prm.attrs["dim"] = int(atoms.info.get("lsm_dim", 3))
        prm.attrs["pbc"] = np.asarray(atoms.pbc, dtype=bool)
        prm.attrs["effects"] = effects_json(calc)
        prm.attrs["units"] = json.dumps(UNITS)
        prm.attrs["n_frames"] = 0
        B = len(bonds["id_i"])
        self.B = B
        self._bond_key = (bonds["id_i"].copy(), bonds["id_j"].copy())
        f.create_dataset("connectivity/bonds",
                         data=np.stack([bonds["id_i"], bonds["id_j"]], axis=1)
                         if B else np.zeros((0, 2), np.int64))
        f["connectivity/bonds"].attrs["particles_group"] = part.ref
        f["connectivity/bonds"].attrs["index"] = "id"
        bg = prm.create_group("bonds")
        for k in ("r0", "k", "r_break"):
            bg.create_dataset(k, data=bonds[k])
        # (int64 in the file whatever the table holds: see state.bonds.wide_steps)
        bg.create_dataset("break_step",
                          data=np.asarray(bonds["break_step"], np.int64))
        for k in ("r0", "r_break"):
            bg[k].attrs["unit"] = UNITS["length"]
        bg["k"].attrs["unit"] = "kJ mol-1 Angstrom-2"       # force / length
        if B:
            self.s["bond_intact"] = _Series(obs, "lsm/bond_intact", (B,), "?",
                                            "dimensionless")
        self.bond_loads = self.bond_loads and "load" in bonds
        if self.bond_loads:
            self.s["bond_load"] = _Series(obs, "lsm/bond_load", (B, 4), "f8")
            self.s["bond_load"].value.attrs["columns"] = np.array(
                [b"Fn", b"Fs", b"Mt", b"Mb"])
            self.s["bond_load"].value.attrs["unit"] = np.array(
                [UNITS["force"], UNITS["force"], UNITS["torque"],
                 UNITS["torque"]]).astype("S")
            bm = bg.create_dataset("break_mode", data=np.full(B, -1, np.int8))
            bm.attrs["modes"] = np.array([b"tension", b"shear", b"torsion",
                                          b"bending"])
        if self.events is not None:
            self._ev = self._create_events(f)

    @staticmethod
    def _create_events(f):
        g = f.create_group("ase_lsm/break_events")
        out = {}
        for k, shape, dt in (("step", (), "i8"), ("id_i", (), "i8"),
                             ("id_j", (), "i8"), ("position", (3,), "f8"),
                             ("length", (), "f8"), ("energy", (), "f8")):
            out[k] = g.create_dataset(k, (0,) + shape, maxshape=(None,) + shape,
                                      dtype=dt, chunks=(4096,) + shape)
        return out

    def _append(self, atoms, calc, step, time, data, bonds, ekin, events):
        if len(data["id"]) != self.N:
            raise ValueError(f"{self.path}: frame {self.nframes} has "
                             f"{len(data['id'])} particles, the file has {self.N}; "
                             "H5MD trajectories keep a fixed number of particles")
        edges, ortho = box_of(atoms)
        if ortho != self._ortho and self._ortho:
            raise ValueError(f"{self.path}: the cell became non-orthorhombic at frame "
                             f"{self.nframes}; start a new file")
        if not self._ortho and ortho:
            edges = np.diag(edges)
        s = self.s
        if self.nframes:
            t_prev = float(s["position"].time[self.nframes - 1])
            dt = time - t_prev
            if self.nframes == 1:        # the first frame had no interval yet
                s["dt"].value[0] = dt
        else:
            dt = float(self.dyn.dt) if self.dyn is not None else 1.0
        s["dt"].append(step, time, dt)
        s["edges"].append(step, time, edges)
        s["position"].append(step, time, data["position"])
        s["velocity"].append(step, time, data["velocity"])
        s["radius"].append(step, time, data["radius"])
        if self.forces:
            s["force"].append(step, time, data["force"])
        if self.rotation:
            s["orientation"].append(step, time, data["orientation"])
            s["angular_velocity"].append(step, time, data["omega"])
        if self._torque:
            s["torque"].append(step, time, data["torque"])
        for lab in self._walls:
            w = calc.walls[lab]
            s[f"wall:{lab}:origin"].append(step, time, w.origin)
            s[f"wall:{lab}:force"].append(step, time, w.force)
            s[f"wall:{lab}:work"].append(step, time, float(w.work))
        s["kinetic_energy"].append(step, time, ekin)
        s["energy_released"].append(step, time, float(calc.energy_released))
        s["calc_step"].append(step, time, int(calc.nsteps))
        if self.energies:
            s["potential_energy"].append(step, time, float(np.sum(data["energy"])))
            s["energies"].append(step, time, data["energy"])
        if self.stresses:
            s["stresses"].append(step, time, data["stress"])
        if self.B:
            if not (np.array_equal(bonds["id_i"], self._bond_key[0])
                    and np.array_equal(bonds["id_j"], self._bond_key[1])):
                raise ValueError(f"{self.path}: the bond table changed its rows after "
                                 "the first frame; start a new file")
            s["bond_intact"].append(step, time, bonds["intact"])
            self._f["parameters/ase_lsm/bonds/break_step"][:] = bonds["break_step"]
            if self.bond_loads:
                s["bond_load"].append(step, time, bonds["load"])
                self._f["parameters/ase_lsm/bonds/break_mode"][:] = break_modes(
                    bonds["load"], rotational_bond(calc).inv_strengths,
                    bonds["intact"])
        if events is not None and len(events["step"]):
            n0 = self._ev["step"].shape[0]
            m = len(events["step"])
            for k, d in self._ev.items():
                d.resize(n0 + m, axis=0)
                d[n0:] = events[k]
        self.nframes += 1
        self._f["parameters/ase_lsm"].attrs["n_frames"] = self.nframes
        self._f.flush()

    # --------------------------------------------------------------- closing
    @property
    def file(self):
        """The open ``h5py.File`` (rank 0; None elsewhere or once closed): the
        checkpoint writer adds its group to the frame written here."""
        return self._f

    def close(self):
        """Write pending break events and close the file (collective under MPI)."""
        if self.events is not None and self.nframes:
            ev = self.events.drain()
            if is_root(self.comm) and ev is not None and len(ev["step"]):
                n0 = self._ev["step"].shape[0]
                m = len(ev["step"])
                for k, d in self._ev.items():
                    d.resize(n0 + m, axis=0)
                    d[n0:] = ev[k]
        if self._f is not None:
            self._f.close()
            self._f = None
        # drop the datasets with the file: a writer is usually in a reference cycle
        # (writer <-> dynamics observer), so they would otherwise live until the
        # cyclic garbage collector gets to it
        self.s = {}
        self._ev = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# ------------------------------------------------------------------- reading
def open_h5md(path, require_lsm=True):
    """Open an H5MD file for reading after checking it is complete.

    Raises
    ------
    LSMFileError
        naming the file and the problem: not HDF5 or truncated, not H5MD, missing
        ``/particles/*/position``, series of different lengths (a frame cut short by a
        crash), or (``require_lsm``) not written by ase_lsm.
    FileNotFoundError
    """
    import os
    h5py = _h5py()
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(f"{path}: no such file")
    try:
        f = h5py.File(path, "r")
    except OSError as err:
        raise LSMFileError(path, "not a readable HDF5 file: truncated, corrupt or "
                           f"another format (h5py: {err})") from None
    try:
        check_h5md(f, path, require_lsm)
    except BaseException:
        f.close()
        raise
    return f


def check_h5md(f, path, require_lsm=True):
    """Validate the structure of an open H5MD file (see :func:`open_h5md`)."""
    if "h5md" not in f or "particles" not in f or not len(f["particles"]):
        raise LSMFileError(path, "not an H5MD file (no /h5md or /particles group)")
    grp = particles_group(f)
    if "position" not in grp or "value" not in grp["position"]:
        raise LSMFileError(path, f"no {grp.name}/position/value dataset")
    if require_lsm and ("parameters/ase_lsm" not in f
                        or f["parameters/ase_lsm"].attrs.get("format") != FORMAT):
        raise LSMFileError(path, "an H5MD file, but not one written by ase_lsm "
                           "(no /parameters/ase_lsm with format "
                           f"'{FORMAT}')")
    try:
        nf = grp["position/value"].shape[0]
        lengths = {}

        def visit(name, obj):
            if isinstance(obj, h5dataset) and name.endswith("/value"):
                lengths[name] = obj.shape[0]
            if isinstance(obj, h5dataset) and (name.endswith("/step")
                                               or name.endswith("/time")):
                lengths[name] = obj.shape[0]
        h5dataset = _h5py().Dataset
        for top in ("particles", "observables"):
            if top in f:
                f[top].visititems(lambda n, o, t=top: visit(t + "/" + n, o))
    except (OSError, RuntimeError, KeyError) as err:
        raise LSMFileError(path, f"damaged HDF5 structure ({err})") from None
    bad = {k: v for k, v in lengths.items() if v != nf}
    if bad:
        k, v = next(iter(bad.items()))
        raise LSMFileError(path, f"incomplete frame: {grp.name}/position has {nf} "
                           f"frames but /{k} has {v} (the writer was interrupted); "
                           "the file is truncated")
    if require_lsm:
        done = int(f["parameters/ase_lsm"].attrs.get("n_frames", nf))
        if done != nf:
            raise LSMFileError(path, f"holds {nf} frames of which only {done} were "
                               "completed (the writer was interrupted mid-frame)")
        ids = grp["id"][()]
        if len(ids) != grp["position/value"].shape[1]:
            raise LSMFileError(path, f"{len(ids)} ids for "
                               f"{grp['position/value'].shape[1]} particles")
    return nf
