"""The LAMMPS side of ``python -m ase_lsm.bench lammps`` (lammps is optional).

The input generator is checked without LAMMPS (every scene's script names the styles
docs/benchmarks.md states, and the data file holds the scene's particles, bonds and
velocities); the jobs that run LAMMPS need its executable, and fail where the
lammps wheel is installed without one (``need_lammps``).
"""
import importlib.util

import numpy as np
import pytest

from ase_lsm.bench import lammps as bl


def need_lammps():
    """Skip where LAMMPS is absent (it is optional), but fail where the ``lammps``
    wheel is installed (CI installs it, ``.[test]``) and no executable is found:
    the comparison must not vanish from CI unnoticed."""
    if bl.find_lammps() is not None:
        return
    if importlib.util.find_spec("lammps") is not None:
        pytest.fail("the lammps package is installed but find_lammps() found no "
                    "executable")
    pytest.skip("no LAMMPS executable (pip install lammps, or lmp on PATH): the "
                "LAMMPS comparison is optional")


@pytest.mark.parametrize("scene,size", [("tri2d", 6), ("fcc3d", 2), ("granular", 3),
                                        ("rotating", 3), ("hertz", 3), ("poly", 7),
                                        ("poly_rot", 7), ("poly2d", 30),
                                        ("poly2d_rot", 30), ("bpm", 7),
                                        ("bpm_rot", 7), ("bpm_break", 7)])
def test_input_and_data_describe_the_scene(scene, size, tmp_path):
    atoms, dt, _ = bl.build(scene, size)
    atoms.get_forces()
    data = tmp_path / "scene.data"
    bl.write_data(str(data), scene, atoms)
    text = data.read_text()
    n = len(atoms)
    assert f"\n{n} atoms\n" in text
    script = bl.lammps_input(scene, str(data), 10, dt)
    assert f"read_data {data}" in script and script.rstrip().endswith("run 10")
    assert f"timestep {dt}" in script
    if scene in ("tri2d", "fcc3d"):
        nb = len(atoms.calc.bonds)
        # triangular 6 x 6 free edges: (nx-1) ny + (2 nx - 1)(ny - 1) = 30 + 55;
        # FCC 2^3 cells: the calculator's bond table, whatever its count
        if scene == "tri2d":
            assert nb == 85
        assert f"\n{nb} bonds\n" in text
        # ase_lsm energy k/2 (r - r0)^2 = LAMMPS K (r - r0)^2 with K = k / 2
        assert "bond_style harmonic" in script and "bond_coeff 1 0.5 1.0" in script
        assert ("fix 2 all enforce2d" in script) == (scene == "tri2d")
        bonds = np.loadtxt(text.split("Bonds\n\n")[1].splitlines(), dtype=int)
        assert np.array_equal(bonds[:, 2] - 1, atoms.calc.bonds.i)
    elif scene in bl.BPM:
        t = atoms.calc.bonds
        assert len(t) > 2 * n and f"\n{len(t)} bonds\n" in text
        bonds = np.loadtxt(text.split("Bonds\n\n")[1].splitlines(), dtype=int)
        assert np.array_equal(bonds[:, 2:] - 1, np.column_stack([t.i, t.j]))
        # the same stiffness, strength and contact law in both codes
        rot = scene in ("bpm_rot", "bpm_break")
        s = 3.0 if scene == "bpm_break" else 1000.0
        style = ("bpm/rotational smooth no\nbond_coeff 1 1000.0 400.0 50.0 50.0 "
                 f"{s} {s} {s} {s} 0 0 0 0" if rot else
                 "bpm/spring smooth no\nbond_coeff 1 1000.0 0.5 0")
        assert f"bond_style {style}\n" in script
        if rot:
            b = atoms.calc.runtimes[0].effect
            assert (b.fn_max, b.fs_max, b.mt_max, b.mb_max) == (s, s, s, s)
        # LAMMPS reports its intact bonds: the broken ones are counted from them
        assert "thermo_style custom step ke bonds" in script
        assert "gran/hooke/history 1000.0 400.0 0 0 0.6 0" in script
        assert "special_bonds lj 0.0 1.0 1.0" in script and "boundary p p p" in script
        assert ("nve/bpm/sphere" in script) == rot
        assert ("lsm_quat" in atoms.arrays) == rot
        speed = atoms.get_velocities().std()
        assert (0.08 < speed < 0.12) if scene == "bpm_break" else (
            0.008 < speed < 0.012)
        rows = np.loadtxt(text.split("Atoms # bpm/sphere\n\n")[1].split("\n\n")[0]
                          .splitlines())
        np.testing.assert_allclose(rows[:, 4] * np.pi / 6 * rows[:, 3] ** 3,
                                   atoms.get_masses(), rtol=1e-14)
        np.testing.assert_array_equal(rows[:, 5:], atoms.positions)
    else:
        rotating = scene in ("rotating", "poly_rot", "poly2d_rot")
        assert "newton off" in script
        if scene == "hertz":
            # E, no normal damping, nu; Mindlin's stiffness from them (NULL), no
            # tangential damping, mu; the history a force, as HertzMindlin's
            assert ("pair_style granular\npair_coeff * * hertz/material 25000.0 0.0 "
                    "0.25 tangential mindlin/force NULL 0.0 0.5\n") in script
            law = atoms.calc.runtimes[0].effect
            assert (law.E, law.nu, law.mu_s, law.mu_d) == (25000.0, 0.25, 0.5, 0.5)
        else:
            assert f"gran/hooke/history {bl.KN}" in script
        assert ("nve/sphere" in script) == rotating
        assert ("lsm_quat" in atoms.arrays) == rotating
        planar = scene.startswith("poly2d")
        assert ("dimension 2" in script) == planar
        assert ("fix 2 all enforce2d" in script) == planar
        # gravity and floor along -y in 2D, -z in 3D, as the ase_lsm scene's
        assert ("yplane 0 NULL" in script and "vector 0 -1 0" in script) == planar
        assert ("zplane 0 NULL" in script and "vector 0 0 -1" in script) != planar
        # discs: LAMMPS' moment of inertia m r^2 / 2, as ase_lsm's in 2D
        assert ("nve/sphere disc" in script) == (scene == "poly2d_rot")
        if planar:
            assert atoms.info["lsm_dim"] == 2 and "-0.5 0.5 zlo zhi" in text
            v = atoms.get_velocities()
            assert np.all(v[:, 2] == 0.0) and 0.4 < v[:, :2].std() < 0.6
        rows = np.loadtxt(text.split("Atoms # sphere\n\n")[1].split("\n\n")[0]
                          .splitlines())
        # diameter and density reproduce the ase_lsm masses: m = rho pi/6 d^3
        np.testing.assert_allclose(rows[:, 3] * np.pi / 6 * rows[:, 2] ** 3,
                                   atoms.get_masses(), rtol=1e-14)


