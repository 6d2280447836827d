"""ase_lsm against LAMMPS on the four scenes of issue 12, polydisperse grains in
3D and 2D, and bonded packings (LAMMPS' BPM package), one core each.

``python -m ase_lsm.bench lammps [--steps N] [--scenes ...] [--rounds R] [--ranks N]
[--out docs/benchmarks.md]``

Scenes (the same particles, bonds, velocities and parameters in both codes; LAMMPS
reads them from a data file written from the ase_lsm scene):

``tri2d``     2D bonded triangular lattice 256 x 256, k = m = 1, dt = 0.1, thermal
              speeds 0.002. LAMMPS: ``atom_style bond``, ``bond_style harmonic``
              (K = k/2, LAMMPS' energy is K (r - r0)^2), ``pair_style zero``, no
              pair neighbour list; ``fix nve``; 2D.
``fcc3d``     3D bonded FCC, 29^3 cells = 97,556 particles, same parameters.
``granular``  50,653 = 37^3 spheres, diameters U[0.85, 0.95] on a cubic grid of
              spacing 0.9 (neighbours overlap a little from the start), Friction
              k_n = 2000, k_s = 2/7 k_n, mu 0.5, gravity (0, 0, -1), a frictionless
              floor z = 0 (k = 2000), periodic in x, y; dt = 0.002, skin 0.1.
              LAMMPS: ``atom_style sphere``, ``pair_style gran/hooke/history 2000
              571.43 0 0 0.5 0`` (no damping), ``fix wall/gran granular hooke``
              (frictionless, undamped), ``fix gravity``, ``fix nve``
              (translations only).
``rotating``  the same with rotating grains: RotationalFriction + RotationalVerlet;
              LAMMPS ``fix nve/sphere``.
``hertz``     the same grains with HertzMindlin (E = 25,000, nu = 0.25, mu 0.5;
              Hertz normal force, Mindlin's no-slip tangential stiffness, the
              spring's force accumulated incrementally). LAMMPS: ``pair_style
              granular``, ``hertz/material`` with no damping, ``tangential
              mindlin/force NULL 0 0.5`` (the stiffness from E and nu, the
              history a force, as ase_lsm's).
``poly``      a dense random packing (``lattice.random_packing``, radii U[0.2, 1.0],
              periodic 45^3 box, seed 1: ~50,000 spheres in its spatial order),
              lifted 1.0 off the floor; the contact law, gravity and floor of
              ``granular``, dt = 0.001 (the smallest grains' bound is ~0.0026).
``poly_rot``  the same with rotating grains (``fix nve/sphere``).
``poly2d``    the 2D scene of the same kind: a random packing of discs (radii U[0.2,
              1.0], periodic 300 x 300, seed 1: 64,341 discs, masses pi r^2),
              lifted 1.0 off a floor y = 0, gravity (0, -1, 0), periodic in x;
              the contact law of ``granular``, dt = 0.001, and random in-plane
              velocities (normal, sigma 0.5 per axis): the grains collide, touch,
              slip and part, and the lists are rebuilt (the 3D ``poly`` packing
              falls freely in the timed steps: its contacts hardly change, and
              no list is rebuilt). LAMMPS: ``dimension 2``,
              ``fix enforce2d``, the same pair style, wall (``yplane``) and
              gravity.
``poly2d_rot`` the same with rotating discs (moment of inertia m r^2 / 2): LAMMPS
              ``fix nve/sphere disc``.
``bpm``       a bonded rock of the same packing, periodic in x, y and z: ElasticBond
              (k = 1000, breaking at strain 0.5) between every pair with a gap
              <= 0.2 (R_i + R_j) (``bond_tol``; ~205,000 bonds), Friction (k_n =
              1000, k_s = 400, mu 0.6) between unbonded touching pairs, thermal
              speeds 0.01, dt = 0.001. LAMMPS' BPM package: ``atom_style
              bpm/sphere``, ``bond_style bpm/spring smooth no`` (k, strain 0.5, no
              damping) on the same bonds, ``pair_style gran/hooke/history`` with
              ``special_bonds lj 0 1 1`` (bonded pairs not in the pair list;
              ``coul 1 1 1``, as BPM's breaking bonds require), ``fix nve``.
              No bond breaks here; where bonds break the models differ:
              bpm/spring breaks at |strain| > epsilon_c, in compression too,
              ElasticBond (as ESyS-Particle) in tension only.
``bpm_rot``   the same with rotating particles: RotationalBond (kn = 1000, ks = 400,
              kb = kt = 50, all four strengths 1000) + RotationalFriction +
              RotationalVerlet; LAMMPS ``bond_style bpm/rotational smooth no``
              (Wang and Mora's bond, no damping) and ``fix nve/bpm/sphere``. After
              220 steps both codes' kinetic energies agree to 1.5e-6 (a test
              runs both at size 10: measured 3.0e-6, allowed 3e-5).
``bpm_break`` the same rock, hot and weak: speeds 0.1, every strength 3 (both
              codes' criterion: max(Fn, 0)/Fn0 + Fs/Fs0 + Mt/Mt0 + Mb/Mb0 >= 1),
              so that ~40% of its bonds break in 220 steps and the freed pairs
              touch, slip and part: the cost of fracture. Both codes' counts of
              broken bonds are printed (they agree to ~1%).

LAMMPS is optional (``pip install ase_lsm[bench]`` brings the ``lammps`` wheel): it
is looked for as ``lmp``/``lmp_serial``/``lmp_mpi`` on PATH or as the executable of
the ``lammps`` Python package (whose MPI library comes from the ``mpich`` wheel).
Without it only the ase_lsm figures are printed. Both codes first run
:data:`WARMUP` untimed steps. LAMMPS' time is then its ``Loop time`` (setup
excluded), and ase_lsm's the wall time of the same number of steps. The warm-up
compiles numba, builds the first neighbour list and bonds, and covers the first
rebuild of the contact scenes: a kernel first used there is loaded from numba's
cache then, ~30 ms once per process, which is not a cost per step. On MPI ranks the
first migration with traffic can come after the warm-up and calls another half
dozen kernels for the first time (~30 ms per rank, 3% of a 1 s run): each rank
process first runs a throwaway copy of the scene for :data:`WARMUP` +
:data:`PRELOAD` steps, so that those are loaded outside the timed steps too.

Each scene runs in ``R`` rounds (default 3), both codes back to back in a round, in
an order that alternates between rounds. The ratio printed is the median of the
rounds' ratios, with their range: on a shared machine one pair of runs can be off
by 1.3x.

On the bonded lattices a third row, "ASE alone", times ASE VelocityVerlet's own step
with forces that cost nothing (handed back with no state check and no copy): the
ceiling of any calculator driven by plain ASE VelocityVerlet, in the same run.
"""
import functools
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

