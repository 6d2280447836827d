"""The contract every effect keeps, checked over the effect registry.

Each effect provides ``example()`` (a small scene); adding it is all a new effect needs
to be covered here (LAMMPS ``test_bond_style.cpp``, MDAnalysis test mixins). The
expected values are properties, not numbers: forces are minus the gradient of the
energy (central differences), internal forces sum to zero, nothing depends on where
the scene sits, a saved and loaded state continues bit for bit, ``peek`` leaves no
trace, the Gershgorin stiffness bounds the exact Hessian, and two MPI ranks give the
serial forces by global id.
"""
import copy
import sys

import numpy as np
import pytest

import ase_lsm as lsm
from ase_lsm.effects.base import Effect
from ase_lsm.stability import numerical_hessian
from mpi_helpers import run_mpi


def _concrete():
    out = []
    for name, cls in sorted(Effect.registry.items()):
        if not cls.__module__.startswith("ase_lsm."):
            continue          # user plugins defined by other tests
        try:
            cls.example()
        except NotImplementedError:
            continue
        out.append(cls)
    return out


EFFECTS = _concrete()
IDS = [c.__name__ for c in EFFECTS]


def test_every_listed_effect_has_an_example():
    # Given the effects exported by ase_lsm.effects, Then each is in the suite
    exported = {getattr(lsm.effects, n) for n in lsm.effects.__all__ if n != "Effect"}
    assert exported <= set(EFFECTS), exported - set(EFFECTS)


def scene(cls, seed=3, momenta=0.0):
    """The example, evaluated once (bonds made), then perturbed: forces nonzero."""
    atoms, effects = cls.example()
    atoms.calc = lsm.LatticeSolid(effects)
    atoms.get_forces()
    rng = np.random.default_rng(seed)
    x = atoms.positions + rng.normal(scale=0.02, size=(len(atoms), 3))
    atoms.positions = x
    if "lsm_quat" in atoms.arrays:
        q = atoms.arrays["lsm_quat"] + rng.normal(scale=0.02, size=(len(atoms), 4))
        atoms.arrays["lsm_quat"][:] = q / np.linalg.norm(q, axis=1)[:, None]
    if momenta:
        atoms.set_momenta(rng.normal(scale=momenta, size=(len(atoms), 3)))
        if "lsm_omega" in atoms.arrays:
            atoms.arrays["lsm_omega"][:] = rng.normal(scale=momenta,
                                                      size=(len(atoms), 3))
    return atoms


def dynamics(atoms):
    calc = atoms.calc
    cls = lsm.md.RotationalVerlet if calc.scene.rotational else lsm.md.LSMVerlet
    dt = calc.critical_timestep(atoms)
    return cls(atoms, timestep=0.2 * dt if np.isfinite(dt) else 0.05, guard=False)


def energy(atoms, x):
    x0 = atoms.positions.copy()
    atoms.positions = x
    try:
        return atoms.calc.peek(atoms, ["energy"])["energy"]
    finally:
        atoms.positions = x0


@pytest.mark.parametrize("cls", EFFECTS, ids=IDS)
def test_forces_are_minus_the_energy_gradient(cls):
    # Given a perturbed example with history frozen at its committed state (fresh
    # contacts: the incremental shear springs are zero, so the forces are conservative)
    atoms = scene(cls)
    f = atoms.get_forces()
    x0 = atoms.positions.copy()
    h = 1e-6
    num = np.zeros_like(f)
    for a in range(len(atoms)):
        for c in range(3):
            xp, xm = x0.copy(), x0.copy()
            xp[a, c] += h
            xm[a, c] -= h
            num[a, c] = -(energy(atoms, xp) - energy(atoms, xm)) / (2 * h)
    # Then F = -dE/dx to the accuracy of central differences (O(h^2) ~ 1e-12 relative,
    # rounding 1e-16 E / h ~ 1e-9)
    scale = max(np.abs(f).max(), 1e-3)
    assert np.abs(f - num).max() < 1e-6 * scale


