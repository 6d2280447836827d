"""Communicator helpers: the one place (with the rest of ``ase_lsm.parallel``) that
imports mpi4py.

* ``world()`` is ``MPI.COMM_WORLD``; a serial run is simply a communicator of size 1,
  so no separate serial stand-in is needed (mpi4py runs without ``mpiexec``).
* The abort hook, installed when this module is imported in a job of more than one
  rank (so from ``import ase_lsm.parallel`` on, before any ``distribute``): a rank that
  ends *abnormally* ends the whole job with ``MPI_Abort``, so the other ranks, which
  may be blocked in a collective, do not hang. Abnormal means an uncaught exception
  (traceback printed with a ``[rank r/n]`` prefix, exit code 1; 130 for Ctrl-C) or ``sys.exit(n)``,
  ``exit(n)``, ``quit(n)`` with ``n`` not 0 or None (exit code ``n``; a string
  argument is printed and gives 1), the same as ``python -m mpi4py`` does. Without it,
  MPICH's ``MPI_Finalize``, called by mpi4py at exit, waits for the other ranks
  forever. A rank that ends normally (end of script, ``sys.exit()``, ``sys.exit(0)``)
  does not abort: it finalizes, which waits for the other ranks; if they still wait in
  a collective for it, the job hangs (a collective called on some ranks only is a bug
  no exit hook can tell from a slower rank), so run jobs under ``timeout``. Not
  covered: ``raise SystemExit(n)`` written out (use ``sys.exit(n)``), ``os._exit(n)``
  (it skips MPI_Finalize; MPICH's launcher then ends the job itself with code ``n``),
  exceptions in threads, an ``sys.excepthook`` replaced after the import.
* Reductions use the uppercase buffer calls only: the lowercase pickle collectives hold
  the GIL while blocked (ecosystem-notes 2), which defeats timeouts.
* ``ASE_PARALLEL_WORLD_HOOK`` lets ASE's ``ase.parallel.world`` use the same
  communicator: ``export ASE_PARALLEL_WORLD_HOOK=ase_lsm.parallel.comm``.
"""
import builtins
import sys
import time
import traceback

import numpy as np
from mpi4py import MPI

_hook = {"installed": False}


def world():
    return MPI.COMM_WORLD


def _prefix(text):
    rank, size = world().Get_rank(), world().Get_size()
    return "".join(f"[rank {rank}/{size}] {ln}" for ln in text.splitlines(True))


def _mpi_running():
    return MPI.Is_initialized() and not MPI.Is_finalized()


def _abort(code, message):
    """Print ``message`` (rank-prefixed) on stderr and end the whole job with ``code``."""
    try:
        sys.stdout.flush()
        sys.stderr.write(_prefix(message))
        sys.stderr.write(_prefix("aborting the MPI job (the other ranks would wait "
                                 "for this one forever)\n"))
        sys.stderr.flush()
    finally:
        # give the launcher's output forwarding a moment to drain this rank's
        # message: MPI_Abort tears the job down at once (seen losing stderr)
        time.sleep(0.5)
        world().Abort(code)


class RankExit(SystemExit):
    """The SystemExit that ``sys.exit``, ``exit`` and ``quit`` raise under MPI.

    It behaves as SystemExit everywhere (``except SystemExit`` catches it, ``.code``
    is the status). The one difference: when the interpreter itself reads ``.code``
    to end the process (an exit nobody caught: no Python frame is left on the stack),
    a non-zero status aborts the MPI job instead of entering MPI_Finalize.
    """

    @property
    def code(self):
        code = SystemExit.code.__get__(self, SystemExit)
        if (sys._getframe(0).f_back is None and code not in (None, 0)
                and _mpi_running()):
            # the interpreter's top-level handler: this rank is leaving with `code`
            if isinstance(code, int):
                _abort(int(code) & 0xFF or 1,
                       f"sys.exit({code!r}): this rank ends with exit code {code}\n")
            else:                              # Python prints the object, exits 1
                _abort(1, f"{code}\nsys.exit({code!r}): this rank ends with exit "
                          "code 1\n")
        return code

    @code.setter
    def code(self, value):
        SystemExit.code.__set__(self, value)