from ..parallel.bench import mpi_env
from .report import median_range

SCENES = {
    "tri2d": "2D bonded triangular 256 x 256",
    "fcc3d": "3D bonded FCC 29^3 cells",
    "granular": "granular 37^3 spheres, Friction, gravity, floor",
    "rotating": "granular, rotating (RotationalFriction)",
    "hertz": "granular, Hertz-Mindlin contacts (HertzMindlin)",
    "poly": "polydisperse packing, radii 0.2-1.0, Friction, gravity, floor",
    "poly_rot": "polydisperse packing, rotating (RotationalFriction)",
    "poly2d": "2D polydisperse discs, radii 0.2-1.0, Friction, gravity, floor",
    "poly2d_rot": "2D polydisperse discs, rotating (RotationalFriction)",
    "bpm": "bonded packing (BPM), ElasticBond + Friction",
    "bpm_rot": "bonded packing (BPM), rotating: RotationalBond + RotationalFriction",
    "bpm_break": "bonded packing (BPM), rotating, breaking: ~40% of the bonds",
}
DEFAULT_STEPS = {"tri2d": 1000, "fcc3d": 500, "granular": 200, "rotating": 200,
                 "hertz": 200,
                 "poly": 200, "poly_rot": 200, "poly2d": 200, "poly2d_rot": 200,
                 "bpm": 200, "bpm_rot": 200, "bpm_break": 200}
#: the grain scenes (no bonds; LAMMPS gran/hooke/history, pair granular for
#: hertz) and the rotating ones
GRAINS = ("granular", "rotating", "hertz", "poly", "poly_rot", "poly2d",
          "poly2d_rot")
ROTATING = ("rotating", "poly_rot", "poly2d_rot", "bpm_rot", "bpm_break")
#: the polydisperse packings (their edge: POLY_L in 3D, POLY2D_L in 2D)
POLY = ("poly", "poly_rot", "poly2d", "poly2d_rot")
PLANAR = ("poly2d", "poly2d_rot")
#: the harmonic bonded lattices and the bonded packings (LAMMPS' BPM package)
LATTICES = ("tri2d", "fcc3d")
BPM = ("bpm", "bpm_rot", "bpm_break")
#: radii of the polydisperse scenes (a radius ratio of 5, as ESyS-Particle's
#: usual samples) and the edge of their periodic packing box
POLY_R = (0.2, 1.0)
POLY_L = 45
POLY2D_L = 300
POLY2D_SPEED = 0.5
#: untimed steps before the timed ones (the contact scenes rebuild their lists every
#: ~10 steps: the warm-up covers the first rebuild, and migration under MPI)
WARMUP = 20
#: steps of the throwaway run before an MPI measurement (its first migrations load
#: the kernels they call: see ``_mpi_worker``)
PRELOAD = 60
KN = 2000.0
KS = 2.0 / 7.0 * KN
MU = 0.5
SKIN = 0.1
#: the hertz scene's Young's modulus and Poisson ratio (its tangent normal
#: stiffness 2 E* sqrt(R* d) is ~KN at an overlap of 0.02)
HERTZ_E = 25000.0
HERTZ_NU = 0.25
#: the bonded packings: bond and contact stiffness, shear stiffness, bending and
#: torsion stiffness, the strengths (every one), the bond search gap, the breaking
#: strain of ElasticBond, the thermal speed
BPM_KN = 1000.0
BPM_KS = 400.0
BPM_KB = 50.0
BPM_STRENGTH = 1000.0
#: the breaking rock: its strengths and speed
BREAK_STRENGTH = 3.0
BREAK_SPEED = 0.1
BPM_TOL = 0.2
BPM_STRAIN = 0.5
BPM_MU = 0.6
BPM_SPEED = 0.01
#: LAMMPS' ghost cutoff of the bonded packings (every bond partner a ghost)
BPM_CUTOFF = round((1.0 + BPM_TOL) * 2.0 * POLY_R[1] * (1.0 + BPM_STRAIN) + SKIN, 6)


