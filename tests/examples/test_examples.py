"""The examples' smoke modes run and give the physics they advertise (numbers)."""
import importlib.util
import os

import numpy as np
import pytest

HERE = os.path.dirname(__file__)


def load(name):
    path = os.path.join(HERE, "..", "..", "examples", f"{name}.py")
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_uniaxial_compression_regular_lattice_modulus_and_failure(tmp_path):
    mod = load("uniaxial_compression")
    r = mod.run("regular", 2, smoke=True, out=str(tmp_path / "c.png"), quiet=True)
    # 2D triangular lattice theory E = 2k/sqrt(3) = 1.1547 (lsm-physics.md 4.1);
    # measured 1.031 in smoke mode (12 x 24 sample: free edges and wall springs in
    # series make it softer), 1.077 for the full 20 x 40 sample
    assert r["E"] == pytest.approx(r["theory"]["E"], rel=0.15)
    assert r["E"] < r["theory"]["E"]
    # it fails: a peak, then broken bonds (measured peak at strain 0.020, 29% broken)
    assert 0.01 < r["strain_at_peak"] < 0.03
    assert r["broken_fraction"] > 0.1
    assert os.path.getsize(tmp_path / "c.png") > 10_000


def test_gouge_shear_friction_and_energy_budget(tmp_path):
    mod = load("gouge_shear")
    r = mod.run(smoke=True, out=str(tmp_path / "g.png"), quiet=True)
    # grain mu_p = 0.3: Latham, Abe & Mora (2005) report E[mu] ~ 0.6 for
    # non-rotational 2D gouge; measured 0.52 (smoke) and 0.56 (full run)
    assert 0.4 < r["mu_mean"] < 0.75
    assert r["events"] >= 3                    # stick-slip: measured 10 drops > 0.1
    b, b0 = r["budget"], r["budget_start"]
    work = b["wall_work"] - b0["wall_work"]
    assert work > 0.1
    assert abs(b["total"] - b0["total"]) < 1e-3 * work   # measured 1.8e-4 x work


ROCK = os.path.join(HERE, "..", "..", "examples", "rock_compression_3d.py")


