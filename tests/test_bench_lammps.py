"""The LAMMPS side of ``python -m ase_lsm.bench lammps`` (lammps is optional).

The input generator is checked without LAMMPS (every scene's script names the styles
docs/benchmarks.md states, and the data file holds the scene's particles, bonds and
velocities); a tiny job runs only where a LAMMPS executable is found.
"""
import numpy as np
import pytest

from ase_lsm.bench import lammps as bl


@pytest.mark.parametrize("scene,size", [("tri2d", 6), ("fcc3d", 2), ("granular", 3),
                                        ("rotating", 3)])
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
    else:
        assert f"gran/hooke/history {bl.KN}" in script and "newton off" in script
        assert ("nve/sphere" in script) == (scene == "rotating")
        rows = np.loadtxt(text.split("Atoms # sphere\n\n")[1].split("\n\n")[0]
                          .splitlines())
        # diameter and density reproduce the ase_lsm masses: m = rho pi/6 d^3
        np.testing.assert_allclose(rows[:, 3] * np.pi / 6 * rows[:, 2] ** 3,
                                   atoms.get_masses(), rtol=1e-14)


@pytest.mark.parametrize("scene,size", [("tri2d", 6), ("granular", 3)])
def test_tiny_lammps_job_runs(scene, size):
    if bl.find_lammps() is None:
        pytest.skip("no LAMMPS executable (pip install lammps, or lmp on PATH): the "
                    "LAMMPS comparison is optional")
    r = bl.run_lammps(scene, 5, size=size)
    atoms, _, _ = bl.build(scene, size)
    assert r["n"] == len(atoms) and r["steps"] == 5 and r["procs"] == 1
    assert r["wall"] > 0 and np.isfinite(r["pss"])


@pytest.mark.mpi
@pytest.mark.parametrize("scene,size", [("tri2d", 16), ("granular", 6)])
def test_mpi_worker_reports_the_whole_scene(scene, size):
    # the ase_lsm side of `--ranks 2`: every rank builds the scene, keeps its part,
    # runs it; rank 0 prints the figures of the whole system
    import json
    import sys
    from mpi_helpers import mpi_env, run_mpi
    code = ("from ase_lsm.bench.lammps import _mpi_worker; "
            f"_mpi_worker({scene!r}, 5, {size})")
    p = run_mpi([sys.executable, "-c", code], n=2, timeout=200, env=mpi_env(False))
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("MPIRESULT ")]
    assert p.returncode == 0 and len(lines) == 1, (p.stdout[-2000:], p.stderr[-3000:])
    r = json.loads(lines[0].split(" ", 1)[1])
    atoms, _, _ = bl.build(scene, size)
    assert r["procs"] == 2 and r["steps"] == 5 and r["n"] == len(atoms)
    assert r["wall"] > 0 and r["pss"] == pytest.approx(r["n"] * 5 / r["wall"])
