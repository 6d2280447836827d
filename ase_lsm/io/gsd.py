"""GSD trajectories (HOOMD-blue's format, the ``gsd`` package) for OVITO, MDAnalysis,
freud and HOOMD.

One frame per call, particle rows in global-id order::

    configuration/step          dyn.nsteps (else calc.nsteps)
    configuration/box           [Lx, Ly, Lz, 0, 0, 0] (orthorhombic cells only)
    configuration/dimensions    2 (Lz = 0) or 3
    particles/N, types, typeid  element labels of the ASE atoms (all "H" by default)
    particles/position          position - cell centre (HOOMD boxes are centred on
                                the origin; 2D: z is left as it is, 0), wrapped
                                into the box on periodic axes
    particles/image             periodic images crossed (position + image L is the
                                unwrapped position - centre)
    particles/diameter          2 R
    particles/mass, velocity
    particles/orientation       lsm_quat (w, x, y, z), body -> world (rotational)
    particles/moment_inertia    principal moments c m R^2 (3D: all three; 2D: z only)
    particles/angmom            HOOMD's quaternion angular momentum
                                P = 2 q (0, I w_body), w_body = R(q)^T w
    bonds/N, group, types        intact bonds (row indices), rewritten every frame
    log/particles/lsm_id        (N,) int64 global ids
    log/particles/lsm_omega     (N, 3) angular velocity, world frame   (rotational)
    log/particles/lsm_torque    (N, 3) torques, world frame   (rotational scene)
    log/lsm/time, log/lsm/calc_step, log/lsm/energy_released, log/lsm/n_broken,
    log/lsm/origin              time, calc.nsteps, released energy, broken bonds,
                                the cell centre subtracted from the positions

``precision="single"`` (HOOMD's own, default) stores float32; ``"double"`` float64
(both are read by gsd.hoomd, MDAnalysis and OVITO; tested). Units: the model's, with
no conversion (see :mod:`ase_lsm.io.fields`).

What readers see: OVITO draws particles with radius = diameter/2, the intact bonds of
each frame (so cracks open as bonds disappear), orientations; ``log/particles/*``
become particle properties. MDAnalysis reads positions, box and the topology (radii,
masses, the bonds of frame 0: its topology is static) but no velocities.
"""
import numpy as np

from ._calc import ensure_evaluated
from ._files import check_new_path_on_root
from ._gather import (comm_of, gather_bonds, gather_by_id, is_root,
                      particle_fields, require_lsm)
from .fields import torques_of
from ..lattice.particles import INERTIA_FACTOR


def _gsd_hoomd():
    try:
        import gsd.hoomd
    except ImportError:   # pragma: no cover - gsd is a dependency
        raise ImportError("GSD files need the gsd package: pip install gsd") from None
    return gsd.hoomd


def quat_mul(a, b):
    """Hamilton product of (n, 4) quaternions (w, x, y, z)."""
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=1)


def rotate_to_body(q, v):
    """R(q)^T v for (n, 4) unit quaternions and (n, 3) world vectors."""
    qc = q * np.array([1.0, -1.0, -1.0, -1.0])
    v4 = np.concatenate([np.zeros((len(v), 1)), v], axis=1)
    return quat_mul(quat_mul(qc, v4), q)[:, 1:]


def hoomd_angmom(q, omega, inertia):
    """HOOMD's angular momentum quaternion ``P = 2 q (0, I w_body)``.

    Parameters
    ----------
    q : (n, 4) unit quaternions (w, x, y, z), body -> world
    omega : (n, 3) angular velocity, world frame [1 / time]
    inertia : (n, 3) principal moments of inertia [mass length^2]

    The body-frame angular momentum is recovered as ``im(q* P) / 2`` (HOOMD docs,
    "Quaternions for angular momentum", after Kamberaj et al. 2005).
    """
    s = inertia * rotate_to_body(q, omega)
    s4 = np.concatenate([np.zeros((len(s), 1)), s], axis=1)
    return 2.0 * quat_mul(q, s4)


def hoomd_box(atoms, positions, radius):
    """(box [Lx, Ly, Lz, 0, 0, 0], dimensions, centre) for HOOMD's centred box.

    The box is the ASE cell; an axis of zero length (an open system without a
    cell) takes the particles' extent plus one diameter. 2D: Lz = 0 and no shift
    in z.
    """
    cell = np.asarray(atoms.cell[:], dtype=float)
    if not np.all(cell == np.diag(np.diag(cell))):
        raise ValueError("GSDWriter: the cell is not orthorhombic; HOOMD boxes with "
                         "tilt factors are not supported here (write H5MD instead)")
    L = np.diag(cell).copy()
    dim = int(atoms.info.get("lsm_dim", 3))
    lo = np.zeros(3)
    for ax in range(3):
        if L[ax] <= 0 and len(positions):
            r = 2.0 * float(radius.max())
            lo[ax] = positions[:, ax].min() - r / 2
            L[ax] = np.ptp(positions[:, ax]) + r
    centre = lo + 0.5 * L
    if dim == 2:
        L[2] = 0.0
        centre[2] = 0.0
    return np.array([L[0], L[1], L[2], 0.0, 0.0, 0.0]), dim, centre