# --------------------------------------------------------------------- scenes
def calculator(scene):
    """A new LatticeSolid with the scene's effects (and contact skin)."""
    import ase_lsm as lsm
    if scene in LATTICES:
        return lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)])
    if scene in GRAINS:
        fric = lsm.effects.RotationalFriction if scene in ROTATING \
            else lsm.effects.Friction
        up = np.eye(3)[1 if scene in PLANAR else 2]     # gravity along -up
        law = (lsm.effects.HertzMindlin(E=HERTZ_E, nu=HERTZ_NU, mu_s=MU, mu_d=MU)
               if scene == "hertz" else fric(k_n=KN, k_s=KS, mu_s=MU, mu_d=MU))
        eff = [law,
               lsm.effects.Gravity(g=tuple(-up)),
               lsm.effects.ElasticWall(label="floor", origin=(0, 0, 0),
                                       normal=tuple(up), k=KN)]
        return lsm.LatticeSolid(eff, skin=SKIN)
    if scene in BPM:
        e = lsm.effects
        if scene in ROTATING:
            s = BREAK_STRENGTH if scene == "bpm_break" else BPM_STRENGTH
            eff = [e.RotationalBond(kn=BPM_KN, ks=BPM_KS, kb=BPM_KB, kt=BPM_KB,
                                    fn_max=s, fs_max=s, mt_max=s, mb_max=s),
                   e.RotationalFriction(k_n=BPM_KN, k_s=BPM_KS, mu_s=BPM_MU,
                                        mu_d=BPM_MU)]
        else:
            eff = [e.ElasticBond(k=BPM_KN, r_cut=1.0 + BPM_STRAIN),
                   e.Friction(k_n=BPM_KN, k_s=BPM_KS, mu_s=BPM_MU, mu_d=BPM_MU)]
        return lsm.LatticeSolid(eff, bond_tol=BPM_TOL, skin=SKIN)
    raise ValueError(f"unknown scene {scene!r}; choose from {list(SCENES)}")


def build(scene, size=None, speed=None):
    """(atoms, dt, driver) of a scene; ``size`` overrides the lattice size (an int,
    or cells per axis: (nx, ny) for tri2d, (nx, ny, nz) for fcc3d); ``speed``
    overrides the thermal speed of the bonded lattices (0.002), the bonded
    packings (0.01) and the 2D discs (0.5)."""
    import ase_lsm as lsm
    rng = np.random.default_rng(0)
    if scene in LATTICES:
        nd = 2 if scene == "tri2d" else 3
        n = size or (256 if scene == "tri2d" else 29)
        cells = tuple(n) if np.ndim(n) else (n,) * nd
        if len(cells) != nd:
            raise ValueError(f"size of {scene} is an int or {nd} cell counts, got {size!r}")
        atoms = (lsm.lattice.triangular(*cells) if scene == "tri2d"
                 else lsm.lattice.fcc(*cells))
        atoms.calc = calculator(scene)
        p = rng.normal(0.0, 0.002 if speed is None else speed, (len(atoms), 3))
        if scene == "tri2d":
            p[:, 2] = 0.0
        atoms.set_momenta(p)
        return atoms, 0.1, "lsm"
    if scene in ("granular", "rotating", "hertz"):
        n = size or 37
        a = 0.9
        g = np.arange(n) * a + 0.5 * a
        pos = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
        d = rng.uniform(0.85, 0.95, len(pos))
        r = d / 2.0
        m = np.pi / 6.0 * d ** 3            # density 1
        cell = [n * a, n * a, n * a + 10.0]
        atoms = lsm.lattice.make_particles(pos, r, m, cell=cell,
                                           pbc=(True, True, False))
        return _finish(scene, atoms, 0.002)
    if scene in POLY:
        dim = 2 if scene in PLANAR else 3
        L = float(size or (POLY2D_L if dim == 2 else POLY_L))
        return poly_scene(scene, L, *poly_packing(L, dim=dim), speed=speed)
    if scene in BPM:
        L = float(size or POLY_L)
        pos, r = packing(L)
        m = 4.0 / 3.0 * np.pi * r ** 3
        atoms = lsm.lattice.make_particles(pos.copy(), r.copy(), m, cell=[L, L, L],
                                           pbc=True)
        if speed is None:
            speed = BREAK_SPEED if scene == "bpm_break" else BPM_SPEED
        atoms.set_velocities(rng.normal(0.0, speed, (len(atoms), 3)))
        return _finish(scene, atoms, 0.001)
    raise ValueError(f"unknown scene {scene!r}; choose from {list(SCENES)}")


@functools.lru_cache(maxsize=4)
def packing(L, order="spatial", dim=3):
    """Centres and radii of the polydisperse periodic packing of edge ``L`` the
    ``poly`` and ``bpm`` scenes share (``order``: that of ``random_packing``;
    ``dim`` 2: the discs of ``poly2d``; built once per process: ~5 s at the
    default size). Read only: the scenes copy them."""
    import ase_lsm as lsm
    p = lsm.lattice.random_packing((L,) * dim, *POLY_R, dim=dim, seed=1, pbc=True,
                                   order=order)
    pos = p.positions.copy()
    r = p.arrays["radius"].copy()
    pos.flags.writeable = r.flags.writeable = False
    return pos, r


@functools.lru_cache(maxsize=4)
def poly_packing(L, order="spatial", dim=3):
    """:func:`packing`, lifted one rmax off the floor (the ``poly`` scenes: up is
    z in 3D, y in 2D). Read only."""
    pos, r = packing(L, order, dim)
    pos = pos + POLY_R[1] * np.eye(3)[dim - 1]
    pos.flags.writeable = False
    return pos, r


