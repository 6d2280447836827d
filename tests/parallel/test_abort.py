"""No MPI job hangs on one rank's fault (issue 11, item 4).

Each test writes a small script into tmp_path and runs it with ``run_mpi`` (coreutils
``timeout`` around ``mpiexec -n 2``, its own process group, leftovers ended by pid).
Rank 1 fails in some way while rank 0 waits in a collective for it; the job must end
with rank 1's message on stderr and a non-zero exit code other than 124 (timeout),
within a few seconds of the failure. The failing rank prints ``FAILING_AT <time>``
just before it fails, so the delay is measured from the failure, not from the start
(imports and numba compilation vary with the machine's load).
"""
import re
import textwrap
import time

import numpy as np
import pytest

from mpi_helpers import run_mpi

PRELUDE = textwrap.dedent("""
    import sys
    import time
    import numpy as np
    import ase_lsm as lsm
    import ase_lsm.parallel                      # installs the abort hook
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    rank = comm.Get_rank()

    def failing_now():
        print(f"FAILING_AT {time.time()!r}", flush=True)

    def lattice():
        return lsm.lattice.triangular(16, 8)

    def effects():
        return [lsm.effects.ElasticBond(k=1.0, r_cut=1.05), lsm.effects.Repulsion(k=1.0)]
""")

CASES = {
    # a 2D rotating model whose orientation rank 1 tilts out of the plane between
    # runs: the parallel calculator validates orientations changed from outside (as
    # the serial one does), so rank 1 raises at the next step and the job ends
    "tilted_orientation": """
        atoms = lsm.lattice.triangular(16, 8)
        lsm.lattice.add_rotation(atoms)
        atoms = lsm.parallel.distribute(atoms)
        atoms.calc = lsm.LatticeSolid([lsm.effects.RotationalBond(
            kn=1.0, ks=0.5, kb=0.2, kt=0.1)])
        dyn = lsm.md.RotationalVerlet(atoms, timestep=0.05)
        dyn.run(3)
        if rank == 1:
            q = atoms.arrays["lsm_quat"].copy()
            q[0] = [np.cos(0.1), np.sin(0.1), 0.0, 0.0]
            atoms.arrays["lsm_quat"] = q
            failing_now()
        dyn.run(3)
        print("NOT_ABORTED", flush=True)
    """,
    # an exception on one rank before distribute(): rank 0 waits inside distribute
    "raise_before_distribute": """
        if rank == 1:
            failing_now()
            raise RuntimeError("deliberate failure on rank 1 before distribute")
        atoms = lsm.parallel.distribute(lattice())
        print("NOT_ABORTED", flush=True)
    """,
    # sys.exit(3) on one rank while the other evaluates (collective) forces
    "exit3_in_run": """
        atoms = lsm.parallel.distribute(lattice())
        atoms.calc = lsm.LatticeSolid(effects())
        if rank == 1:
            failing_now()
            sys.exit(3)
        atoms.get_forces()
        lsm.md.LSMVerlet(atoms, timestep=0.05).run(5)
        print("NOT_ABORTED", flush=True)
    """,
    # sys.exit with a message: Python prints it and exits 1
    "exit_message": """
        atoms = lsm.parallel.distribute(lattice())
        if rank == 1:
            failing_now()
            sys.exit("rank 1 gives up: input file unusable")
        comm.Barrier()
        print("NOT_ABORTED", flush=True)
    """,
    # the builtin exit(n) of scripts (site.Quitter) counts as sys.exit(n)
    "builtin_exit4": """
        if rank == 1:
            failing_now()
            exit(4)
        comm.Barrier()
        print("NOT_ABORTED", flush=True)
    """,
    # read_checkpoint that one rank cannot open: it raises there, rank 0 is inside
    # read_checkpoint's distribute() waiting for it
    "checkpoint_missing_on_one_rank": """
        good, missing = sys.argv[2], sys.argv[3]
        from ase_lsm.io import read_checkpoint
        path = good if rank == 0 else missing
        if rank == 1:
            failing_now()
        r = read_checkpoint(path, comm=comm)
        r.dynamics().run(5)
        print("NOT_ABORTED", flush=True)
    """,
    # a file one rank reads as garbage: LSMFileError naming the file
    "checkpoint_corrupt_on_one_rank": """
        good, corrupt = sys.argv[2], sys.argv[3]
        from ase_lsm.io import read_checkpoint
        if rank == 1:
            failing_now()
        r = read_checkpoint(good if rank == 0 else corrupt, comm=comm)
        r.dynamics().run(5)
        print("NOT_ABORTED", flush=True)
    """,
    # normal ends must not abort: sys.exit(0) on every rank after the work, and a
    # SystemExit that the script catches and survives
    "normal_ends": """
        atoms = lsm.parallel.distribute(lattice())
        atoms.calc = lsm.LatticeSolid(effects())
        if rank == 1:
            try:
                sys.exit(2)
            except SystemExit as err:
                assert err.code == 2
        try:
            exit(5)
        except SystemExit as err:
            assert err.code == 5
        e = atoms.get_potential_energy()
        sys.stdout.write(f"FINISHED {rank} {e!r}\\n")
        sys.stdout.flush()
        sys.exit(0)
    """,
    # after MPI_Finalize nobody can wait for anybody: a plain exit with the code
    "after_finalize": """
        MPI.Finalize()
        if rank == 1:
            sys.exit(7)
        print("RANK0_DONE", flush=True)
    """,
    # one rank leaves early with code 0 while the other waits in a collective: a
    # normal end cannot be told from a slow rank, so the job waits (documented);
    # the timeout ends it and nothing is left running
    "early_exit0": """
        if rank == 1:
            sys.exit(0)
        comm.Barrier()
        print("NOT_REACHED", flush=True)
    """,
}