@pytest.mark.parametrize("scene,size", [("tri2d", 6), ("granular", 3)])
def test_tiny_lammps_job_runs(scene, size):
    need_lammps()
    r = bl.run_lammps(scene, 5, size=size)
    atoms, _, _ = bl.build(scene, size)
    assert r["n"] == len(atoms) and r["steps"] == 5 and r["procs"] == 1
    assert r["wall"] > 0 and np.isfinite(r["pss"])


@pytest.mark.parametrize("scene,size,rtol", [
    # the same law (harmonic bonds, bpm/spring without damping and smoothing):
    # round-off of another summation order only (measured 5e-14 and 8e-14)
    ("tri2d", 16, 1e-12), ("bpm", 10, 1e-12),
    # LAMMPS' bpm/rotational takes shear, bending and twist from the particles'
    # relative rotation (Wang 2009), ase_lsm's RotationalBond from body-frame
    # vectors (Wang et al. 2006): the same to first order in the deformation;
    # measured 3.0e-6 apart here (1.5e-6 at the benchmark's 51,992 particles)
    ("bpm_rot", 10, 3e-5),
    # Hertz normal force and an incremental Mindlin spring in both codes; LAMMPS
    # credits a new contact's spring with the last step's tangential displacement,
    # ase_lsm (as ESyS-Particle) starts it at zero (docs/benchmarks.md): measured
    # 3.2e-4 apart here (the linear law's grid, `granular`, 9.4e-3)
    ("hertz", 6, 3e-3),
    # the 2D discs (masses pi r^2 through LAMMPS' density, disc inertia m r^2 / 2,
    # gravity and floor along y), colliding: the same new-contact convention;
    # measured 1.7e-3 and 1.3e-3 apart
    ("poly2d", 30, 2e-2), ("poly2d_rot", 30, 2e-2)])
def test_lammps_simulates_the_same_scene(scene, size, rtol):
    # 20 + 40 steps of the same scene in both codes end with the same kinetic
    # energy per particle: the benchmark compares like with like (LAMMPS is an
    # independent code; its figure is read from its thermo output)
    need_lammps()
    ours = bl.run_ase_lsm(scene, 40, size=size)
    theirs = bl.run_lammps(scene, 40, size=size)
    assert ours["n"] == theirs["n"] and ours["ke"] > 1e-6
    assert ours["ke"] == pytest.approx(theirs["ke"], rel=rtol, abs=0)
    assert ours["broken"] == theirs["broken"] and ours["broken"] in (0, None)


