"""The bond table: structure of arrays keyed by global particle id.

Columns (one row per bond, rows never removed; a broken bond keeps its row):

``id_i, id_j``  int64    global ids (``atoms.arrays["lsm_id"]``), id_i < id_j
``r0``          float64  rest length = length when the bond was made [length]
``k``           float64  stiffness [force / length]
``r_break``     float64  absolute breaking length = r_cut * r0 (inf: unbreakable)
``intact``      bool
``break_step``  int32    committed step at which the bond broke, -1 while intact
                         (int64 from the commit of step 2**31 - 1 on: :func:`wide_steps`)

``i, j`` (int64) are the current local indices of the two particles; they are derived
from the ids by :meth:`BondTable.localize` whenever the particle order changes.
``r_now, r_prev`` are the lengths at the last evaluation and at the last committed step
(for the energy accounting of breaks; a table none of whose bonds can break does not
record them: NaN); ``e_released`` is the elastic energy a bond
handed over when it broke (0 while intact; their sum is ``calc.energy_released``).

While every row of ``break_step`` and ``e_released`` holds the unset value (-1 and
0.0: no bond of the table has broken, or, for a table made from saved columns, none
that recorded another value), they are stored as read-only zero-stride views of it
(no memory: 12 B per bond, ~70 B per particle of a 3D rock); the bond runtime's
commit turns them into writable arrays at the next break (:func:`filled`).
``break_step`` is int32 (4 B per bond less in the table and in every state that
copies it, such as the guard's snapshot: ~23 B per particle of a 3D rock each), as
long as the committed steps fit: the commit of step 2**31 - 1 or later widens it to
int64 (the step is global, so every MPI rank widens at the same commit), and a
table made from saved columns keeps their width (an int64 column of an older
checkpoint stays int64). They are
records, written by the commit only: code outside assigning into them gets numpy's
"read-only" error.

A stiffness every bond of the table has (the effect's ``k``, or a saved column of one
value) is held the same way (8 B per bond, ~46 B per particle of a 3D lattice). The
attribute ``k`` hands it out as a writable array (made at the first access), so that
per-bond stiffness can be written into it; the calculator reads columns through
:meth:`BondTable.column`, which holds them as they are. ``r0``, ``k`` and ``r_break``
are static columns: a state (a checkpoint, the stability guard's snapshot) shares
them without a copy, so write per-bond stiffness before a run (a state taken while
``k`` was one value keeps that value).
"""
import numpy as np

from ..kernels.domain import localize_dense

_NONE_MISSING = np.zeros(0, dtype=np.bool_)

#: dtype of ``break_step`` while the committed steps fit (see :func:`wide_steps`)
BREAK_STEP = np.int32
_STEP32_MAX = int(np.iinfo(np.int32).max)

#: the persistent columns (what a checkpoint stores and MPI migration moves)
COLUMNS = ("id_i", "id_j", "r0", "k", "r_break", "intact", "break_step", "r_now",
           "r_prev", "e_released")


def filled(n, value, dtype):
    """A column of ``n`` rows that all hold ``value``: a read-only zero-stride view
    (it takes no memory; ``.copy()`` gives the writable full column)."""
    return np.broadcast_to(np.array(value, dtype=dtype), (n,))


def compact(values, n, dtype=np.float64, only=None):
    """A column of ``n`` rows from a scalar or ``n`` values: :func:`filled` when
    every row holds the same value, compared bit for bit (a -0.0 is not 0.0), and,
    with ``only``, when that value is ``only``; else a contiguous copy."""
    v = np.asarray(values, dtype=dtype)
    if v.ndim and v.size != 1 and v.shape != (n,):
        raise ValueError(f"a bond column has {v.shape} entries for {n} bonds")
    v = np.broadcast_to(v, (n,))
    if n:
        bits = v.view(np.int64) if v.dtype.kind == "f" else v
        ref = bits[0] if only is None else np.array(only, dtype=dtype).view(bits.dtype)
        if not np.any(bits != ref):
            return filled(n, v[0], dtype)
    elif only is not None:
        return filled(0, only, dtype)
    return np.array(v, dtype=dtype, order="C")


def wide_steps(column, step):
    """``column`` (a ``break_step``), widened to int64 at a commit of step 2**31 - 1
    or later (kept one value if it was); else ``column`` itself."""
    if column.dtype == np.int64 or step < _STEP32_MAX:
        return column
    return compact(column, len(column), np.int64, only=-1)


def stored_nbytes(a):
    """Bytes an array holds (a zero-stride column: one value)."""
    return a.itemsize if a.ndim == 1 and a.strides == (0,) else a.nbytes


