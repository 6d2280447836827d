"""Bond-break events: ``(step, id_i, id_j, position, length, energy)`` per broken bond.

The bond table keeps *when* each bond broke (``break_step``) but not *where* or how
much elastic energy was released; those need the positions of the step itself, so
:class:`BreakEventLog` is an observer to attach at ``interval=1`` (cost: one
``count_nonzero`` over the bond table per step, plus the new breaks).

With :class:`ase_lsm.md.LSMVerlet` the calculator commits a step's breaks before the
observers run, at the positions of that very evaluation, so the logged length is the
one that broke the bond. ``energy`` is the bond table's ``e_released``: the elastic
energy the bond handed over as the integrator sees it (docs/physics.md), the terms
whose sum is ``calc.energy_released``. Under plain ASE ``VelocityVerlet`` breaks are
committed one force call later, so positions are those one step after the break.
"""
import warnings

import numpy as np

from ..kernels.bond_loop import bond_lengths, broken_since
from ._gather import _serial, comm_of, is_root

EVENT_COLUMNS = ("step", "id_i", "id_j", "position", "length", "energy")


def empty_events():
    return {"step": np.zeros(0, np.int64), "id_i": np.zeros(0, np.int64),
            "id_j": np.zeros(0, np.int64), "position": np.zeros((0, 3)),
            "length": np.zeros(0), "energy": np.zeros(0)}


def _concat(parts):
    return {k: np.concatenate([p[k] for p in parts]) for k in EVENT_COLUMNS}


def merge_events(parts):
    """Merge per-rank events: sorted by (step, id_i, id_j), each bond once."""
    ev = _concat(parts)
    order = np.lexsort((ev["id_j"], ev["id_i"], ev["step"]))
    ev = {k: v[order] for k, v in ev.items()}
    if len(ev["step"]) > 1:
        same = ((ev["id_i"][1:] == ev["id_i"][:-1])
                & (ev["id_j"][1:] == ev["id_j"][:-1])
                & (ev["step"][1:] == ev["step"][:-1]))
        keep = np.concatenate([[True], ~same])
        ev = {k: v[keep] for k, v in ev.items()}
    return ev


