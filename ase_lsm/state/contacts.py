"""Contact history of frictional pairs, attached to the rows of the Verlet pair list.

Columns per pair row (committed state, changed only by :meth:`ContactTable.commit`):

``ft``      float64 (P, 3)  shear spring force on particle i [force]
``d0``      float64 (P, 3)  separation x_j - x_i at the last committed step [length]
``slip``    bool (P,)       the contact was sliding at the last committed step
``active``  bool (P,)       the pair was touching at the last committed step

History exists only while a pair touches: a separated pair's row is inactive, so the
spring starts from zero at the next contact. ``ft`` is zero on inactive rows, in the
committed columns and in the staged ``new_*`` ones (``new_ft`` is zero where
``new_active`` is False), which is what lets the contact loop skip the rows that
neither touch nor touched. When the pair list is rebuilt, rows of
touching pairs are carried to the new rows by global id pair (never by local index).
"""
import numpy as np

from ..kernels.domain import localize_dense
from ..kernels.history import (canonical_history, remap_history,
                               remap_history_merged, remap_history_rows)
from ..kernels.integrate import same_values

_NO_MISSING = np.zeros(0, dtype=np.bool_)     # (localize_dense: no end may be absent)


class ContactTable:
    """History columns over the rows of a pair list (see the module docstring).

    A row's key (lo, hi) and orientation sign (+1 if the row runs lo -> hi) are not
    stored: they follow from the local rows the table is attached to (``rows``) and the
    global ids of those particle rows (``row_ids``), and are derived on demand
    (:attr:`keys`, :attr:`sign`). Only a table installed from canonical rows (a loaded
    state, before its first :meth:`remap`) holds them explicitly.
    """

    def __init__(self):
        self._alloc(0)
        self._keys = np.zeros((0, 2), dtype=np.int64)
        self._sign = np.zeros(0)
        # local rows of the list the history is attached to, and the ids of the
        # particle rows then (None: unknown, e.g. after install)
        self.rows = np.zeros((0, 2), dtype=np.int64)
        self.row_ids = None
        self.e_dissipated = 0.0      # committed frictional dissipation [energy]
        self.staged_diss = 0.0
        # two sets of (ft, d0, slip, active) buffers with room to spare: a rebuild
        # writes the carried history into the one the committed columns do not use
        # and stages into the other, so that its columns are not new memory (fresh
        # pages cost ~1.4 us each at first touch: ~1 ms per rebuild at 1.5e5 rows)
        self._banks = [None, None]

    def _alloc(self, n):
        self.ft = np.zeros((n, 3))
        self.d0 = np.zeros((n, 3))
        self.slip = np.zeros(n, dtype=np.bool_)
        self.active = np.zeros(n, dtype=np.bool_)
        self.new_ft = np.zeros((n, 3))
        self.new_d0 = np.zeros((n, 3))
        self.new_slip = np.zeros(n, dtype=np.bool_)
        self.new_active = np.zeros(n, dtype=np.bool_)

    @property
    def keys(self):
        """(P, 2) int64 global id pair (lo, hi) of every row."""
        if self._keys is not None:
            return self._keys
        a, b = self._row_end_ids()
        return np.stack([np.minimum(a, b), np.maximum(a, b)], axis=1)

    @property
    def sign(self):
        """(P,) +1.0 where the row runs lo -> hi, else -1.0."""
        if self._sign is not None:
            return self._sign
        a, b = self._row_end_ids()
        return np.where(a <= b, 1.0, -1.0)

    def _row_end_ids(self):
        return self.row_ids[self.rows[:, 0]], self.row_ids[self.rows[:, 1]]

    def canonical_rows(self):
        """Committed history of touching pairs, canonical (lower id -> higher id):
        ``lo, hi`` (int64), ``ft, d0`` ((C, 3), turned to the lo -> hi orientation),
        ``slip`` (bool)."""
        if self._keys is None:             # derived keys: one pass over the rows
            c = self.n_active
            out = {"lo": np.empty(c, dtype=np.int64), "hi": np.empty(c, dtype=np.int64),
                   "ft": np.empty((c, 3)), "d0": np.empty((c, 3)),
                   "slip": np.empty(c, dtype=np.bool_)}
            canonical_history(self.rows[:, 0], self.rows[:, 1], self.row_ids, self.ft,
                              self.d0, self.slip, self.active, out["lo"], out["hi"],
                              out["ft"], out["d0"], out["slip"])
            return out
        act = np.flatnonzero(self.active)
        sg = self._sign[act][:, None]
        keys = self._keys[act]
        return {"lo": np.ascontiguousarray(keys[:, 0]),
                "hi": np.ascontiguousarray(keys[:, 1]),
                "ft": np.ascontiguousarray(self.ft[act] * sg),
                "d0": np.ascontiguousarray(self.d0[act] * sg),
                "slip": self.slip[act].copy()}

    def install(self, rows):
        """Committed history from canonical rows; attach it to a pair list with
        :meth:`remap`."""
        n = len(rows["lo"])
        self._alloc(n)
        self._keys = np.stack([rows["lo"], rows["hi"]], axis=1).astype(np.int64)
        self._sign = np.ones(n)
        self.ft[:] = rows["ft"]
        self.d0[:] = rows["d0"]
        self.slip[:] = rows["slip"]
        self.active[:] = True
        self.rows = np.zeros((0, 2), dtype=np.int64)
        self.row_ids = None
        self.staged_diss = 0.0

    def __len__(self):
        return len(self.ft)

    def remap(self, ids, pi, pj):
        """Re-attach committed history to a new pair list: rows ``pi, pj`` (local)
        of particles with global ids ``ids``.

        History is matched by global id pair; vectors are carried in the canonical
        orientation (lower id -> higher id) and turned to each new row's own
        orientation i -> j. When the particle rows are those of the last remap
        (same ids in the same rows: serial runs between rebuilds), the old and new
        rows, both in the pair lists' canonical order by id, are merged
        (``remap_history_merged``), or, if either is not in that order, the old rows
        are bucketed by local row (``remap_history_rows``); when they changed (an MPI
        migration, a loaded state) the old rows are first translated to the new rows
        through a dense id -> row table (``kernels.domain.localize_dense``, as a bond
        table is localized); with sparse ids or an id
        held twice the old keys are hashed (``remap_history``). All give the same
        table.
        """
        ids = np.ascontiguousarray(ids, dtype=np.int64)
        pi = np.ascontiguousarray(pi, dtype=np.int64)
        pj = np.ascontiguousarray(pj, dtype=np.int64)
        ft, d0, slip, active = self.ft, self.d0, self.slip, self.active
        same_rows = self.row_ids is not None and same_values(self.row_ids, ids)
        old_rows = (self.rows[:, 0], self.rows[:, 1]) if same_rows \
            else self._translated(ids)
        # the kernels write every row (history or zeros) into the buffer set the
        # committed columns do not use; the staged columns go to the other set,
        # cleared here: the contact loop writes the proposals of the rows that touch
        # or touched at an earlier evaluation, and leaves the zeros of the others
        t = 1 if self._holds_committed(0) else 0
        target = self._bank(t, len(pi))
        if same_rows and remap_history_merged(old_rows[0], old_rows[1], ft, d0, slip,
                                              active, ids, pi, pj, *target) >= 0:
            pass        # both lists in the canonical order by id: one merge
        elif old_rows is not None:
            remap_history_rows(old_rows[0], old_rows[1], ft, d0, slip, active,
                               len(ids), pi, pj, *target)
        else:
            remap_history(self.keys, self.sign, ft, d0, slip, active, ids[pi],
                          ids[pj], *target)
        self.ft, self.d0, self.slip, self.active = target
        self.new_ft, self.new_d0, self.new_slip, self.new_active = self._bank(
            1 - t, len(pi))
        self.new_ft[:] = 0.0
        self.new_active[:] = False
        self._keys = self._sign = None
        self.row_ids = ids.copy()
        rows = np.empty((len(pi), 2), dtype=np.int64)
        rows[:, 0] = pi
        rows[:, 1] = pj
        self.rows = rows

    def _translated(self, ids):
        """The old rows (their two columns) in the numbering of the particle rows
        ``ids`` (-1: a particle not among them), in their orientation, or None where
        only hashing the ids can match the history: a sparse id range, or an id held
        twice (a periodic image), where rows do not name a pair."""
        if len(ids) == 0 or len(self.active) == 0:
            return None
        if self._keys is None:
            a, b = self._row_end_ids()
        else:                         # installed: the rows run lo -> hi where sign > 0
            up = self._sign > 0
            a = np.where(up, self._keys[:, 0], self._keys[:, 1])
            b = np.where(up, self._keys[:, 1], self._keys[:, 0])
        lo = min(int(ids.min()), int(a.min()), int(b.min()))
        hi = max(int(ids.max()), int(a.max()), int(b.max()))
        if hi - lo + 1 > 4 * (len(ids) + len(a)) + 1024:    # (as a bond table's)
            return None
        ri = np.empty(len(a), dtype=np.int64)
        rj = np.empty(len(a), dtype=np.int64)
        found = localize_dense(ids, lo, a, b, _NO_MISSING,
                               np.empty(hi - lo + 1, dtype=np.int64), ri, rj)
        return None if found == -2 else (ri, rj)

    def _holds_committed(self, b):
        """Are the committed columns views of buffer set b?"""
        bank = self._banks[b]
        return bank is not None and self.ft.base is bank[0]

    def _bank(self, b, n):
        """Views of n rows of buffer set b (grown to 1.05 n if it is smaller: the
        pair count drifts by about a percent between rebuilds)."""
        bank = self._banks[b]
        if bank is None or len(bank[0]) < n:
            cap = int(1.05 * n) + 64
            bank = self._banks[b] = (np.empty((cap, 3)), np.empty((cap, 3)),
                                     np.empty(cap, dtype=np.bool_),
                                     np.empty(cap, dtype=np.bool_))
        return tuple(a[:n] for a in bank)

    def stash(self):
        """Everything, to be put back by :meth:`unstash` (a peek between steps):
        copies of the columns (a rebuild inside the peek reuses their buffers)."""
        return {"committed": tuple(a.copy() for a in (self.ft, self.d0, self.slip,
                                                      self.active))
                + (self._keys, self._sign, self.rows, self.row_ids),
                "new": tuple(a.copy() for a in (self.new_ft, self.new_d0,
                                                self.new_slip, self.new_active)),
                "staged_diss": self.staged_diss}

    def unstash(self, saved):
        (self.ft, self.d0, self.slip, self.active, self._keys, self._sign, self.rows,
         self.row_ids) = saved["committed"]
        self.new_ft, self.new_d0, self.new_slip, self.new_active = saved["new"]
        self.staged_diss = saved["staged_diss"]

    def stage(self, e_diss):
        self.staged_diss = float(e_diss)

    def commit(self):
        self.ft, self.new_ft = self.new_ft, self.ft
        self.d0, self.new_d0 = self.new_d0, self.d0
        self.slip, self.new_slip = self.new_slip, self.slip
        self.active, self.new_active = self.new_active, self.active
        self.e_dissipated += self.staged_diss
        self.staged_diss = 0.0

    @property
    def n_active(self):
        return int(np.count_nonzero(self.active))

    @property
    def nbytes(self):
        # (each buffer once: the columns may be views of the spare-room buffers)
        held = {}
        for a in (self.ft, self.d0, self.slip, self.active, self.new_ft, self.new_d0,
                  self.new_slip, self.new_active, self.rows, self._keys, self._sign,
                  self.row_ids):
            if a is not None:
                base = a if a.base is None else a.base
                held[id(base)] = base.nbytes
        for bank in self._banks:
            for a in bank or ():
                held[id(a)] = a.nbytes
        return sum(held.values())