@pytest.mark.parametrize("cls", EFFECTS, ids=IDS)
def test_internal_forces_conserve_momentum(cls):
    atoms = scene(cls)
    calc = atoms.calc
    f = atoms.get_forces()
    total = f.sum(axis=0)
    scale = max(np.abs(f).sum(), 1e-12)
    kind = cls.kind if hasattr(cls, "kind") else ""
    if kind in ("bond", "pair", "integrator"):
        # Newton's third law: pair forces cancel; with rotation, so do the moments
        assert np.abs(total).max() < 1e-13 * scale
        if calc.scene.rotational:
            tq = calc.get_torques(atoms)
            lz = tq.sum(axis=0) + np.cross(atoms.positions, f).sum(axis=0)
            assert np.abs(lz).max() < 1e-12 * (scale + np.abs(tq).sum())
    elif kind == "wall":
        # the particles' forces are the reaction of the wall's force on them
        w = next(iter(calc.walls.values()))
        assert np.abs(total + w.force).max() < 1e-13 * scale
    else:
        # body forces: the applied total (m g or F on each selected particle)
        eff = calc.scene.effects[0]
        acc, use_mass = eff.acceleration()
        sel = lsm.effects.selection.mask_of(eff.tags, atoms.get_tags())
        w = atoms.get_masses()[sel].sum() if use_mass else sel.sum()
        assert np.allclose(total, w * acc, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("cls", EFFECTS, ids=IDS)
def test_forces_do_not_depend_on_where_the_scene_sits(cls):
    atoms = scene(cls)
    f0 = atoms.get_forces().copy()
    shift = np.array([0.37, -0.21, 0.13])
    atoms.positions = atoms.positions + shift
    for w in atoms.calc.walls.values():
        w.move_by(shift)
    f1 = atoms.get_forces()
    assert np.abs(f1 - f0).max() < 1e-12 * max(np.abs(f0).max(), 1e-3)


def _copy_atoms(atoms):
    b = atoms.copy()
    b.calc = None
    return b


def _saved_run(cls):
    """A run of the effect's scene with history (20 steps with motion): (atoms,
    dynamics, its state_dict)."""
    atoms = scene(cls, momenta=0.05)
    dyn = dynamics(atoms)
    dyn.run(20)
    return atoms, dyn, atoms.calc.state_dict()


@pytest.mark.parametrize("cls", EFFECTS, ids=IDS)
def test_saved_state_continues_bit_for_bit(cls):
    # Given a run with history (20 steps with motion)
    atoms, dyn, d = _saved_run(cls)
    # When its state is loaded into a fresh calculator on a copy of the atoms
    b = _copy_atoms(atoms)
    _, effects = cls.example()
    b.calc = lsm.LatticeSolid(effects)
    b.calc.load_state_dict(d, b)
    # Then the forces are identical, and so is the continued trajectory
    assert np.array_equal(b.calc.force_buffer, atoms.calc.force_buffer)
    dyn2 = type(dyn)(b, timestep=dyn.dt, guard=False)
    dyn.run(20)
    dyn2.run(20)
    assert np.array_equal(b.positions, atoms.positions)
    assert np.array_equal(b.get_momenta(), atoms.get_momenta())
    _same_state(b.calc.state_dict(), atoms.calc.state_dict())


@pytest.mark.parametrize("cls", EFFECTS, ids=IDS)
def test_a_loaded_state_is_not_changed_by_the_run_after_it(cls):
    # Given a saved state, and a copy of it made before it is loaded
    atoms, dyn, d = _saved_run(cls)
    before = copy.deepcopy(d)
    # When it is loaded and the run goes on from it
    atoms.calc.load_state_dict(d, atoms)
    dyn.run(20)
    # Then the state is as it was saved: it may be loaded again (a sweep of loadings
    # from one state) and give the same run; a runtime keeps no view of it that it
    # writes into
    _same_state(d, before)


def _same_state(a, b):
    if isinstance(a, dict):
        assert set(a) == set(b)
        for k in a:
            _same_state(a[k], b[k])
    elif isinstance(a, list):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            _same_state(x, y)
    elif isinstance(a, np.ndarray):
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
    else:
        assert a == b or (a != a and b != b)


@pytest.mark.parametrize("cls", EFFECTS, ids=IDS)
def test_peek_leaves_no_trace(cls):
    # Given two identical runs
    runs = []
    for _ in range(2):
        atoms = scene(cls, momenta=0.05)
        dyn = dynamics(atoms)
        dyn.run(10)
        runs.append((atoms, dyn))
    (a, da), (b, db) = runs
    # When one of them is peeked at, at other positions, between two runs
    before = a.calc.state_dict()
    x0 = a.positions.copy()
    a.positions = x0 + 0.01
    a.calc.peek(a, ["energy", "forces", "energies"])
    a.positions = x0
    a.calc.peek(a, ["energies", "stress"] if a.cell.volume > 0 else ["energies"])
    # Then its state is unchanged and it continues exactly as the other
    _same_state(a.calc.state_dict(), before)
    da.run(10)
    db.run(10)
    assert np.array_equal(a.positions, b.positions)
    _same_state(a.calc.state_dict(), b.calc.state_dict())


@pytest.mark.parametrize("cls", EFFECTS, ids=IDS)
def test_stiffness_bounds_the_exact_hessian(cls):
    # Given the perturbed example, its Hessian by central differences of the forces
    atoms = scene(cls)
    H = numerical_hessian(atoms, h=1e-6)
    s = 1.0 / np.sqrt(np.repeat(atoms.get_masses(), 3))
    lam = np.linalg.eigvalsh(s[:, None] * H * s[None, :]).max()
    # Then the Gershgorin bound is not below omega_max^2 (the provable bound)
    dt = atoms.calc.critical_timestep(atoms)
    bound = (2.0 / dt) ** 2 if np.isfinite(dt) else 0.0
    assert lam <= bound * (1 + 1e-6) + 1e-9


MPI_SCRIPT = r"""
import sys, numpy as np
import ase_lsm as lsm
from ase_lsm.effects.base import Effect
from ase_lsm.parallel import distribute, gather_atoms
from mpi4py import MPI
comm = MPI.COMM_WORLD
names = sys.argv[1].split(",")
worst = {}
for name in names:
    cls = Effect.registry[name]
    atoms, effects = cls.example()
    disp = np.random.default_rng(3).normal(scale=0.02, size=(len(atoms), 3))
    ids = atoms.arrays["lsm_id"].copy()
    b = atoms.copy()
    atoms.calc = lsm.LatticeSolid(effects)
    atoms.get_forces()                      # bonds, held particles made here
    atoms.positions = atoms.positions + disp
    serial = atoms.get_forces().copy()
    pb = distribute(b, comm, grid=(2, 1, 1))
    pb.calc = lsm.LatticeSolid(effects)
    pb.get_forces()                         # the same state, made on two ranks
    local = np.searchsorted(ids, pb.arrays["lsm_id"])
    pb.positions = pb.positions + disp[local]
    f = pb.get_forces()
    got = comm.gather((pb.arrays["lsm_id"].copy(), f.copy()))
    if comm.rank == 0:
        gid = np.concatenate([g[0] for g in got])
        gf = np.concatenate([g[1] for g in got])
        order = np.argsort(gid)
        assert np.array_equal(gid[order], np.sort(ids))
        ref = serial[np.argsort(ids)]
        worst[name] = float(np.abs(gf[order] - ref).max() / max(np.abs(ref).max(), 1e-3))
if comm.rank == 0:
    print("WORST", worst)
"""


@pytest.mark.mpi
def test_two_ranks_give_the_serial_forces_by_global_id(tmp_path):
    script = tmp_path / "contract_mpi.py"
    script.write_text(MPI_SCRIPT)
    names = ",".join(IDS)
    proc = run_mpi([sys.executable, script, names], n=2, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("WORST"))
    worst = eval(line[6:])
    assert set(worst) == set(IDS)
    # pair sums may be ordered differently on a rank (its own row order): round-off
    assert max(worst.values()) < 1e-13, worst


@pytest.mark.parametrize("cls", EFFECTS, ids=IDS)
def test_per_particle_stresses_sum_to_the_global_stress(cls):
    atoms = scene(cls)
    atoms.cell = [12.0, 12.0, 12.0]           # a volume for the stresses
    s = atoms.get_stresses()
    g = atoms.get_stress()
    assert s.shape == (len(atoms), 6)
    assert np.abs(s.sum(axis=0) - g).max() <= 1e-13 * max(np.abs(g).max(), 1e-300) \
        + 1e-18