def _sys_exit(status=None):
    """sys.exit under MPI (see :class:`RankExit`)."""
    raise RankExit(status)


class _Quitter:
    """``exit`` / ``quit`` of the interactive builtins, raising :class:`RankExit`."""

    def __init__(self, original):
        self._original = original

    def __repr__(self):
        return repr(self._original)

    def __call__(self, code=None):
        try:                                   # as site.Quitter does
            sys.stdin.close()
        except Exception:
            pass
        raise RankExit(code)


def install_abort_hook(comm=None):
    """Make this rank's abnormal end abort the whole MPI job (idempotent).

    Installed at import in a job of more than one rank; calling it again does nothing.
    ``comm``: the hook is installed only if its size is above 1; the job is always
    aborted on ``MPI.COMM_WORLD`` (one rank's failure leaves no sub-job to continue).
    """
    comm = world() if comm is None else comm
    if comm.Get_size() == 1 or _hook["installed"]:
        return
    _hook["installed"] = True
    previous = sys.excepthook

    def abort_on_error(etype, value, tb):
        if not _mpi_running():            # after MPI_Finalize nobody waits: plain exit
            previous(etype, value, tb)
            return
        try:
            text = "".join(traceback.format_exception(etype, value, tb))
        except Exception:   # pragma: no cover - the abort matters more than the message
            previous(etype, value, tb)
            text = f"{etype.__name__}\n"
        # Ctrl-C: 128 + SIGINT, as Python and ``python -m mpi4py`` report it
        _abort(130 if issubclass(etype, KeyboardInterrupt) else 1, text)

    sys.excepthook = abort_on_error
    sys.exit = _sys_exit
    for name in ("exit", "quit"):
        if hasattr(builtins, name):
            setattr(builtins, name, _Quitter(getattr(builtins, name)))


_OPS = {"sum": MPI.SUM, "max": MPI.MAX, "min": MPI.MIN}

#: seconds this process spent blocked in MPI (reductions, message waits): the
#: calculator's load balancing takes a rank's busy time as wall time minus this
WAITED = [0.0]


def wait_all(requests):
    """``MPI.Request.Waitall``, its time added to :data:`WAITED`."""
    t0 = time.perf_counter()
    MPI.Request.Waitall(requests)
    WAITED[0] += time.perf_counter() - t0


def allreduce(comm, values, op="sum"):
    """Elementwise reduction of a small float64 vector over all ranks (uppercase).
    On a single rank the reduction is the vector itself (no MPI call: ~10 us per
    step on the one-rank path)."""
    mpi_op = _OPS[op]
    if comm.Get_size() == 1:
        return np.array(values, dtype=np.float64)
    v = np.ascontiguousarray(values, dtype=np.float64)
    out = np.empty_like(v)
    t0 = time.perf_counter()
    comm.Allreduce(v, out, op=mpi_op)
    WAITED[0] += time.perf_counter() - t0
    return out


def reduce_to_root(comm, values):
    """Elementwise sum of a float64 vector onto rank 0 (None on the other ranks)."""
    v = np.ascontiguousarray(values, dtype=np.float64)
    if comm.Get_size() == 1:
        return v.copy()
    out = np.empty_like(v) if comm.Get_rank() == 0 else None
    comm.Reduce(v, out, op=MPI.SUM, root=0)
    return out


def broadcast(comm, obj):
    """Rank 0's ``obj`` on every rank (a small Python object)."""
    if comm.Get_size() == 1:
        return obj
    return comm.bcast(obj, root=0)


def allreduce_scalar(comm, value, op="sum"):
    return float(allreduce(comm, [value], op)[0])


def any_rank(comm, flag):
    """True on every rank if ``flag`` is true on any rank."""
    return allreduce_scalar(comm, 1.0 if flag else 0.0, "max") > 0.0


def ASE_PARALLEL_WORLD_HOOK():
    """``ase.parallel.world`` hook (set ASE_PARALLEL_WORLD_HOOK=ase_lsm.parallel.comm)."""
    from ase.parallel import MPI4PY
    return MPI4PY(world())


# under mpiexec: from the first ``import ase_lsm.parallel`` on, no rank's fault hangs
install_abort_hook(world())
