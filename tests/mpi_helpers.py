"""The one way tests start MPI jobs: ``run_mpi`` (used by every test that runs mpiexec).

    p = run_mpi([sys.executable, script, arg], n=2, timeout=120)
    assert p.returncode == 0, p.stderr

* The job is ``timeout T mpiexec -n N ...`` (coreutils ``timeout``: on expiry it sends
  SIGTERM to mpiexec, which ends its ranks, and exits 124), started in a new session
  (``start_new_session=True``), so it is a process group of its own.
* If it still runs ``grace`` seconds after ``T`` (the launcher itself stuck), that
  group is ended with ``os.killpg`` (SIGTERM, then SIGKILL).
* MPICH's launcher starts each rank in a session of its own, out of reach of a group
  kill; so while the job runs, the helper keeps the list of its descendants (pid and
  start time, from /proc) and, when the job has ended, ends by pid any of them still
  alive (``p.leftover`` counts them; 0 in a clean run). Nothing else on the machine is
  touched: no ``pkill`` by name.
* Also on KeyboardInterrupt or a pytest-timeout in the middle of a run.

The result is a ``subprocess.CompletedProcess`` with ``.wall`` (seconds) and
``.leftover``; ``.returncode`` is 124 if the job timed out.
"""
import os
import signal
import subprocess
import sys
import time

BIN = os.path.dirname(sys.executable)
MPIEXEC = os.path.join(BIN, "mpiexec")
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def mpi_env(heavy_yield=True, **extra):
    """Environment of an MPI test job: the venv's MPICH first, one numba thread."""
    env = dict(os.environ)
    env["PATH"] = BIN + os.pathsep + env.get("PATH", "")
    env["NUMBA_NUM_THREADS"] = "1"
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    env["MPIR_CVAR_ENABLE_HEAVY_YIELD"] = "1" if heavy_yield else "0"
    env.update(extra)
    return env


def _proc_table():
    """{pid: (ppid, start time)} of every live process (Linux /proc; {} elsewhere)."""
    table = {}
    try:
        names = os.listdir("/proc")
    except OSError:
        return table
    for name in names:
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat", "rb") as f:
                stat = f.read().decode("ascii", "replace")
        except OSError:
            continue
        rest = stat[stat.rfind(")") + 2:].split()    # after "pid (comm) "
        if not rest or rest[0] in ("Z", "X"):          # ended (a zombie not reaped)
            continue
        try:
            table[int(name)] = (int(rest[1]), int(rest[19]))
        except (IndexError, ValueError):
            continue
    return table


def _descendants(root):
    """{pid: start time} of every process below ``root``."""
    table = _proc_table()
    children = {}
    for pid, (ppid, _) in table.items():
        children.setdefault(ppid, []).append(pid)
    out, todo = {}, [root]
    while todo:
        for c in children.get(todo.pop(), ()):
            if c not in out:
                out[c] = table[c][1]
                todo.append(c)
    return out


def _alive(seen):
    table = _proc_table()
    return [pid for pid, start in seen.items()
            if pid in table and table[pid][1] == start]


def _end_by_pid(seen, settle=3.0):
    """SIGKILL the recorded processes (same pid and start time) still alive after
    ``settle`` seconds (a launcher ending its ranks takes a moment)."""
    t_end = time.perf_counter() + settle
    alive = _alive(seen)
    while alive and time.perf_counter() < t_end:
        time.sleep(0.1)
        alive = _alive(seen)
    ended = 0
    for pid in alive:
        try:
            os.kill(pid, signal.SIGKILL)
            ended += 1
        except ProcessLookupError:
            pass
    return ended


def _end_group(p):
    for sig, wait in ((signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
        try:
            os.killpg(p.pid, sig)
        except ProcessLookupError:
            return
        try:
            p.wait(wait)
            return
        except subprocess.TimeoutExpired:
            continue


def run_mpi(argv, n=2, timeout=120, env=None, cwd=ROOT, heavy_yield=True, grace=20.0,
            poll=0.5):
    """Run ``timeout T mpiexec -n N argv...`` as its own process group (see module)."""
    cmd = ["timeout", str(timeout), MPIEXEC, "-n", str(n)] + [str(a) for a in argv]
    env = mpi_env(heavy_yield) if env is None else env
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=env, cwd=cwd, start_new_session=True)
    seen, out, err, rc = {}, "", "", None
    deadline = t0 + timeout + grace
    try:
        while True:
            seen.update(_descendants(p.pid))
            try:
                out, err = p.communicate(timeout=poll)
                rc = p.returncode
                break
            except subprocess.TimeoutExpired:
                if time.perf_counter() > deadline:
                    _end_group(p)
                    out, err = p.communicate()
                    err += (f"\n[run_mpi: still running {timeout + grace:.0f} s after "
                            "start: process group killed]\n")
                    rc = 124
                    break
    finally:
        if p.poll() is None:                   # interrupted (KeyboardInterrupt, ...)
            _end_group(p)
        leftover = _end_by_pid(seen)
    res = subprocess.CompletedProcess(cmd, rc, out, err)
    res.wall = time.perf_counter() - t0
    res.leftover = leftover
    return res


def run_mpi_script(script, tag, n=2, timeout=200):
    """Run one of ``tests/parallel``'s MPI scripts on ``n`` ranks (after warming the
    numba cache serially, so that the ranks do not compile at once) and return its
    one ``RESULT <tag>`` line. The script asserts its figures before printing that
    line, so a clean exit with exactly one such line is the pass."""
    here = os.path.join(ROOT, "tests", "parallel")
    subprocess.run([sys.executable, os.path.join(here, "equivalence.py"), "warm"],
                   capture_output=True, text=True, env=mpi_env(False), cwd=ROOT,
                   timeout=300, check=True)
    p = run_mpi([sys.executable, os.path.join(here, script)], n=n, timeout=timeout,
                env=mpi_env(False))
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith(f"RESULT {tag}")]
    assert p.returncode == 0 and len(lines) == 1, (
        f"rc={p.returncode}\n{p.stdout[-2000:]}\n{p.stderr[-4000:]}")
    return lines[0]