class BreakEventLog:
    """Record every bond break with its position and released energy; an observer.

    >>> log = BreakEventLog(atoms)
    >>> dyn.attach(log, interval=1)
    >>> dyn.run(1000); ev = log.table()   # dict of arrays, see EVENT_COLUMNS

    Parameters
    ----------
    atoms : ase.Atoms with an ase_lsm.LatticeSolid calculator
    comm : mpi4py communicator, optional
        Default: the atoms' own (``ParallelAtoms.comm``). Events are gathered to rank 0 at every call (bonds held by two ranks once). Under MPI, making the log is collective (every rank makes it).

    Attributes (of :meth:`table`)
    -----------------------------
    step : (E,) int64
        ``break_step`` of the bond (the calculator's committed step counter).
    id_i, id_j : (E,) int64
        Global particle ids, id_i < id_j.
    position : (E, 3) float64 [length]
        Midpoint of the bond (minimum image) at the break.
    length : (E,) float64 [length]
        Bond length at the evaluation that broke it (> r_break).
    energy : (E,) float64 [energy]
        Released elastic energy (the bond table's ``e_released``).

    Bonds already broken when the log is created are not logged.
    """

    #: it changes nothing (it reads): after it the next step compares no arrays
    #: (``ase_lsm.md.verlet.declared_changes``)
    changes = ()

    def __init__(self, atoms, comm=None):
        self.atoms = atoms
        self.comm = comm_of(atoms, comm, "BreakEventLog")
        calc = atoms.calc
        self._last = calc.nsteps
        self._nbroken = calc.bonds.n_broken if calc.bonds is not None else 0
        self._nmig = getattr(calc, "nmigrations", 0)
        # bonds broken before the log was made are not logged; breaks committed
        # later with the same break_step (the proposals still pending then) are
        t = calc.bonds
        self._seen = set() if t is None else set(zip(
            t.id_i[~t.intact & (t.break_step >= self._last)].tolist(),
            t.id_j[~t.intact & (t.break_step >= self._last)].tolist()))
        if not _serial(self.comm):
            # (every rank's: such a bond may migrate to a rank that did not hold it)
            self._seen = set().union(*self.comm.allgather(self._seen))
        self._all = []
        self._undrained = []
        self._n = 0
        self._warned = False

    def __call__(self):
        calc = self.atoms.calc
        t = calc.bonds
        ev = empty_events()
        now = calc.nsteps
        # (MPI: a migration changes a rank's count too, and may bring in a bond
        # that broke on another rank; a break and a departure can cancel out)
        nmig = getattr(calc, "nmigrations", 0)
        changed = t is not None and (t.n_broken != self._nbroken
                                     or nmig != self._nmig)
        since = None        # the rows broken at the last call's step or later
        if changed:
            rows = since = broken_since(t.intact, t.break_step, self._last)
            if self._seen:
                # breaks at the last call's step may be committed after that call
                # (at a state an observer set): log those, not the ones logged then
                new = [(a, b) not in self._seen
                       for a, b in zip(t.id_i[rows].tolist(), t.id_j[rows].tolist())]
                rows = rows[np.asarray(new, dtype=bool)]
            rows = rows[np.argsort(t.break_step[rows], kind="stable")]
            if len(rows) and t.break_step[rows].min() < now - 1 and not self._warned:
                self._warned = True
                warnings.warn("BreakEventLog is called less often than every step: "
                              "positions and energies of older breaks are those at "
                              "the call; attach it with interval=1", RuntimeWarning)
            x = calc.row_positions(self.atoms)     # (MPI: local then ghost rows)
            i, j = t.i[rows], t.j[rows]
            length = np.empty(len(rows))
            bond_lengths(x, i, j, calc.box, calc.per, length)
            d = x[j] - x[i]
            for ax in range(3):
                if calc.per[ax]:
                    d[:, ax] -= calc.box[ax] * np.rint(d[:, ax] / calc.box[ax])
            ev = {"step": t.break_step[rows].astype(np.int64),
                  "id_i": t.id_i[rows].copy(),
                  "id_j": t.id_j[rows].copy(), "position": x[i] + 0.5 * d,
                  "length": length, "energy": t.e_released[rows].copy()}
            self._nbroken = t.n_broken
        self._nmig = nmig
        seen = set()
        if t is not None:
            if since is None and now in (self._last, self._last + 1):
                # nothing broke or arrived since the last call: the breaks at this
                # step are those seen then (same step) or none (the next one)
                seen = self._seen if now == self._last else set()
            else:
                if since is None or now < self._last:
                    since = broken_since(t.intact, t.break_step, now)
                at_now = since[t.break_step[since] == now]
                seen = set(zip(t.id_i[at_now].tolist(), t.id_j[at_now].tolist()))
        self._last = now
        if _serial(self.comm):
            self._seen = seen
        else:
            # every rank merges (events are few) so len(log) is the global count
            # everywhere; only rank 0 keeps them. The breaks seen at this step are
            # the union over ranks: a bond that broke here and migrates before the
            # next call is not logged again by the rank it arrives at
            got = self.comm.allgather((ev, seen))
            ev = merge_events([g[0] for g in got])
            self._seen = set().union(*[g[1] for g in got])
        self._n += len(ev["step"])
        if is_root(self.comm) and len(ev["step"]):
            self._all.append(ev)
            self._undrained.append(ev)

    def table(self):
        """All events so far (rank 0; None on other ranks)."""
        if not is_root(self.comm):
            return None
        return _concat([empty_events()] + self._all)

    def drain(self):
        """Events recorded since the previous drain (used by the H5MD writer)."""
        if not is_root(self.comm):
            return None
        out = _concat([empty_events()] + self._undrained)
        self._undrained = []
        return out

    def __len__(self):
        """Events recorded so far (the global count, on every rank)."""
        return self._n