def test_lammps_breaks_as_many_rotational_bonds():
    # the breaking rock: both codes break a bond when max(Fn, 0)/Fn0 + Fs/Fs0 +
    # Mt/Mt0 + Mb/Mb0 reaches 1, from loads that agree to first order (see
    # bpm_rot above); a cascade amplifies the difference. Measured: 447 and 436
    # of 2,373 bonds broken after 20 + 40 steps (2.5%; 1,312 and 1,282 of the
    # 6,233 at size 14, 2.3%), kinetic energies 4.6% apart
    need_lammps()
    ours = bl.run_ase_lsm("bpm_break", 40, size=10)
    theirs = bl.run_lammps("bpm_break", 40, size=10)
    atoms, _, _ = bl.build("bpm_break", 10)
    atoms.get_forces()
    nb = len(atoms.calc.bonds)
    assert ours["broken"] > 0.15 * nb and theirs["broken"] > 0.15 * nb
    assert ours["broken"] == pytest.approx(theirs["broken"], rel=0.05)


@pytest.mark.mpi
@pytest.mark.parametrize("scene,size,balance", [("tri2d", 16, "count"),
                                                ("granular", 6, "time"),
                                                ("bpm_break", 10, None)])
def test_mpi_worker_reports_the_whole_scene(scene, size, balance):
    # the ase_lsm side of `--ranks 2`: every rank builds the scene, keeps its part,
    # runs it; rank 0 prints the figures of the whole system
    import json
    import sys
    from mpi_helpers import mpi_env, run_mpi
    code = ("from ase_lsm.bench.lammps import _mpi_worker; "
            f"_mpi_worker({scene!r}, 5, {size}, None, {balance!r})")
    p = run_mpi([sys.executable, "-c", code], n=2, timeout=200, env=mpi_env(False))
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("MPIRESULT ")]
    assert p.returncode == 0 and len(lines) == 1, (p.stdout[-2000:], p.stderr[-3000:])
    r = json.loads(lines[0].split(" ", 1)[1])
    atoms, _, _ = bl.build(scene, size)
    assert r["procs"] == 2 and r["steps"] == 5 and r["n"] == len(atoms)
    assert r["wall"] > 0 and r["pss"] == pytest.approx(r["n"] * 5 / r["wall"])
    # the particles each rank owns, together the whole scene
    assert len(r["per_rank"]) == 2 and sum(r["per_rank"]) == r["n"]
    assert min(r["per_rank"]) > 0
    assert r["rebalances"] == 0       # (5 steps: fewer than BALANCE_EVERY)
    # the kinetic energy of the whole system, as the serial run's (MPI = serial by
    # id; the sum over ranks in another order: round-off)
    serial = bl.run_ase_lsm(scene, 5, size=size)
    assert r["ke"] == pytest.approx(serial["ke"], rel=1e-12, abs=0)
    # and the bonds broken, the whole system's (bpm_break: breaking from the start)
    assert r["broken"] == serial["broken"]
    if scene == "bpm_break":
        assert serial["broken"] > 100


@pytest.mark.mpi
def test_weak_round_runs_both_problems():
    # one round of `bench weak` on a tiny lattice: the serial problem is one rank's,
    # the parallel one that repeated along x, split evenly
    from ase_lsm.bench.weak import efficiency, one_round
    # (each MPI job under a timeout: a deadlock fails the test)
    got = one_round("tri2d", 2, 3, 0.03, bl.find_lammps() is not None, cells=(12, 8),
                    timeout=200)
    for code, (s, p) in got.items():
        assert s["n"] == 96 and p["n"] == 192, code
        assert np.isfinite(efficiency(s, p, 2)) and efficiency(s, p, 2) > 0
    assert got["ase_lsm"][1]["per_rank"] == [96, 96]


def test_weak_host_ceiling_runs_independent_serial_copies_at_once():
    # E_host: the serial job as 2 processes started together, each on the whole
    # serial problem; their mean throughput over the lone run's
    from ase_lsm.bench.weak import concurrent_copies, host_efficiency, table
    copies = concurrent_copies("ase_lsm", "tri2d", 3, (12, 8), 0.03, 2, timeout=300)
    assert [c["n"] for c in copies] == [96, 96] and all(c["pss"] > 0 for c in copies)
    # the copies' mean over the lone runs' before and after them, averaged
    assert host_efficiency([{"pss": 1.0}, {"pss": 3.0}], [{"pss": 2.0},
                                                          {"pss": 1.0}]) == 0.75
    row = dict(scene="tri2d", round=1, code="ase_lsm", serial={"n": 96, "pss": 2.0},
               parallel={"n": 192, "pss": 3.0}, E=0.75, rel="-", E_host=0.8)
    assert table([row], 2).splitlines()[-1].endswith("| 0.75 | - | 0.80 | 0.94 |")