def poly_scene(scene, L, pos, r, speed=None):
    """(atoms, dt, driver) of a ``poly`` scene on the grains ``pos``, ``r`` (in
    their order) in a box of edge ``L``, with room above; density 1 (discs in 2D:
    masses pi r^2, and random in-plane velocities of ``speed``, default
    :data:`POLY2D_SPEED`; the 3D grains start at rest)."""
    import ase_lsm as lsm
    high = L + 2.0 * POLY_R[1] + 10.0
    if scene in PLANAR:
        atoms = lsm.lattice.make_particles(pos, r, np.pi * r ** 2,
                                           cell=[L, high, 2.0],
                                           pbc=(True, False, False), dim=2)
        v = np.random.default_rng(0).normal(
            0.0, POLY2D_SPEED if speed is None else speed, (len(atoms), 3))
        v[:, 2] = 0.0
        atoms.set_velocities(v)
    else:
        atoms = lsm.lattice.make_particles(pos, r, 4.0 / 3.0 * np.pi * r ** 3,
                                           cell=[L, L, high],
                                           pbc=(True, True, False))
    return _finish(scene, atoms, 0.001)


def _finish(scene, atoms, dt):
    """A scene's particles made rotational if the scene rotates, with its
    calculator: (atoms, dt, driver)."""
    import ase_lsm as lsm
    if scene in ROTATING:
        lsm.lattice.add_rotation(atoms)
    atoms.calc = calculator(scene)
    return atoms, dt, "rot" if scene in ROTATING else "lsm"


class FixedForces:
    """A stand-in calculator for ASE's floor: the scene's first forces, handed back
    with no state check, no copy and no work (not an ASE calculator: it fulfils only
    what VelocityVerlet calls)."""

    def __init__(self, forces):
        self.forces = forces

    def get_forces(self, atoms=None):
        return self.forces


def run_ase_lsm(scene, steps, driver=None, size=None, speed=None):
    """Particle-steps per second of ase_lsm on a scene (LSMVerlet, ``"ase"``, or
    ``"floor"``: ASE VelocityVerlet's own step with forces that cost nothing, the
    most any calculator can reach under it)."""
    import ase_lsm as lsm
    from ase.md.verlet import VelocityVerlet
    atoms, dt, kind = build(scene, size, speed)
    atoms.get_forces()
    if driver == "floor":
        atoms.calc = FixedForces(atoms.get_forces())
        driver = "ase"
    driver = driver or kind
    cls = {"ase": VelocityVerlet, "lsm": lsm.md.LSMVerlet,
           "rot": lsm.md.RotationalVerlet}[driver]
    dyn = cls(atoms, timestep=dt)
    dyn.run(WARMUP)
    t0 = time.perf_counter()
    dyn.run(steps)
    wall = time.perf_counter() - t0
    return {"n": len(atoms), "steps": steps, "wall": wall,
            "pss": len(atoms) * steps / wall,
            "ke": atoms.get_kinetic_energy() / len(atoms),
            "broken": _broken(atoms.calc)}


def _broken(calc):
    """Bonds broken so far (the whole system's, every bond effect's), None without
    bonds."""
    if getattr(calc, "bonds", None) is None:
        return None
    return calc.get_number_of_broken_bonds()


# --------------------------------------------------------------------- LAMMPS
def find_lammps():
    """(command, env) to run LAMMPS on one core, or None if it is not available."""
    env = dict(os.environ, OMP_NUM_THREADS="1")
    for name in ("lmp", "lmp_serial", "lmp_mpi"):
        exe = shutil.which(name)
        if exe and not _is_python_wrapper(exe):
            return [exe], env
    try:
        from importlib import metadata
        import importlib.util
        spec = importlib.util.find_spec("lammps")
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    exe = os.path.join(list(spec.submodule_search_locations)[0], "lmp")
    if not os.path.exists(exe):
        return None
    try:   # the wheel's binary links the mpich wheel's libmpi (lammps.executable)
        libs = [p for p in metadata.files("mpich") if "libmpi.so" in str(p)]
        mpi_dir = str(libs[0].locate().parent)
        env["LD_LIBRARY_PATH"] = ":".join(
            p for p in (env.get("LD_LIBRARY_PATH"), mpi_dir) if p)
    except Exception:
        pass
    return [exe], env


def _is_python_wrapper(path):
    try:
        with open(path, "rb") as fh:
            return fh.read(2) == b"#!"
    except OSError:
        return False


def lammps_version():
    found = find_lammps()
    if found is None:
        return None
    cmd, env = found
    try:
        out = subprocess.run(cmd + ["-h"], capture_output=True, text=True, env=env,
                             timeout=60).stdout
    except (OSError, subprocess.TimeoutExpired):
        return None
    m = (re.search(r"Simulator - (\d{1,2} \w{3} \d{4}(?: - Update \d+)?)", out)
         or re.search(r"LAMMPS \(([^)]*)\)", out))
    return m.group(1) if m else "unknown version"