def _script(tmp_path, case):
    path = tmp_path / f"{case}.py"
    path.write_text(PRELUDE + textwrap.dedent(CASES[case]))
    return path


def _run(tmp_path, case, *args, timeout=120):
    import sys
    p = run_mpi([sys.executable, _script(tmp_path, case), case] + list(args),
                n=2, timeout=timeout)
    end = time.time()
    info = (f"rc={p.returncode} wall={p.wall:.1f}s leftover={p.leftover}\n"
            f"stdout:\n{p.stdout[-1500:]}\nstderr:\n{p.stderr[-3000:]}")
    return p, end, info


def _assert_aborted(p, end, info, rc, message, within=5.0):
    assert p.returncode == rc, info            # the failing rank's code, not 124
    assert message in p.stderr, info
    assert "[rank 1/2]" in p.stderr, info
    assert "NOT_ABORTED" not in p.stdout, info
    fail_at = [float(t) for t in re.findall(r"FAILING_AT ([0-9.]+)", p.stdout)]
    assert len(fail_at) == 1, info
    assert end - fail_at[0] < within, info     # promptly, not at the timeout
    assert p.leftover == 0, info


@pytest.mark.mpi
@pytest.mark.parametrize("case, rc, message", [
    ("raise_before_distribute", 1,
     "RuntimeError: deliberate failure on rank 1 before distribute"),
    ("exit3_in_run", 3, "sys.exit(3): this rank ends with exit code 3"),
    ("exit_message", 1, "rank 1 gives up: input file unusable"),
    ("builtin_exit4", 4, "this rank ends with exit code 4"),
    ("tilted_orientation", 1, "turn out of its plane"),
])
def test_one_rank_failing_or_exiting_nonzero_ends_the_job_promptly(
        tmp_path, case, rc, message):
    p, end, info = _run(tmp_path, case)
    _assert_aborted(p, end, info, rc, message)


@pytest.fixture
def checkpoint(tmp_path):
    import ase_lsm as lsm
    from ase_lsm.io import write_checkpoint
    atoms = lsm.lattice.triangular(16, 8)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0, r_cut=1.05),
                                   lsm.effects.Repulsion(k=1.0)])
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.05)
    dyn.run(3)
    path = tmp_path / "good.h5"
    write_checkpoint(path, atoms, dyn=dyn)
    return path