class BondTable:
    def __init__(self, id_i, id_j, r0, k, r_break, ordered=False):
        """``ordered``: id_i < id_j already holds (the arrays are kept, not copied)."""
        id_i = np.asarray(id_i, dtype=np.int64)
        id_j = np.asarray(id_j, dtype=np.int64)
        if ordered:
            lo, hi = id_i, id_j
        else:
            lo = np.minimum(id_i, id_j)
            hi = np.maximum(id_i, id_j)
        self.id_i = lo
        self.id_j = hi
        n = len(lo)
        self.r0 = np.broadcast_to(np.asarray(r0, dtype=float), (n,)).copy()
        # (one value while every bond has it: the effect's stiffness; see ``k``)
        self._k = compact(k, n)
        self.r_break = np.broadcast_to(np.asarray(r_break, dtype=float), (n,)).copy()
        self.intact = np.ones(n, dtype=np.bool_)
        # (the break records: no memory until a bond breaks, see the module doc)
        self.break_step = filled(n, -1, BREAK_STEP)
        self.i = np.zeros(n, dtype=np.int64)
        self.j = np.zeros(n, dtype=np.int64)
        # lengths at the last evaluation and at the last committed step (NaN: unknown)
        self.r_now = np.full(n, np.nan)
        self.r_prev = np.full(n, np.nan)
        self.e_released = filled(n, 0.0, np.float64)
        self._ids_seen = None
        #: (bonds, broken bonds) in the whole system, kept by the bond runtime (under
        #: MPI a rank's table holds only bonds with an owned end); None: this table
        self.totals = None

    @classmethod
    def from_columns(cls, cols):
        """A table from a dict of the :data:`COLUMNS` (as returned by ``as_dict``)."""
        t = cls(cols["id_i"], cols["id_j"], cols["r0"], cols["k"], cols["r_break"])
        n = len(t)
        t.intact[:] = cols["intact"]
        steps = np.asarray(cols["break_step"])
        t.break_step = compact(steps, n, np.int64 if steps.dtype == np.int64
                               else BREAK_STEP, only=-1)
        if "e_released" in cols:
            t.e_released = compact(cols["e_released"], n, only=0.0)
        for c in ("r_now", "r_prev"):
            if c in cols:
                getattr(t, c)[:] = cols[c]
        return t

    def __len__(self):
        return len(self.id_i)

    @property
    def n_intact(self):
        """Intact bonds in the whole system (``totals``) or in this table."""
        if self.totals is not None:
            return int(self.totals[0] - self.totals[1])
        return int(np.count_nonzero(self.intact))

    @property
    def n_broken(self):
        """Broken bonds in the whole system (``totals``) or in this table."""
        if self.totals is not None:
            return int(self.totals[1])
        return len(self) - int(np.count_nonzero(self.intact))

    def localize(self, ids, allow_missing=None, force=False):
        """Point i, j at the local indices of id_i, id_j in ``ids`` (atoms' lsm_id).

        Returns True if the mapping changed. Raises ValueError naming the missing ids if
        a bond refers to a particle that is not present. ``allow_missing`` (bool per
        row, domain decomposition): rows that may have one end absent (broken bonds
        whose far end is on another rank); the absent end then points at the present
        one (i == j), which no kernel evaluates (broken rows are skipped and pairs have
        i != j). ``force``: re-derive even if ``ids`` equal the last ones seen.
        """
        if (not force and self._ids_seen is not None
                and np.array_equal(self._ids_seen, ids)):
            return False
        ids = np.asarray(ids, dtype=np.int64)
        n = len(ids)
        if n and np.array_equal(ids, np.arange(n)):
            pos_i, pos_j = self.id_i, self.id_j
            # (a negative id is no particle: as a row it would address memory
            # before the arrays in the kernels)
            ok_i = (pos_i >= 0) & (pos_i < n)
            ok_j = (pos_j >= 0) & (pos_j < n)
        elif n == 0:
            pos_i, pos_j = self.id_i, self.id_j
            ok_i = ok_j = np.zeros(len(self), dtype=bool)
        elif self._dense_span(ids) and self._localized_dense(ids, allow_missing):
            # ids span a range not much larger than the rows (MPI: a rank's own and
            # ghost ids): one table position-of-id instead of a sort + 2 searches,
            # in one kernel pass (a failure is reported by the numpy path below)
            self._ids_seen = ids.copy()
            return True
        elif self._dense_span(ids):
            lo, hi = self._span
            where = np.full(hi - lo + 1, -1, dtype=np.int64)
            where[ids - lo] = np.arange(n)
            if np.count_nonzero(where >= 0) != n:
                sids = np.sort(ids)
                dup = sids[1:][sids[1:] == sids[:-1]][:5]
                raise ValueError("duplicate global particle ids in "
                                 f"atoms.arrays['lsm_id']: {dup.tolist()}")
            pos_i = where[self.id_i - lo]
            pos_j = where[self.id_j - lo]
            ok_i, ok_j = pos_i >= 0, pos_j >= 0
        else:
            order = np.argsort(ids, kind="stable")
            sids = ids[order]
            if np.any(sids[1:] == sids[:-1]):
                dup = sids[1:][sids[1:] == sids[:-1]][:5]
                raise ValueError("duplicate global particle ids in "
                                 f"atoms.arrays['lsm_id']: {dup.tolist()}")
            si = np.minimum(np.searchsorted(sids, self.id_i), n - 1)
            sj = np.minimum(np.searchsorted(sids, self.id_j), n - 1)
            ok_i, ok_j = sids[si] == self.id_i, sids[sj] == self.id_j
            pos_i, pos_j = order[si], order[sj]
        bad = ~(ok_i & ok_j)
        if allow_missing is not None and bad.any():
            half = bad & allow_missing & (ok_i | ok_j)
            pos_i = np.where(ok_i, pos_i, pos_j)
            pos_j = np.where(ok_j, pos_j, pos_i)
            bad = bad & ~half
        if bad.any():
            rows = np.flatnonzero(bad)[:5]
            raise ValueError(
                "bonds refer to particles that are not in the Atoms: "
                + ", ".join(f"({self.id_i[r]}, {self.id_j[r]})" for r in rows)
                + ". Check the bonds array (global ids = atoms.arrays['lsm_id']).")
        self.i = np.ascontiguousarray(pos_i, dtype=np.int64)
        self.j = np.ascontiguousarray(pos_j, dtype=np.int64)
        self._ids_seen = ids.copy()
        return True

    def _localized_dense(self, ids, allow_missing):
        """The dense path in one kernel; False (nothing changed) on a duplicate id
        or a missing end, which the numpy path then reports."""
        lo, hi = self._span
        where = np.empty(hi - lo + 1, dtype=np.int64)
        am = _NONE_MISSING if allow_missing is None else np.ascontiguousarray(
            allow_missing, dtype=np.bool_)
        pos_i = np.empty(len(self), dtype=np.int64)
        pos_j = np.empty(len(self), dtype=np.int64)
        if localize_dense(ids, lo, self.id_i, self.id_j, am, where, pos_i, pos_j) != -1:
            return False
        self.i, self.j = pos_i, pos_j
        return True

    def _dense_span(self, ids):
        """Whether a position-of-id table over the ids of ``ids`` and of the bonds
        is at most a few times their number (then ``self._span = (lo, hi)``)."""
        lo, hi = int(ids.min()), int(ids.max())
        if len(self):
            lo = min(lo, int(self.id_i.min()), int(self.id_j.min()))
            hi = max(hi, int(self.id_i.max()), int(self.id_j.max()))
        self._span = (lo, hi)
        return hi - lo + 1 <= 4 * (len(ids) + len(self)) + 1024

    def break_events(self):
        """(break_step, id_i, id_j) of every broken bond, in order of breaking."""
        rows = np.flatnonzero(~self.intact)
        rows = rows[np.argsort(self.break_step[rows], kind="stable")]
        return self.break_step[rows], self.id_i[rows], self.id_j[rows]

    @property
    def k(self):
        """Per-bond stiffness [force / length], a writable array: a stiffness held
        as one value (every bond of the table has it) is made an array when it is
        handed out here, so per-bond stiffness can be written into it. The
        calculator reads it through :meth:`column`, which does not."""
        if not self._k.flags.writeable:
            self._k = self._k.copy()
        return self._k

    @k.setter
    def k(self, value):
        self._k = np.array(np.broadcast_to(np.asarray(value, dtype=float),
                                           (len(self),)))

    def column(self, name):
        """Column ``name`` as it is held, for reading (``k`` may be one value held
        as a read-only zero-stride view: 8 B per bond less, ~46 B per particle of a
        3D lattice)."""
        return self._k if name == "k" else getattr(self, name)

    def as_dict(self):
        return {name: self.column(name).copy() for name in COLUMNS}

    @property
    def nbytes(self):
        return sum(stored_nbytes(self.column(n)) for n in
                   ("id_i", "id_j", "r0", "k", "r_break", "intact", "break_step",
                    "i", "j", "r_now", "r_prev", "e_released"))