def write_data(path, scene, atoms):
    """LAMMPS data file of a built scene (bonded scenes: after the first evaluation,
    which makes the bond table)."""
    x = atoms.positions
    n = len(atoms)
    v = atoms.get_velocities()
    cell = np.diag(atoms.cell[:])
    lattice = scene in LATTICES
    t = atoms.calc.bonds if lattice or scene in BPM else None
    with open(path, "w") as fh:
        fh.write(f"ase_lsm scene {scene}\n\n{n} atoms\n1 atom types\n")
        if t is not None:
            fh.write(f"{len(t)} bonds\n1 bond types\n")
        if lattice:
            lo = x.min(axis=0) - 1.0
            hi = x.max(axis=0) + 1.0
            if scene == "tri2d":
                lo[2], hi[2] = -0.5, 0.5
        else:
            lo = np.zeros(3)
            hi = cell.copy()
            if scene in PLANAR:          # (LAMMPS in 2D: z = 0 inside the box)
                lo[2], hi[2] = -0.5, 0.5
        for a, ax in enumerate("xyz"):
            fh.write(f"{lo[a]:.17g} {hi[a]:.17g} {ax}lo {ax}hi\n")
        ids = np.arange(1, n + 1)
        one = np.ones(n)
        if lattice:
            fh.write("\nMasses\n\n1 1.0\n\nAtoms # bond\n\n")
            np.savetxt(fh, np.column_stack([ids, one, one, x]),
                       fmt=["%d", "%d", "%d", "%.17g", "%.17g", "%.17g"])
        else:
            d = 2.0 * atoms.arrays["radius"]
            rho = atoms.get_masses() / (np.pi / 6.0 * d ** 3)
            if scene in BPM:     # atom-ID molecule-ID atom-type diameter density x
                fh.write("\nAtoms # bpm/sphere\n\n")
                cols = [ids, one, one, d, rho, x]
            else:                # atom-ID atom-type diameter density x
                fh.write("\nAtoms # sphere\n\n")
                cols = [ids, one, d, rho, x]
            ints = len(cols) - 3
            np.savetxt(fh, np.column_stack(cols), fmt=["%d"] * ints + ["%.17g"] * 5)
        fh.write("\nVelocities\n\n")
        w = [] if lattice else [np.zeros((n, 3))]   # (angular velocities: 0)
        np.savetxt(fh, np.column_stack([ids, v] + w),
                   fmt=["%d"] + ["%.17g"] * (3 + 3 * len(w)))
        if t is not None:
            fh.write("\nBonds\n\n")
            rows = np.column_stack([np.arange(1, len(t) + 1), np.ones(len(t)),
                                    t.i + 1, t.j + 1])
            np.savetxt(fh, rows, fmt="%d")


def integrators(scene):
    """LAMMPS' integrator fixes of a scene (the script's and the table's)."""
    nve = ("nve/bpm/sphere" if scene in BPM else "nve/sphere") \
        if scene in ROTATING else "nve"
    if scene in PLANAR and scene in ROTATING:
        nve += " disc"           # (discs: moment of inertia m r^2 / 2, as ase_lsm's)
    fixes = [f"fix 1 all {nve}"]
    if scene == "tri2d" or scene in PLANAR:
        fixes.append("fix 2 all enforce2d")
    return fixes


def balance_fix(balance, dim, ranks=2):
    """LAMMPS' counterpart of ``distribute(balance=...)`` on ``ranks`` ranks: the
    ``fix balance`` line (shift style, every ``BALANCE_EVERY`` steps; None: no
    line). ase_lsm rebalances when max / min of the ranks' loads exceeds
    ``BALANCE_THRESHOLD``, LAMMPS when max / mean does: on 2 ranks the same trigger
    is LAMMPS' threshold 2 t / (1 + t); on more ranks no threshold is the same, and
    ``t`` itself is given. ``"work"`` is LAMMPS' shift by particle count: its cost
    follows its neighbour count, even where the counts are (the thirteenth pass,
    docs/benchmarks.md), and its ``weight neigh`` (one weight per processor) made
    it slower on the rotating grains (1.50 against ~1.07 s)."""
    from ..parallel.decomposition import BALANCE_EVERY, BALANCE_THRESHOLD
    if balance is None:
        return []
    t = BALANCE_THRESHOLD
    t = 2.0 * t / (1.0 + t) if ranks == 2 else t
    dims = "xy" if dim == 2 else "xyz"
    return [f"fix bal all balance {BALANCE_EVERY} {t:.6g} shift {dims} 10 {t:.6g}"
            + (" weight time 1.0" if balance == "time" else "")]


