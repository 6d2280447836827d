"""Field savers ESyS-Particle users expect, and the unit labels every file carries.

* :class:`WallLog`: force, position, displacement, velocity, energy and work of every
  wall at every call (an observer; CSV, one row per call and wall).
* :func:`break_modes`: the failure mode of each broken RotationalBond
  (tension, shear, torsion, bending): the term of the breaking criterion
  ``max(F_n, 0)/F_n0 + F_s/F_s0 + M_t/M_t0 + M_b/M_b0`` that was largest at the
  evaluation that broke the bond (Wang et al. 2006, eq. 20).
* :data:`UNITS`: the unit labels written into H5MD / documented for GSD and VTK.

Units. The lattice solid model has no physical units of its own: lengths are in the
unit of the lattice you built (spacing, radii), masses in the unit of the particle
masses, forces in [stiffness x length], time in sqrt(mass x length / force) (the unit
of ``timestep``). MDAnalysis opens an H5MD file with its default
``convert_units=True`` only if every dataset carries a unit it knows, and converts to
Angstrom, ps, Angstrom/ps and kJ/(mol Angstrom). ase_lsm therefore writes exactly
those labels: MDAnalysis converts nothing and shows the run's own numbers
(``u.trajectory.dt`` is the frame interval in model time units). The labels are a
consistent set (energy = force x length = kJ/mol; mass = energy time^2 / length^2),
so read "Angstrom" as "model length", "ps" as "model time", and so on; they are not a
statement that a particle is an Angstrom wide.
"""
import csv
import os

import numpy as np

from ._files import check_new_path_on_root
from ._gather import comm_of, is_root

#: unit label (H5MD 1.1 unit strings) of each model quantity; see the module docstring
UNITS = {
    "length": "Angstrom",
    "time": "ps",
    "velocity": "Angstrom ps-1",
    "force": "kJ mol-1 Angstrom-1",
    "energy": "kJ mol-1",
    "mass": "kJ mol-1 ps+2 Angstrom-2",
    "angular_velocity": "ps-1",
    "torque": "kJ mol-1",              # force x length (a moment)
    "stress": "kJ mol-1 Angstrom-3",   # energy / volume (2D: energy / area)
    "dimensionless": "1",
}

#: names of the break modes, in the order of the loads (Fn, Fs, Mt, Mb)
BREAK_MODES = ("tension", "shear", "torsion", "bending")


def break_modes(load, inv_strengths, intact):
    """Break mode of each bond: index into :data:`BREAK_MODES`, -1 for intact bonds.

    Parameters
    ----------
    load : (B, 4) float64
        ``(F_n, F_s, M_t, M_b)`` of each bond; for a broken bond those of the
        evaluation that broke it (``calc.bonds.load``: broken bonds are no longer
        evaluated, so their row keeps the breaking loads).
    inv_strengths : (4,) float
        ``RotationalBond.inv_strengths`` (0 for an unlimited strength).
    intact : (B,) bool

    Returns
    -------
    (B,) int8: 0 tension, 1 shear, 2 torsion, 3 bending, -1 intact. The mode is
    the largest of the four terms of the criterion (ties go to the first).
    """
    load = np.asarray(load, dtype=float).reshape(-1, 4)
    terms = np.abs(load) * np.asarray(inv_strengths, dtype=float)[None, :]
    terms[:, 0] = np.maximum(load[:, 0], 0.0) * float(inv_strengths[0])
    mode = np.argmax(terms, axis=1).astype(np.int8)
    mode[np.asarray(intact, dtype=bool)] = -1
    return mode


def rotational_bond(calc):
    """The scene's RotationalBond effect, or None."""
    b = getattr(calc.scene, "bond", None)
    return b if b is not None and hasattr(b, "inv_strengths") else None


def torques_of(atoms):
    """(n, 3) torques of the owned particles at the last evaluation (those the
    integrator holds, as ``peek_forces``), or None (scene without rotation)."""
    calc = atoms.calc
    if not getattr(calc.scene, "rotational", False):
        return None
    t = calc.torque_buffer
    if t is None:
        t = calc.peek(atoms, ["torques"])["torques"]
    return np.array(t[:len(atoms)], dtype=float)