def test_scene_sizes_per_axis_and_speed():
    # bench weak repeats one rank's problem along x: cells per axis, and the issue's
    # moving particles (thermal speed 0.03 instead of 0.002)
    atoms, _, _ = bl.build("tri2d", (8, 4), speed=0.03)
    assert len(atoms) == 32
    slow, _, _ = bl.build("tri2d", (8, 4))
    v, v0 = atoms.get_velocities(), slow.get_velocities()
    # the same normal draws, scaled: 0.03 / 0.002 = 15
    np.testing.assert_allclose(v[:, :2], 15.0 * v0[:, :2], rtol=1e-12)
    assert np.all(v[:, 2] == 0.0)
    fcc, _, _ = bl.build("fcc3d", (2, 1, 1))
    assert len(fcc) == len(bl.build("fcc3d", 1)[0]) * 2
    with pytest.raises(ValueError, match="cell counts"):
        bl.build("tri2d", (4, 4, 4))
    from ase_lsm.bench.weak import problem
    assert problem((256, 256), 2) == (512, 256)
    assert problem((29, 29, 29), 3) == (87, 29, 29)


def test_floor_driver_integrates_with_fixed_forces():
    # "ASE alone": ASE VelocityVerlet with forces that cost nothing; the particles
    # still move (x += dt p / m + ...), so the row times a real step of ASE's
    atoms, dt, _ = bl.build("tri2d", 6)
    r = bl.run_ase_lsm("tri2d", 4, driver="floor", size=6)
    assert r["n"] == len(atoms) and r["steps"] == 4 and np.isfinite(r["pss"])
    from ase.md.verlet import VelocityVerlet
    atoms.get_forces()
    f = atoms.get_forces()
    x0 = atoms.positions.copy()
    p0 = atoms.get_momenta()
    atoms.calc = bl.FixedForces(f)
    VelocityVerlet(atoms, timestep=dt).run(1)
    np.testing.assert_allclose(atoms.positions,
                               x0 + dt * (p0 + 0.5 * dt * f) / atoms.get_masses()[:, None],
                               rtol=0, atol=1e-15)


def test_rounds_pair_each_run_with_lammps_of_its_round():
    # three rounds whose ratios against their own LAMMPS run are 1.2, 0.9 and 1.0:
    # the median 1.00 with the range 0.90-1.20 (the numbers are made up here)
    runs = [{"wall": 1.0, "pss": 12.0}, {"wall": 3.0, "pss": 9.0},
            {"wall": 2.0, "pss": 10.0}]
    lmps = [{"wall": 1.0, "pss": 10.0}, {"wall": 1.0, "pss": 10.0},
            {"wall": 1.0, "pss": 10.0}]
    assert bl.paired_ratios(runs, lmps) == "1.00 (0.90-1.20)"
    assert bl.paired_ratios(runs[:1], lmps[:1]) == "1.20"
    assert bl.median_run(runs)["wall"] == 2.0
    assert bl.median_run(runs[:2])["wall"] == 1.0     # the lower middle of two


def test_balance_is_the_same_in_both_codes_and_absent_when_off():
    # --balance: LAMMPS' fix balance with ase_lsm's threshold and interval
    from ase_lsm.parallel.decomposition import BALANCE_EVERY, BALANCE_THRESHOLD
    t = bl.lammps_input("poly2d_rot", "scene.data", 10, 0.01, balance="time")
    line = [ln for ln in t.splitlines() if ln.startswith("fix bal")]
    # on 2 ranks max / min > t (ase_lsm's trigger) is max / mean > 2t / (1 + t)
    lt = f"{2 * BALANCE_THRESHOLD / (1 + BALANCE_THRESHOLD):.6g}"
    assert line == [f"fix bal all balance {BALANCE_EVERY} {lt} shift "
                    f"xy 10 {lt} weight time 1.0"]
    assert t.index("fix bal") < t.index("run ")
    c = bl.lammps_input("granular", "scene.data", 10, 0.01, balance="count")
    assert "shift xyz 10" in c and "weight" not in c
    # ase_lsm's "work" against LAMMPS' count (its cost follows its neighbour count)
    assert bl.lammps_input("granular", "scene.data", 10, 0.01, balance="work") == c
    assert "fix bal" not in bl.lammps_input("granular", "scene.data", 10, 0.01)