def lammps_input(scene, data, steps, dt, balance=None, ranks=2):
    """The LAMMPS input script of a scene reading ``data`` (``balance`` on
    ``ranks`` ranks: see :func:`balance_fix`)."""
    common = ["units lj", "atom_modify map array", "thermo_modify lost error",
              f"timestep {dt}"]
    if scene in LATTICES:
        lines = (["dimension 2", "boundary s s p"] if scene == "tri2d" else
                 ["dimension 3", "boundary s s s"])
        lines += ["atom_style bond", common[0], common[1], f"read_data {data}",
                  "bond_style harmonic", "bond_coeff 1 0.5 1.0",
                  "pair_style zero 1.0", "pair_coeff * *",
                  "special_bonds lj/coul 1 1 1",
                  "neighbor 0.3 bin", "neigh_modify delay 0 every 1 check yes",
                  "comm_modify cutoff 2.5", *integrators(scene)]
    elif scene in BPM:
        s = BREAK_STRENGTH if scene == "bpm_break" else BPM_STRENGTH
        bond = (f"bond_style bpm/rotational smooth no\nbond_coeff 1 {BPM_KN} {BPM_KS} "
                f"{BPM_KB} {BPM_KB} {s} {s} {s} {s} 0 0 0 0" if scene in ROTATING
                else f"bond_style bpm/spring smooth no\nbond_coeff 1 {BPM_KN} "
                f"{BPM_STRAIN} 0")
        # bonded pairs out of the pair list (lj 0); BPM's breaking bonds require
        # coul 1 1 1. A breaking bond's pair then enters the list and touches
        lines = ["dimension 3", "boundary p p p", "atom_style bpm/sphere", common[0],
                 common[1], "special_bonds lj 0.0 1.0 1.0 coul 1.0 1.0 1.0",
                 "newton on off",
                 f"read_data {data} extra/special/per/atom 64",
                 # ghosts out to the longest bond: (1 + BPM_TOL) 2 rmax stretched
                 # to BPM_STRAIN (3.6), and the skin
                 f"comm_modify vel yes cutoff {BPM_CUTOFF}",
                 f"pair_style gran/hooke/history {BPM_KN} {BPM_KS} 0 0 {BPM_MU} 0",
                 "pair_coeff * *", bond,
                 f"neighbor {SKIN} bin", "neigh_modify delay 0 every 1 check yes",
                 *integrators(scene)]
    else:
        planar = scene in PLANAR
        up = "y" if planar else "z"
        lines = (["dimension 2", "boundary p fm p"] if planar else
                 ["dimension 3", "boundary p p fm"])
        lines += ["atom_style sphere", common[0],
                  common[1], "newton off", f"read_data {data}",
                  "comm_modify vel yes",
                  *(["pair_style granular",
                     f"pair_coeff * * hertz/material {HERTZ_E} 0.0 {HERTZ_NU} "
                     f"tangential mindlin/force NULL 0.0 {MU}"]
                    if scene == "hertz" else
                    [f"pair_style gran/hooke/history {KN} {KS:.17g} 0 0 {MU} 0",
                     "pair_coeff * *"]),
                  f"neighbor {SKIN} bin", "neigh_modify delay 0 every 1 check yes",
                  # frictionless, undamped Hooke floor (the ``hooke`` wall style
                  # with xmu = 0 gives NaN velocities in this LAMMPS version)
                  f"fix wall all wall/gran granular hooke {KN} 0 tangential "
                  f"linear_nohistory 0 0 {up}plane 0 NULL",
                  "fix grav all gravity 1.0 vector 0 " + ("-1 0" if planar else "0 -1"),
                  *integrators(scene)]
    # (thermo 0: the kinetic energy per particle, and the number of intact bonds,
    # at the start and end of each run only, to compare with ase_lsm's)
    bonds = " bonds" if scene in LATTICES or scene in BPM else ""
    # (thermo_style first: it resets the thermo_modify settings before it)
    dim = 2 if scene == "tri2d" or scene in PLANAR else 3
    lines += balance_fix(balance, dim, ranks)
    lines += ["thermo_style custom step ke" + bonds, common[2], common[3],
              "thermo_modify format float %.17g", "thermo 0", f"run {WARMUP}",
              f"run {steps}"]
    return "\n".join(lines) + "\n"


def run_lammps(scene, steps, size=None, workdir=None, ranks=1, speed=None,
               timeout=3600, balance=None):
    """Particle-steps per second of LAMMPS on a scene (on ``ranks`` MPI ranks), or
    None without LAMMPS. A job over ``timeout`` seconds is killed (an error)."""
    found = find_lammps()
    if found is None:
        return None
    cmd, env = found
    if ranks > 1:
        cmd = [_mpiexec(), "-n", str(ranks)] + cmd
        env = mpi_env(env, ranks)
    atoms, dt, _ = build(scene, size, speed)
    atoms.get_forces()           # bonded scenes: the bond table to hand over
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        data = os.path.join(tmp, "scene.data")
        write_data(data, scene, atoms)
        inp = os.path.join(tmp, "in.scene")
        with open(inp, "w") as fh:
            fh.write(lammps_input(scene, data, steps, dt,
                                  balance if ranks > 1 else None, ranks))
        proc = subprocess.run(cmd + ["-in", inp, "-log", os.path.join(tmp, "log"),
                                     "-screen", "none", "-nocite"],
                              capture_output=True, text=True, env=env, cwd=tmp,
                              timeout=timeout)
        log = open(os.path.join(tmp, "log")).read() if os.path.exists(
            os.path.join(tmp, "log")) else ""
    if proc.returncode != 0:
        raise RuntimeError(f"LAMMPS failed on {scene}:\n{proc.stdout[-2000:]}"
                           f"{proc.stderr[-2000:]}{log[-2000:]}")
    loops = re.findall(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps "
                       r"with (\d+) atoms", log)
    wall, procs, nsteps, natoms = loops[-1]
    wall, nsteps, natoms = float(wall), int(nsteps), int(natoms)
    # the thermo line of the last step: "step ke [bonds]" (ke per particle in lj
    # units, the number of intact bonds)
    last = log[:log.rindex("Loop time of")].rstrip().splitlines()[-1].split()
    t = atoms.calc.bonds
    broken = len(t) - int(last[2]) if len(last) > 2 else None
    return {"n": natoms, "steps": nsteps, "wall": wall,
            "pss": natoms * nsteps / wall, "procs": int(procs), "ke": float(last[1]),
            "broken": broken}


# --------------------------------------------------------------------- MPI
def _mpiexec():
    exe = shutil.which("mpiexec", path=os.path.dirname(sys.executable) + os.pathsep
                       + os.environ.get("PATH", ""))
    if exe is None:
        raise RuntimeError("--ranks needs mpiexec (the mpich wheel installs it next "
                           "to python)")
    return exe


def run_mpi_code(code, ranks, tag, what, timeout=3600, one_core=False):
    """Run the Python ``code`` on ``ranks`` MPI ranks (the benchmarks' MPI
    environment, :func:`ase_lsm.parallel.bench.mpi_env`) and return the JSON of
    the one stdout line starting with ``tag`` (rank 0 prints it); ``what`` names
    the job in the error raised when it fails. ``one_core``: every rank on one
    core (``taskset``, the first this process may run on; MPICH's heavy yield), so
    that their CPU times are measured on the same core."""
    import json
    cmd = [_mpiexec(), "-n", str(ranks), sys.executable, "-c", code]
    env = mpi_env(os.environ, ranks)
    if one_core:
        cmd = ["taskset", "-c", str(min(os.sched_getaffinity(0)))] + cmd
        env["MPIR_CVAR_ENABLE_HEAVY_YIELD"] = "1"
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                          env=env)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith(tag + " ")]
    if proc.returncode != 0 or len(lines) != 1:
        raise RuntimeError(f"{what} on {ranks} ranks failed:\n"
                           f"{proc.stdout[-2000:]}{proc.stderr[-3000:]}")
    return json.loads(lines[0].split(" ", 1)[1])