@pytest.mark.mpi
def test_read_checkpoint_one_rank_cannot_open_ends_the_job(tmp_path, checkpoint):
    missing = tmp_path / "not_there.h5"
    p, end, info = _run(tmp_path, "checkpoint_missing_on_one_rank", checkpoint, missing)
    _assert_aborted(p, end, info, 1, "FileNotFoundError")
    assert "not_there.h5" in p.stderr, info


@pytest.mark.mpi
def test_read_checkpoint_corrupt_on_one_rank_ends_the_job(tmp_path, checkpoint):
    corrupt = tmp_path / "corrupt.h5"
    corrupt.write_bytes(b"this is not an HDF5 file\n" * 10)
    p, end, info = _run(tmp_path, "checkpoint_corrupt_on_one_rank", checkpoint, corrupt)
    _assert_aborted(p, end, info, 1, "LSMFileError")
    assert "corrupt.h5" in p.stderr, info


@pytest.mark.mpi
def test_normal_ends_and_caught_exits_do_not_abort(tmp_path):
    p, _, info = _run(tmp_path, "normal_ends")
    assert p.returncode == 0, info
    assert "aborting" not in p.stderr, info
    # (the launcher may join the two ranks' lines: parse by pattern, not by line)
    done = sorted(re.findall(r"FINISHED (\d) ([-+0-9.eE]+)", p.stdout))
    assert [r for r, _ in done] == ["0", "1"], info
    assert done[0][1] == done[1][1], info          # the global energy, on both ranks
    assert np.isfinite(float(done[0][1])), info


@pytest.mark.mpi
def test_early_exit0_on_one_rank_waits_for_the_timeout_and_leaves_nothing(tmp_path):
    # documented limit (docs/parallel.md): exit code 0 is a normal end, so this rank
    # enters MPI_Finalize, which waits for the others; the job's timeout ends it
    p, _, info = _run(tmp_path, "early_exit0", timeout=8)
    assert p.returncode == 124, info
    assert "NOT_REACHED" not in p.stdout, info
    assert p.wall < 8 + 15, info
    assert p.leftover == 0, info


@pytest.mark.mpi
def test_exit_after_mpi_finalize_is_a_plain_exit(tmp_path):
    p, _, info = _run(tmp_path, "after_finalize")
    assert p.returncode == 7, info
    assert "aborting" not in p.stderr and "MPI_Abort" not in p.stderr, info
    assert "RANK0_DONE" in p.stdout, info


@pytest.mark.mpi
def test_run_mpi_ends_its_own_group_and_ranks_when_the_job_outlives_it(tmp_path):
    # the helper's last resort (the launcher outliving its own `timeout`), forced by a
    # deadline of 4 s on a job that hangs: the group is killed, the ranks (each in a
    # session of its own) are ended by pid, no process of this job is left
    import os
    import sys
    script = _script(tmp_path, "early_exit0")
    p = run_mpi([sys.executable, script], n=2, timeout=60, grace=-56)
    info = f"rc={p.returncode} wall={p.wall:.1f}s\n{p.stderr[-2000:]}"
    assert p.returncode == 124 and "process group killed" in p.stderr, info
    assert p.wall < 20, info
    time.sleep(0.5)
    mine = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                if str(script).encode() in f.read():
                    with open(f"/proc/{pid}/stat") as g:
                        if g.read().rsplit(")", 1)[1].split()[0] not in "ZX":
                            mine.append(pid)
        except OSError:
            pass
    assert mine == [], info


def test_run_mpi_backstop_ends_a_recorded_process_by_pid_only():
    # a process in a session of its own (as MPICH starts ranks) is out of reach of a
    # group kill; the helper ends it by pid if pid and start time still match
    import subprocess
    import mpi_helpers
    p = subprocess.Popen(["sleep", "60"], start_new_session=True)
    try:
        seen = {p.pid: mpi_helpers._proc_table()[p.pid][1]}
        other = dict(seen)
        other[p.pid] += 1                     # same pid, other start time: not ours
        assert mpi_helpers._end_by_pid(other, settle=0.2) == 0 and p.poll() is None
        assert mpi_helpers._end_by_pid(seen, settle=0.2) == 1
        assert p.wait(5) == -9
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
