"""MPI runs of the parallel backend: serial-versus-parallel equivalence by global id.

Each test starts ``timeout 120 mpiexec -n 2 python tests/parallel/equivalence.py CASE``
(the venv's MPICH, through ``mpi_helpers.run_mpi``: its own process group, ended on
timeout) and asserts on its return code and its ``RESULT`` line; the script
itself compares forces (bit-identical), energy, stress (sums over ranks: 1e-12),
positions and momenta after a run, and the bond table (same broken bonds, same break
steps) with a serial run of the same system. The numba kernels are compiled serially
first, so that ranks never cold-compile concurrently.
"""
import json
import os
import subprocess
import sys

import pytest

from mpi_helpers import ROOT, mpi_env, run_mpi

HERE = os.path.dirname(os.path.abspath(__file__))
SCRIPT = os.path.join(HERE, "equivalence.py")


def run(args, n=2, timeout=120, heavy_yield=False):
    p = run_mpi([sys.executable, SCRIPT] + list(args), n=n, timeout=timeout,
                env=mpi_env(heavy_yield))
    return p, p.wall


@pytest.fixture(scope="module", autouse=True)
def warm_numba_cache():
    p = subprocess.run([sys.executable, SCRIPT, "warm"], capture_output=True,
                       text=True, env=mpi_env(False), cwd=ROOT, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]


def result_line(p, case):
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith(f"RESULT {case} ")]
    assert p.returncode == 0 and len(lines) == 1, (
        f"rc={p.returncode}\nstdout:\n{p.stdout[-2000:]}\nstderr:\n{p.stderr[-4000:]}")
    return lines[0]


@pytest.mark.mpi
@pytest.mark.parametrize("case", ["bonded2d", "bonded3d", "periodic3d", "repulsion",
                                  "periodic", "migration", "boundary_break",
                                  "friction", "damping", "on_boundary", "narrow"])
def test_two_ranks_match_serial_by_global_id(case):
    p, _ = run([case])
    line = result_line(p, case)
    fields = dict(kv.split("=", 1) for kv in line.split()[2:] if "=" in kv)
    assert float(fields["force_err"]) == 0.0
    if case in ("repulsion", "migration", "friction", "damping"):
        assert int(fields["migrated"]) > 0
    if case in ("periodic", "periodic3d", "boundary_break", "on_boundary"):
        assert int(fields["broken"]) > 0


@pytest.mark.mpi
@pytest.mark.parametrize("case", ["rot_boundary_break", "rot_migration", "rot_friction"])
def test_rotational_scenes_on_two_ranks_match_serial(case):
    # RotationalVerlet under MPI: ghosts carry orientations (refreshed with the
    # positions) and committed reference orientations; RotationalBond frames, loads
    # and energies travel with the bond rows. The script asserts first-evaluation and
    # last-step torques bit-identical, quaternions and omega after the run, the
    # broken-bond set and break steps, the global rotational kinetic energy
    p, _ = run([case], timeout=200)
    line = result_line(p, case)
    fields = dict(kv.split("=", 1) for kv in line.split()[2:] if "=" in kv)
    assert float(fields["force_err"]) == 0.0
    assert float(fields["torque_err"]) == 0.0
    assert float(fields["torque_err_last"]) == 0.0
    assert float(fields["quat_err"]) == 0.0 and float(fields["omega_err"]) == 0.0
    if case != "rot_friction":
        assert int(fields["broken"]) > 0
    if case != "rot_boundary_break":
        assert int(fields["migrated"]) > 0


@pytest.mark.mpi
def test_four_ranks_2d_grid_with_diagonal_neighbours_match_serial():
    p, _ = run(["grid2x2"], n=4, heavy_yield=True)
    line = result_line(p, "grid2x2")
    assert "grid=(2, 2, 1)" in line and "ranks=4" in line


@pytest.mark.mpi
def test_exception_on_one_rank_aborts_the_job_with_its_message():
    p, wall = run(["abort"], timeout=120)
    info = f"rc={p.returncode} wall={wall:.1f}s\nstdout:{p.stdout[-1000:]}\n" \
           f"stderr:{p.stderr[-3000:]}"
    assert p.returncode not in (0, 124), info      # aborted, not timed out
    assert "deliberate failure on rank 1" in p.stderr, info
    assert "NOT_ABORTED" not in p.stdout, info


@pytest.mark.mpi
def test_halo_wider_than_a_subdomain_is_refused():
    p, _ = run(["halo"], timeout=60)
    assert p.returncode not in (0, 124)
    assert "not smaller than the subdomain width" in p.stderr


@pytest.mark.mpi
def test_array_set_on_one_rank_only_is_refused():
    p, _ = run(["mismatch"], timeout=60)
    assert p.returncode not in (0, 124)
    assert "ranks hold different per-particle arrays" in p.stderr


@pytest.mark.mpi
@pytest.mark.parametrize("case", ["wall_compress", "wall_pull", "wall_pull_ase",
                                  "wall_servo"])
def test_walls_and_loaders_on_two_ranks_match_serial(case):
    # ElasticWall pushed by a WallMover; BondedWall dragged so that held particles
    # change rank; WallServo: the wall force is a global sum, so every rank moves the
    # wall identically (checked bitwise in the script) and as in serial
    p, _ = run([case], timeout=200)
    line = result_line(p, case)
    fields = dict(kv.split("=", 1) for kv in line.split()[2:] if "=" in kv)
    assert float(fields["force_err"]) == 0.0
    # (a servo moves its wall by the force summed over ranks: positions to rounding)
    assert float(fields["pos_err"]) <= 1e-9
    assert float(fields["wall_force_err"]) <= 1e-12
    assert float(fields["wall_work_err"]) <= 1e-12
    if case.startswith("wall_pull"):
        assert int(fields["moved_held"]) > 0
    if case == "wall_servo":
        lid = json.loads(fields["final_wall_force"])[1]
        assert lid[1] == pytest.approx(2.0, rel=0.05)   # F_n = -F . n, n = -y


@pytest.mark.mpi
def test_wall_moved_on_one_rank_only_is_refused():
    p, _ = run(["wall_mismatch"], timeout=60)
    assert p.returncode not in (0, 124)
    assert "is at different positions on different ranks" in p.stderr


@pytest.mark.mpi
def test_parallel_wave_example_prints_the_serial_wave_speeds(tmp_path):
    from ase_lsm.verification import wave_test
    out = tmp_path / "wave_parallel.png"
    p = run_mpi([sys.executable, os.path.join(ROOT, "examples", "parallel_wave.py"),
                 "--out", str(out)], n=2, timeout=200, env=mpi_env(False))
    assert p.returncode == 0, p.stderr[-3000:]
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("exact:")]
    assert len(line) == 1, p.stdout
    w = line[0].split()
    v_p, v_s = float(w[3]), float(w[6])
    serial = wave_test(n=64, dt=0.05, t_end=45.0)
    assert v_p == float(serial["v_p"]) and v_s == float(serial["v_s"])
    assert out.stat().st_size > 10000
    assert "on 2 ranks" in p.stdout


@pytest.mark.mpi
def test_unstable_run_is_stopped_on_every_rank_with_one_rescue_file(tmp_path):
    rescue = str(tmp_path / "rescue.h5")
    p, _ = run(["guard", rescue], timeout=120)
    line = result_line(p, "guard")
    assert "caught_on=2" in line and "n=128" in line
    assert os.listdir(tmp_path) == ["rescue.h5"]