def run_ase_lsm_mpi(scene, steps, ranks, size=None, speed=None, timeout=3600,
                    balance="work"):
    """Particle-steps per second of ase_lsm on ``ranks`` MPI ranks (spatial
    decomposition, ``ase_lsm.parallel.distribute``), timed like :func:`run_ase_lsm`
    (:data:`WARMUP` warm-up steps; barriers around the timed steps)."""
    code = ("from ase_lsm.bench.lammps import _mpi_worker; "
            f"_mpi_worker({scene!r}, {int(steps)}, {size!r}, {speed!r}, {balance!r})")
    return run_mpi_code(code, ranks, "MPIRESULT", f"ase_lsm on {scene}", timeout)


def timed_run(dyn, steps, comm, warmup=WARMUP):
    """Seconds of ``steps`` steps of ``dyn`` on every rank of ``comm``, after
    ``warmup`` steps, between barriers (collective)."""
    dyn.run(warmup)
    comm.Barrier()
    t0 = time.perf_counter()
    dyn.run(steps)
    comm.Barrier()
    return time.perf_counter() - t0


def _mpi_worker(scene, steps, size=None, speed=None, balance="work"):
    """One rank of :func:`run_ase_lsm_mpi`: every rank builds the scene, keeps its
    part and runs it; rank 0 prints the figures."""
    import json
    import ase_lsm as lsm
    from ase_lsm.parallel import distribute, world
    comm = world()
    cls = {"lsm": lsm.md.LSMVerlet, "rot": lsm.md.RotationalVerlet}
    # numba loads a kernel from its cache when it is first called (a few ms each),
    # and the first migration with traffic calls half a dozen for the first time
    # (rows taken and sent, contacts re-attached): a throwaway run of the scene
    # first loads them outside the timed steps, as LAMMPS' code is compiled ahead
    warm, dt, kind = build(scene, size, speed)
    warm = distribute(warm, comm=comm, balance=balance)
    warm.calc = calculator(scene)
    cls[kind](warm, timestep=dt).run(WARMUP + PRELOAD)
    del warm
    atoms, dt, kind = build(scene, size, speed)
    n = len(atoms)
    atoms = distribute(atoms, comm=comm, balance=balance)
    atoms.calc = calculator(scene)
    atoms.get_forces()
    wall = timed_run(cls[kind](atoms, timestep=dt), steps, comm)
    owned = comm.gather(len(atoms), root=0)      # (a rank's atoms: the ones it owns)
    ke = atoms.get_kinetic_energy()     # (collective: the whole system's)
    broken = _broken(atoms.calc)         # (the whole system's count)
    if comm.Get_rank() == 0:
        print("MPIRESULT " + json.dumps({"n": n, "steps": steps, "wall": wall,
                                          "pss": n * steps / wall,
                                          "procs": comm.Get_size(),
                                          "per_rank": owned, "ke": ke / n,
                                          "rebalances": atoms.calc.nrebalances,
                                          "broken": broken}),
              flush=True)


