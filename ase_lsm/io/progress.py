"""Progress of long runs: a log line (or a tqdm bar) with steps/s and ETA; an observer.

Off unless attached, and silent on every rank but 0 under MPI::

    dyn.attach(Progress(total=100000, comm=comm), interval=1000)
"""
import sys
import time

from ._gather import is_root


def _fmt_seconds(s):
    if s != s or s == float("inf"):
        return "?"
    s = int(round(s))
    h, r = divmod(s, 3600)
    m, s = divmod(r, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class Progress:
    """Report progress of ``dyn.run(total)``.

    Parameters
    ----------
    total : int
        Steps of the run (for the percentage and the ETA).
    dyn : ase.md.MolecularDynamics, optional
        Read ``dyn.nsteps``; without it, each call counts ``interval`` steps.
    interval : int
        Steps between calls (must match ``dyn.attach(..., interval=)`` when ``dyn``
        is not given).
    stream : file-like
        Where log lines go (default ``sys.stderr``).
    bar : bool
        Use a tqdm progress bar instead of log lines.
    comm : mpi4py communicator, optional
        Only rank 0 reports. Default: the communicator of ``dyn.atoms``
        (``ParallelAtoms.comm`` after ``distribute``).
    clock : callable
        Seconds as float (``time.perf_counter``); replace it in tests.

    Each line reads ``step 5000/100000 (5.0%)  1234.5 steps/s  ETA 1:17``.
    """

    #: it changes nothing (it reads): after it the next step compares no arrays
    #: (``ase_lsm.md.verlet.declared_changes``)
    changes = ()

    def __init__(self, total, dyn=None, interval=1, stream=None, bar=False,
                 comm=None, clock=time.perf_counter):
        self.total = int(total)
        self.dyn = dyn
        self.interval = int(interval)
        self.stream = sys.stderr if stream is None else stream
        if comm is None and dyn is not None:
            comm = getattr(getattr(dyn, "atoms", None), "comm", None)
        self.enabled = is_root(comm)
        self.clock = clock
        self._t0 = None
        self._s0 = None
        self._calls = 0
        self._bar = None
        if bar and self.enabled:
            from tqdm.auto import tqdm
            self._bar = tqdm(total=self.total, unit="step", file=self.stream)

    def _step(self):
        if self.dyn is not None:
            return self.dyn.nsteps
        return self._calls * self.interval

    def __call__(self):
        if not self.enabled:
            return
        now = self.clock()
        step = self._step()
        self._calls += 1
        if self._t0 is None:
            self._t0, self._s0 = now, step
            if self._bar is not None:
                self._bar.update(step)
            return
        done = step - self._s0
        dt = now - self._t0
        rate = done / dt if dt > 0 else float("inf")
        left = max(self.total - step, 0)
        eta = left / rate if rate > 0 else float("inf")
        if self._bar is not None:
            self._bar.update(step - self._bar.n)
            if step >= self.total:
                self._bar.close()
            return
        pct = 100.0 * step / self.total if self.total else 100.0
        self.stream.write(f"step {step}/{self.total} ({pct:.1f}%)  "
                          f"{rate:.1f} steps/s  ETA {_fmt_seconds(eta)}\n")
        self.stream.flush()
        self.last = {"step": step, "rate": rate, "eta": eta}