def test_rock_compression_3d_smoke_fails_the_sample_and_writes_every_file(tmp_path):
    import csv

    import gsd.hoomd
    import h5py
    from ase_lsm.io import read_pvd
    mod = load("rock_compression_3d")
    r = mod.run(smoke=True, out=str(tmp_path), quiet=True)
    # a failing sample (measured: 236 particles, 783 bonds; peak 0.0172 at strain
    # 0.033, then softening; 229 bonds broken: 91 in tension, 138 in shear)
    assert r["n"] == 236 and r["n_bonds"] == 783
    assert 0.01 < r["peak"] < 0.03 and 0.015 < r["strain_at_peak"] < 0.045
    assert r["stress"][-1] < 0.9 * r["peak"]
    assert 0.15 < r["broken_fraction"] < 0.5
    assert np.all(np.diff(r["n_broken_per_frame"]) >= 0)
    # bending and torsion are unlimited: only tension and shear can break a bond
    assert r["modes"]["torsion"] == r["modes"]["bending"] == 0
    assert r["modes"]["tension"] > 0 and r["modes"]["shear"] > 0
    assert sum(r["modes"].values()) == r["n_broken"]
    # every file, with the frames asked for
    with h5py.File(tmp_path / "rock.h5md") as f:
        assert f["particles/trajectory/position/value"].shape == (41, 236, 3)
        steps = f["particles/trajectory/position/step"][()]
        fz = f["observables/wall_z+/force/value"][:, 2]
    with gsd.hoomd.open(tmp_path / "rock.gsd") as g:
        assert len(g) == 21 and g[-1].bonds.N == 783 - r["n_broken"]
    assert len(read_pvd(tmp_path / "rock.pvd")) == 11
    # the wall log and the trajectory agree on the top wall's force at each frame
    with open(tmp_path / "rock_walls.csv") as fd:
        rows = [row for row in csv.DictReader(fd) if row["wall"] == "z+"]
    assert [int(row["step"]) for row in rows] == steps.tolist()
    assert np.array_equal([float(row["fz"]) for row in rows], fz)
    assert os.path.getsize(tmp_path / "rock_compression.png") > 20_000
    # stock MDAnalysis (no ase_lsm import, no argument) opens the 3D rotational file:
    # frames 50 steps of 0.05 apart, the walls in ts.data
    import subprocess
    import sys
    code = ("import sys, MDAnalysis as mda; u = mda.Universe(sys.argv[1]); "
            "u.trajectory[-1]; d = u.trajectory.ts.data; "
            "print(u.trajectory.n_frames, u.trajectory.dt, d['wall_z+/force'][2], "
            "d['lsm/bond_load'].shape[0])")
    p = subprocess.run([sys.executable, "-W", "ignore", "-c", code,
                        str(tmp_path / "rock.h5md")], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    nf, dt, f_top, nb = p.stdout.split()
    assert (int(nf), float(dt), int(nb)) == (41, 2.5, 783)
    assert float(f_top) == fz[-1]


def _datasets(path):
    import h5py
    out = {}
    with h5py.File(path) as f:
        f.visititems(lambda n, o: out.__setitem__(n, o[()])
                     if isinstance(o, h5py.Dataset) else None)
    return out


@pytest.mark.mpi
def test_rock_compression_3d_same_script_two_ranks_writes_the_same_files(tmp_path):
    import subprocess
    import sys

    import gsd.hoomd
    import meshio
    from ase_lsm.io import read_pvd
    from ase_lsm.io.fields import read_wall_log
    serial, two = tmp_path / "serial", tmp_path / "two"
    # Given the example run unchanged, serially and under mpiexec -n 2
    env = dict(os.environ, NUMBA_NUM_THREADS="1", MPIR_CVAR_ENABLE_HEAVY_YIELD="1")
    mpiexec = os.path.join(os.path.dirname(sys.executable), "mpiexec")
    for cmd, out in (([sys.executable], serial),
                     ([mpiexec, "-n", "2", sys.executable], two)):
        p = subprocess.run(["timeout", "300", *cmd, ROCK, "--smoke", "--out", str(out)],
                           capture_output=True, text=True, env=env)
        assert p.returncode == 0, p.stderr[-3000:]
    assert "on 2 rank(s)" in p.stdout
    # Then the H5MD files hold the same datasets: ids, bonds, bond states, break
    # steps and modes, events' steps and ids, steps and times exactly; floats to
    # rounding (forces and wall forces are summed over ranks in another order;
    # measured max difference 2.5e-12 over 2000 steps)
    s, m = _datasets(serial / "rock.h5md"), _datasets(two / "rock.h5md")
    assert set(s) == set(m)
    for k in s:
        assert s[k].shape == m[k].shape, k
        if s[k].dtype.kind in "biuS" or k.endswith(("/step", "/time")):
            assert np.array_equal(s[k], m[k]), k
        else:
            assert np.allclose(s[k], m[k], rtol=0, atol=1e-9), k
    # the wall logs, the GSD frames and the VTK frames too
    ws = read_wall_log(serial / "rock_walls.csv")
    wm = read_wall_log(two / "rock_walls.csv")
    for lab in ws:
        assert np.array_equal(ws[lab]["step"], wm[lab]["step"])
        for col in ("z", "fz", "work"):
            assert np.allclose(ws[lab][col], wm[lab][col], rtol=0, atol=1e-9)
    with gsd.hoomd.open(serial / "rock.gsd") as a, \
            gsd.hoomd.open(two / "rock.gsd") as b:
        assert len(a) == len(b) == 21
        for fa, fb in zip(a, b):
            assert fa.configuration.step == fb.configuration.step
            assert np.array_equal(fa.bonds.group, fb.bonds.group)
            assert np.array_equal(fa.log["particles/lsm_id"],
                                  fb.log["particles/lsm_id"])
            assert np.allclose(fa.particles.position, fb.particles.position,
                               rtol=3e-7, atol=1e-9)         # float32: 1 ulp
    ps, pm = read_pvd(serial / "rock.pvd"), read_pvd(two / "rock.pvd")
    assert [t for t, _ in ps] == [t for t, _ in pm]
    for (_, fs), (_, fm) in zip(ps, pm):
        ms, mm = meshio.read(fs), meshio.read(fm)
        assert np.allclose(ms.points, mm.points, rtol=0, atol=1e-9)
        assert np.array_equal(ms.cells[-1].data, mm.cells[-1].data)
        assert np.array_equal(ms.point_data["id"], mm.point_data["id"])