WALL_COLUMNS = ("step", "time", "wall", "x", "y", "z", "dx", "dy", "dz",
                "vx", "vy", "vz", "fx", "fy", "fz", "f_normal", "energy", "work",
                "x_f", "y_f", "z_f", "fx_step", "fy_step", "fz_step")


class WallLog:
    """Wall force, position and work per wall at every call; an ASE observer (CSV).

    >>> dyn.attach(WallLog("walls.csv", atoms, dyn=dyn), interval=10)

    Columns (:data:`WALL_COLUMNS`): ``step time wall`` (label), origin ``x y z``
    [length], displacement since the start ``dx dy dz`` [length], velocity
    ``vx vy vz`` [length/time], force of the particles on the wall ``fx fy fz``
    [force] and along the wall normal ``f_normal`` (positive: the sample pushes the
    wall out, the convention of ``WallServo``), wall-particle ``energy`` and the
    ``work`` done by the wall on the sample [energy]; ``x_f y_f z_f`` the origin the
    force was evaluated at (a loader may have moved the wall since: report force and
    displacement of one instant with these), ``fx_step fy_step fz_step`` the force
    the particles felt over the last step (the mean of its two half kicks: the
    particles' momentum changed by -dt times the sum of these over the walls). Values
    are those of the last evaluation (the force the loaders acted on), global under
    MPI (the calculator
    reduces wall forces over ranks); rank 0 writes. Rows are flushed at every call,
    printed with 17 significant digits (exact float64 round trip).

    Parameters
    ----------
    path : str or os.PathLike
        Refused if it exists unless ``overwrite=True``.
    atoms : ase.Atoms with an ase_lsm.LatticeSolid calculator with walls
    dyn : ase.md.MolecularDynamics, optional
        Gives ``step`` (``dyn.nsteps``) and ``time``; else ``calc.nsteps``.
    overwrite : bool
    comm : mpi4py communicator, optional (default: the atoms' own)
    """

    #: it changes nothing (it reads): after it the next step compares no arrays
    #: (``ase_lsm.md.verlet.declared_changes``)
    changes = ()

    def __init__(self, path, atoms, dyn=None, overwrite=False, comm=None):
        calc = atoms.calc
        walls = getattr(calc, "walls", None)
        if not walls:
            raise ValueError("WallLog: the calculator has no walls (add an "
                             "ElasticWall or BondedWall effect)")
        self.comm = comm_of(atoms, comm, "WallLog")
        self.path = check_new_path_on_root(path, overwrite, self.comm)
        self.atoms, self.dyn = atoms, dyn
        self.labels = list(walls)
        self.nrows = 0          # rows written (the same count on every rank)
        if is_root(self.comm):
            with open(self.path, "w", newline="") as fd:
                csv.writer(fd).writerow(WALL_COLUMNS)

    def __call__(self):
        self.write()

    def write(self):
        calc = self.atoms.calc
        if not is_root(self.comm):
            self.nrows += len(self.labels)
            return
        step = self.dyn.nsteps if self.dyn is not None else calc.nsteps
        time = self.dyn.get_time() if self.dyn is not None else float(step)
        rows = []
        for lab in self.labels:
            w = calc.walls[lab]
            fn = float(-np.dot(w.force, w.normal))
            rows.append([int(step), repr(float(time)), lab]
                        + [repr(float(v)) for v in (*w.origin, *w.displacement,
                                                    *w.velocity, *w.force)]
                        + [repr(fn), repr(float(w.energy)), repr(float(w.work))]
                        + [repr(float(v)) for v in (*w.force_origin, *w.step_force)])
        with open(self.path, "a", newline="") as fd:
            csv.writer(fd).writerows(rows)
        self.nrows += len(rows)

    def close(self):
        """Nothing to release (rows are appended and closed at every call)."""


def read_wall_log(path):
    """A :class:`WallLog` CSV as ``{label: {column: (n,) array}}``."""
    path = os.fspath(path)
    out = {}
    with open(path, newline="") as fd:
        rd = csv.DictReader(fd)
        for row in rd:
            d = out.setdefault(row["wall"], {k: [] for k in WALL_COLUMNS
                                             if k != "wall"})
            for k in d:
                d[k].append(int(row[k]) if k == "step" else float(row[k]))
    return {lab: {k: np.asarray(v) for k, v in d.items()} for lab, d in out.items()}