class GSDWriter:
    """Write frames of a lattice solid run to a GSD file; an ASE observer.

    >>> w = GSDWriter("run.gsd", atoms, dyn=dyn)
    >>> dyn.attach(w, interval=100)
    >>> dyn.run(10000); w.close()

    Parameters
    ----------
    path : str or os.PathLike
        Output file (``.gsd``). Refused if it exists unless ``overwrite=True``.
    atoms : ase.Atoms with an ase_lsm.LatticeSolid calculator
    dyn : ase.md.MolecularDynamics, optional
        Gives each frame's step (``dyn.nsteps``) and time (``dyn.get_time()``).
    overwrite : bool
    comm : mpi4py communicator, optional
        Default: the atoms' own (``ParallelAtoms.comm``). Collective; rank 0 writes.
    precision : "single" or "double"
        Float precision of the particle data (HOOMD writes single).

    See the module docstring for the layout and what each reader shows.
    """

    #: it changes nothing (it reads): after it the next step compares no arrays
    #: (``ase_lsm.md.verlet.declared_changes``)
    changes = ()

    def __init__(self, path, atoms, dyn=None, overwrite=False, comm=None,
                 precision="single"):
        if precision not in ("single", "double"):
            raise ValueError(f"GSDWriter: precision must be 'single' or 'double', "
                             f"got {precision!r}")
        require_lsm(atoms, "GSDWriter")
        self.comm = comm_of(atoms, comm, "GSDWriter")
        self.path = check_new_path_on_root(path, overwrite, self.comm)
        self.atoms, self.dyn = atoms, dyn
        self.precision = precision
        self.nframes = 0
        self._f = None
        if is_root(self.comm):
            self._f = _gsd_hoomd().open(self.path, "w", precision=precision)

    def __call__(self):
        self.write()

    def write(self, atoms=None):
        """Append one frame (collective under MPI)."""
        if is_root(self.comm) and self._f is None:
            raise ValueError(f"{self.path}: this GSDWriter is closed")
        atoms = self.atoms if atoms is None else atoms
        calc = ensure_evaluated(atoms)
        data = gather_by_id(particle_fields(atoms, True, rotation=True,
                                            torques=torques_of(atoms)), self.comm)
        bonds = (gather_bonds(calc.bonds, self.comm) if calc.bonds is not None
                 else None)
        if not is_root(self.comm):
            self.nframes += 1          # the same count on every rank
            return
        hoomd = _gsd_hoomd()
        step = self.dyn.nsteps if self.dyn is not None else calc.nsteps
        time = self.dyn.get_time() if self.dyn is not None else float(step)
        box, dim, centre = hoomd_box(atoms, data["position"], data["radius"])
        fr = hoomd.Frame()
        fr.configuration.step = int(step)
        fr.configuration.box = box
        fr.configuration.dimensions = dim
        from ase.data import chemical_symbols
        z = data["numbers"]
        uz = np.unique(z)
        n = len(z)
        fr.particles.N = n
        fr.particles.types = [chemical_symbols[k] for k in uz]
        fr.particles.typeid = np.searchsorted(uz, z).astype(np.uint32)
        x = data["position"] - centre
        per = np.asarray(atoms.pbc, dtype=bool) & (box[:3] > 0)
        if per.any():
            # HOOMD keeps positions inside the box and counts crossings in image
            L = box[:3]
            img = np.zeros((n, 3), dtype=np.int32)
            img[:, per] = np.floor((x[:, per] + 0.5 * L[per]) / L[per])
            x[:, per] -= img[:, per] * L[per]
            fr.particles.image = img
        fr.particles.position = x
        fr.particles.diameter = 2.0 * data["radius"]
        fr.particles.mass = data["mass"]
        fr.particles.velocity = data["velocity"]
        log = {"particles/lsm_id": data["id"],
               "lsm/time": np.array([time], dtype=np.float64),
               "lsm/calc_step": np.array([calc.nsteps], dtype=np.int64),
               "lsm/energy_released": np.array([calc.energy_released], np.float64),
               "lsm/origin": np.asarray(centre, dtype=np.float64)}
        if "orientation" in data:
            c = INERTIA_FACTOR[dim]
            i1 = c * data["mass"] * data["radius"] ** 2
            inertia = np.stack([i1, i1, i1], axis=1)
            if dim == 2:
                inertia[:, :2] = 0.0
            fr.particles.orientation = data["orientation"]
            fr.particles.moment_inertia = inertia
            fr.particles.angmom = hoomd_angmom(data["orientation"], data["omega"],
                                               inertia)
            log["particles/lsm_omega"] = data["omega"]
        if "torque" in data:
            log["particles/lsm_torque"] = data["torque"]
        if bonds is not None:
            ok = bonds["intact"]
            ids = data["id"]
            group = np.stack([np.searchsorted(ids, bonds["id_i"][ok]),
                              np.searchsorted(ids, bonds["id_j"][ok])], axis=1)
            fr.bonds.N = len(group)
            fr.bonds.types = ["lsm"]
            fr.bonds.typeid = np.zeros(len(group), dtype=np.uint32)
            fr.bonds.group = group.astype(np.uint32)
            log["lsm/n_broken"] = np.array([np.count_nonzero(~ok)], dtype=np.int64)
        fr.log = log
        self._f.append(fr)
        self._f.flush()
        self.nframes += 1

    def close(self):
        if self._f is not None:
            self._f.close()
            self._f = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