# --------------------------------------------------------------------- command
def median_run(runs):
    """The run of median wall time (the lower middle one of an even count)."""
    return sorted(runs, key=lambda r: r["wall"])[(len(runs) - 1) // 2]


def paired_ratios(runs, lmps):
    """Throughput ratios of the runs against LAMMPS' run of the same round: the
    median, and the range over rounds when there are several."""
    return median_range(r["pss"] / l["pss"] for r, l in zip(runs, lmps))


def kinetic(r, lmp=None):
    """The kinetic energy per particle at the end of a run, and its relative
    difference from LAMMPS' (``lmp``) in brackets; "-" for the floor rows."""
    if r.get("ke") is None:
        return "-"
    if lmp is None or not lmp.get("ke"):
        return f"{r['ke']:.6g}"
    return f"{r['ke']:.6g} ({abs(r['ke'] - lmp['ke']) / lmp['ke']:.1e})"


def table(rows, version):
    out = ["| scene | N | steps | code | driver | wall [s] | particle-steps/s "
           "| ase_lsm / LAMMPS | E_kin / N at the end | bonds broken |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        broken = "-" if r.get("broken") is None else r["broken"]
        out.append(f"| {SCENES[r['scene']]} | {r['n']} | {r['steps']} | {r['code']} "
                   f"| {r['driver']} | {r['wall']:.2f} | {r['pss']:.3g} | "
                   f"{r['ratio']} | {r['ke']} | {broken} |")
    return "\n".join(out)


def announce():
    """Print which LAMMPS is compared (or that none is), compile ase_lsm's kernels;
    returns the LAMMPS version or None."""
    version = lammps_version()
    print(f"LAMMPS: {version or 'not found (pip install lammps) - ase_lsm only'}",
          flush=True)
    from .throughput import warm
    warm()
    return version


def run(args):
    version = announce()
    rows = []
    ranks = getattr(args, "ranks", 1)
    rounds = max(1, getattr(args, "rounds", 1))
    balance = getattr(args, "balance", "work")
    balance = None if balance == "none" else balance
    on = f", {ranks} ranks" if ranks > 1 else ""
    for scene in args.scenes:
        steps = args.steps or DEFAULT_STEPS[scene]
        drivers = (["lsm", "ase", "floor"] if scene in LATTICES
                   and ranks == 1 else [None])
        name = {"ase": "ASE VelocityVerlet", "lsm": "LSMVerlet",
                "floor": "ASE VelocityVerlet, free forces (floor)",
                None: ("RotationalVerlet" if scene in ROTATING
                       else "LSMVerlet") + on}
        runs = {drv: [] for drv in drivers}
        lmps = []
        for k in range(rounds):
            # a round runs both codes back to back; the order alternates between
            # rounds, so that neither always runs first on a shared machine
            jobs = ["lammps"] * bool(version) + drivers
            for job in (jobs if k % 2 == 0 else jobs[::-1]):
                if job == "lammps":
                    lmps.append(run_lammps(scene, steps, ranks=ranks,
                                           balance=balance))
                else:
                    runs[job].append(run_ase_lsm(scene, steps, job) if ranks == 1
                                     else run_ase_lsm_mpi(scene, steps, ranks,
                                                          balance=balance))
            for drv in drivers:
                r = runs[drv][-1]
                ratio = f"{r['pss'] / lmps[-1]['pss']:.2f}" if lmps else "-"
                print(f"{scene:9s} round {k + 1}/{rounds} {name[drv]:18s} N={r['n']} "
                      f"{r['pss']:.3g} particle-steps/s  ratio {ratio}", flush=True)
            if lmps:
                print(f"{scene:9s} round {k + 1}/{rounds} LAMMPS N={lmps[-1]['n']} "
                      f"{lmps[-1]['pss']:.3g} particle-steps/s", flush=True)
        for drv in drivers:
            ratio = paired_ratios(runs[drv], lmps) if lmps else "-"
            code = "ASE alone" if drv == "floor" else "ase_lsm"
            r = median_run(runs[drv])
            ke = "-" if drv == "floor" else kinetic(r, median_run(lmps) if lmps
                                                    else None)
            rows.append(dict(r, scene=scene, code=code, driver=name[drv],
                             ratio=ratio, ke=ke))
        if lmps:
            drv = "fix " + " + ".join(f.split(" all ", 1)[1]
                                      for f in integrators(scene)) + on
            r = median_run(lmps)
            rows.append(dict(r, scene=scene, code=f"LAMMPS {version}", driver=drv,
                             ratio="1", ke=kinetic(r)))
    tab = table(rows, version)
    print()
    print(tab)
    if args.out:
        from .report import machine_line, write_section
        cmd = "python -m ase_lsm.bench lammps" + (f" --steps {args.steps}"
                                                  if args.steps else "") + (
            f" --ranks {ranks} --balance {balance or 'none'}" if ranks > 1 else "") \
            + f" --rounds {rounds}"
        title = "## ase_lsm against LAMMPS" + (f" on {ranks} MPI ranks" if ranks > 1
                                                else "")
        section = "lammps" if ranks == 1 else f"lammps-{ranks}ranks"
        text = (title + "\n\n" + machine_line(cmd) +
                " Scenes and LAMMPS styles: `ase_lsm/bench/lammps.py`." + (
                    " Both codes on the same number of MPI ranks, the same whole "
                    "scene (strong scaling); ase_lsm decomposes space with "
                    "`ase_lsm.parallel.distribute`; load balancing "
                    + (f"`balance={balance!r}` in ase_lsm and LAMMPS' "
                       f"`{balance_fix(balance, 3, ranks)[0].replace(' xyz', ' <a>')}`"
                       if balance else "off in both codes") + "."
                    if ranks > 1 else "")
                + (f" {rounds} rounds per scene, both codes back to back in each "
                   "(the order alternating); wall time and throughput of the median "
                   "run, ratio: the median of the rounds' ratios (their range in "
                   "brackets)." if rounds > 1 else "")
                + "\n\n" + tab)
        write_section(args.out, section, text)
        print(f"wrote section '{section}' of {args.out}")
    return 0


def add_parser(sub):
    p = sub.add_parser("lammps", help="lattices, grains and bonded packings in "
                       "ase_lsm and LAMMPS")
    p.add_argument("--steps", type=int, default=None,
                   help="steps per scene (default: " + ", ".join(
                       f"{k} {v}" for k, v in DEFAULT_STEPS.items()) + ")")
    p.add_argument("--scenes", nargs="+", default=list(SCENES), choices=list(SCENES))
    p.add_argument("--rounds", type=int, default=3,
                   help="rounds per scene (default 3): each runs both codes back to "
                   "back; the table gives the median run and the median and range "
                   "of the rounds' ratios (a shared machine varies between runs)")
    p.add_argument("--ranks", type=int, default=1,
                   help="run both codes on this many MPI ranks (mpiexec; ase_lsm "
                   "with LSMVerlet/RotationalVerlet only)")
    p.add_argument("--balance", default="work",
                   choices=["count", "work", "time", "none"],
                   help="with --ranks: load balancing in both codes (ase_lsm's "
                   "distribute(balance=...), LAMMPS' fix balance shift; 'work': "
                   "ase_lsm weights by interactions, LAMMPS by count; 'time' by "
                   "measured time). Default 'work'")
    p.add_argument("--out", default=None,
                   help="write the table into this markdown file's 'lammps' section "
                   "('lammps-<N>ranks' with --ranks N)")
    p.set_defaults(func=run)


if __name__ == "__main__":
    sys.exit(run(__import__("argparse").Namespace(scenes=list(SCENES), steps=None,
                                                  out=None, ranks=1, rounds=3)))
