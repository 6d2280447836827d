"""Communicator helpers: the one place (with the rest of ``ase_lsm.parallel``) that
imports mpi4py.

* ``world()`` is ``MPI.COMM_WORLD``; a serial run is simply a communicator of size 1,
  so no separate serial stand-in is needed (mpi4py runs without ``mpiexec``).
* ``install_abort_hook(comm)``: an uncaught exception on any rank prints its traceback
  (prefixed with the rank) and calls ``comm.Abort(1)``, so the other ranks, which may be
  blocked in a collective, do not hang (asap3 and ``python -m mpi4py`` do the same).
* Reductions use the uppercase buffer calls only: the lowercase pickle collectives hold
  the GIL while blocked (ecosystem-notes 2), which defeats timeouts.
* ``ASE_PARALLEL_WORLD_HOOK`` lets ASE's ``ase.parallel.world`` use the same
  communicator: ``export ASE_PARALLEL_WORLD_HOOK=ase_lsm.parallel.comm``.
"""
import sys
import time
import traceback

import numpy as np
from mpi4py import MPI

_hooked = set()


def world():
    return MPI.COMM_WORLD


def install_abort_hook(comm=None):
    """Make an uncaught exception on this rank abort the whole MPI job (idempotent)."""
    comm = world() if comm is None else comm
    if comm.Get_size() == 1 or id(comm) in _hooked:
        return
    _hooked.add(id(comm))
    previous = sys.excepthook
    rank, size = comm.Get_rank(), comm.Get_size()

    def abort_on_error(etype, value, tb):
        try:
            lines = traceback.format_exception(etype, value, tb)
            sys.stderr.write("".join(f"[rank {rank}/{size}] {ln}" for ln in
                                     "".join(lines).splitlines(True)))
            sys.stderr.write(f"[rank {rank}/{size}] aborting the MPI job "
                             "(an exception on one rank would hang the others)\n")
            sys.stderr.flush()
            sys.stdout.flush()
        except Exception:   # pragma: no cover - the abort matters more than the message
            previous(etype, value, tb)
        finally:
            # give the launcher's output forwarding a moment to drain this rank's
            # message: MPI_Abort tears the job down at once (seen losing stderr)
            time.sleep(0.5)
            comm.Abort(1)

    sys.excepthook = abort_on_error


def allreduce(comm, values, op="sum"):
    """Elementwise reduction of a small float64 vector over all ranks (uppercase)."""
    v = np.ascontiguousarray(values, dtype=np.float64)
    out = np.empty_like(v)
    mpi_op = {"sum": MPI.SUM, "max": MPI.MAX, "min": MPI.MIN}[op]
    comm.Allreduce(v, out, op=mpi_op)
    return out


def allreduce_scalar(comm, value, op="sum"):
    return float(allreduce(comm, [value], op)[0])


def any_rank(comm, flag):
    """True on every rank if ``flag`` is true on any rank."""
    return allreduce_scalar(comm, 1.0 if flag else 0.0, "max") > 0.0


def ASE_PARALLEL_WORLD_HOOK():
    """``ase.parallel.world`` hook (set ASE_PARALLEL_WORLD_HOOK=ase_lsm.parallel.comm)."""
    from ase.parallel import MPI4PY
    return MPI4PY(world())
