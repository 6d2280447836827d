"""Contact history of frictional pairs, attached to the rows of the Verlet pair list.

History per contact (committed state, changed only by :meth:`ContactTable.commit`):

``ft``      float64 (3,)  shear spring force on particle i [force]
``d0``      float64 (3,)  separation x_j - x_i at the last committed step [length]
``slip``    bool          the contact was sliding at the last committed step
``active``  bool          the pair was touching at the last committed step

History exists only while a pair touches: a separated pair is inactive, so the
spring starts from zero at the next contact. It is kept in *slots*, not pair rows:
``slot[k]`` (int32, one per pair row) is row k's slot in the columns, 0 where the
row has no history (slot 0 stays zero and inactive). A rebuild gives the touching
rows consecutive slots in row order; a pair that starts touching between rebuilds
gets the next free slot in the contact loop. So the columns hold the pairs that
touch, not every row of the list: a skin list has about twice as many rows as
contacts, and in a bonded rock nearly every row is a bond, which has no contact
while it is intact (the columns then hold ~100 B per contact instead of per row).
``ft`` is zero on inactive slots, in the committed columns and in the staged
``new_*`` ones (``new_ft`` is zero where ``new_active`` is False), which is what
lets the contact loop skip the rows that neither touch nor touched. When the pair
list is rebuilt, touching pairs are carried to the new rows by global id pair
(never by local index). The per-row views :attr:`ContactTable.ft`, ``d0``,
``slip``, ``active`` (copies) show the history row by row.
"""
import numpy as np

from ..kernels.domain import localize_dense
from ..kernels.history import (canonical_history, remap_history,
                               remap_history_merged, remap_history_rows)
from ..kernels.integrate import same_values

_NO_MISSING = np.zeros(0, dtype=np.bool_)     # (localize_dense: no end may be absent)
#: room the slot columns get when they are (re)allocated: ``_ROOM`` times the slots
#: needed plus ``_ROOM_MIN`` (contacts start between rebuilds; tests set 1.0 and 0)
_ROOM = 1.25
_ROOM_MIN = 64


class ContactTable:
    """History columns in slots over the rows of a pair list (see the module
    docstring).

    A row's key (lo, hi) and orientation sign (+1 if the row runs lo -> hi) are not
    stored: they follow from the local rows the table is attached to (``rows``) and the
    global ids of those particle rows (``row_ids``), and are derived on demand
    (:attr:`keys`, :attr:`sign`). Only a table installed from canonical rows (a loaded
    state, before its first :meth:`remap`) holds them explicitly.

    Slot columns: committed ``h_ft, h_d0, h_slip, h_active``, staged ``h_new_ft,
    h_new_d0, h_new_slip, h_new_active`` (the contact loop's arguments, with
    ``slot`` and ``count``: ``count[0]`` is the first free slot, ``count[1]`` the
    slots an evaluation asked for when the columns were too short, see :meth:`grow`).
    """

    def __init__(self):
        self.slot = np.zeros(0, dtype=np.int32)
        self.count = np.array([1, 0], dtype=np.int64)
        self._alloc(1)
        self._keys = np.zeros((0, 2), dtype=np.int64)
        self._sign = np.zeros(0)
        # local rows of the list the history is attached to, and the ids of the
        # particle rows then (None: unknown, e.g. after install)
        self.rows = np.zeros((0, 2), dtype=np.int64)
        self.row_ids = None
        self.e_dissipated = 0.0      # committed frictional dissipation [energy]
        self.staged_diss = 0.0

    @staticmethod
    def _columns(cap):
        """One set of slot columns, slot 0 zero and inactive (the rest uninitialised:
        written before they are read)."""
        cols = (np.empty((cap, 3)), np.empty((cap, 3)), np.empty(cap, dtype=np.bool_),
                np.empty(cap, dtype=np.bool_))
        for a in cols:
            a[0] = 0
        return cols

    def _alloc(self, cap):
        self.h_ft, self.h_d0, self.h_slip, self.h_active = self._columns(cap)
        (self.h_new_ft, self.h_new_d0, self.h_new_slip,
         self.h_new_active) = self._columns(cap)

    @property
    def capacity(self):
        return len(self.h_active)

    def loop_arrays(self):
        """The contact loop's history arguments: ``slot, count``, the committed and
        the staged slot columns."""
        return (self.slot, self.count, self.h_ft, self.h_d0, self.h_slip,
                self.h_active, self.h_new_ft, self.h_new_d0, self.h_new_slip,
                self.h_new_active)

    def grow(self, need):
        """Room for ``need`` more slots (the contact loop returned -2 for want of
        them: it stopped before writing anything but flags it rewrites the same);
        the slots in use keep their numbers and contents."""
        used = int(self.count[0])
        cap = int(_ROOM * (used + need)) + _ROOM_MIN
        if cap <= self.capacity:
            return
        for names in (("h_ft", "h_d0", "h_slip", "h_active"),
                      ("h_new_ft", "h_new_d0", "h_new_slip", "h_new_active")):
            fresh = self._columns(cap)
            for name, a in zip(names, fresh):
                a[:used] = getattr(self, name)[:used]
                setattr(self, name, a)

    # per-row views (copies): what a row's history is
    def _by_row(self, a):
        return a[self.slot]

    @property
    def ft(self):
        """(P, 3) committed shear force of every row (zero where inactive)."""
        return self._by_row(self.h_ft)

    @property
    def d0(self):
        """(P, 3) committed separation of every row (zero where no history)."""
        return self._by_row(self.h_d0)

    @property
    def slip(self):
        return self._by_row(self.h_slip)

    @property
    def active(self):
        return self._by_row(self.h_active)

    @property
    def new_ft(self):
        return self._by_row(self.h_new_ft)

    @property
    def new_active(self):
        return self._by_row(self.h_new_active)

    def set_rows(self, ft, d0, slip, active, staged=False):
        """Put per-row history in (tests, and a table made row by row): every row
        gets a slot of its own (in row order), its history as given; inactive rows
        get zeros. ``staged``: into the staged columns, over the committed ones'
        slots (the committed ones must then have a slot for every row)."""
        n = len(self.slot)
        active = np.asarray(active, dtype=bool)
        if staged:
            if not np.array_equal(self.slot, np.arange(1, n + 1)):
                raise ValueError("set_rows(staged=True) needs one slot per row: call "
                                 "set_rows for the committed columns first")
            cols = (self.h_new_ft, self.h_new_d0, self.h_new_slip, self.h_new_active)
        else:
            self._alloc(n + 1)
            self.slot = np.arange(1, n + 1, dtype=np.int32)
            self.count[0] = n + 1
            for a in (self.h_new_ft, self.h_new_d0, self.h_new_slip,
                      self.h_new_active):
                a[1:] = 0
            cols = (self.h_ft, self.h_d0, self.h_slip, self.h_active)
        cols[0][1:] = np.where(active[:, None], ft, 0.0)
        cols[1][1:] = d0
        cols[2][1:] = np.asarray(slip, dtype=bool) & active
        cols[3][1:] = active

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
            canonical_history(self.rows[:, 0], self.rows[:, 1], self.row_ids,
                              self.slot, self.h_ft, self.h_d0, self.h_slip,
                              self.h_active, out["lo"], out["hi"], out["ft"],
                              out["d0"], out["slip"])
            return out
        act = np.flatnonzero(self.active)
        sg = self._sign[act][:, None]
        keys = self._keys[act]
        sl = self.slot[act]
        return {"lo": np.ascontiguousarray(keys[:, 0]),
                "hi": np.ascontiguousarray(keys[:, 1]),
                "ft": np.ascontiguousarray(self.h_ft[sl] * sg),
                "d0": np.ascontiguousarray(self.h_d0[sl] * sg),
                "slip": self.h_slip[sl].copy()}

    def install(self, rows):
        """Committed history from canonical rows; attach it to a pair list with
        :meth:`remap`."""
        n = len(rows["lo"])
        self._keys = np.stack([rows["lo"], rows["hi"]], axis=1).astype(np.int64)
        self._sign = np.ones(n)
        self.slot = np.zeros(n, dtype=np.int32)      # (set_rows gives the slots)
        self.set_rows(rows["ft"], rows["d0"], rows["slip"], np.ones(n, dtype=bool))
        self.rows = np.zeros((0, 2), dtype=np.int64)
        self.row_ids = None
        self.staged_diss = 0.0

    def __len__(self):
        """Rows of the pair list the table is attached to."""
        return len(self.slot)

    def remap(self, ids, pi, pj):
        """Re-attach committed history to a new pair list: rows ``pi, pj`` (local)
        of particles with global ids ``ids``.

        History is matched by global id pair; vectors are carried in the canonical
        orientation (lower id -> higher id) and turned to each new row's own
        orientation i -> j; the rows that find history get consecutive slots in row
        order. When the particle rows are those of the last remap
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
        old = (self.slot, self.h_ft, self.h_d0, self.h_slip, self.h_active)
        same_rows = self.row_ids is not None and same_values(self.row_ids, ids)
        old_rows = (self.rows[:, 0], self.rows[:, 1]) if same_rows \
            else self._translated(ids)
        # the kernels write the carried history into the staged set of columns
        # (what it held is superseded: this evaluation stages anew), which then
        # holds the committed history, and the old committed set is staged into
        # (its slots cleared here: the contact loop writes the proposals of the rows
        # that touch or touched at an earlier evaluation): no new memory per
        # rebuild unless the contacts outgrow the columns (fresh pages cost ~1.4 us
        # each at first touch: ~1 ms per rebuild at 1.5e5 rows)
        # (room for every old contact, the sentinel slot 0 and the contacts a few
        # steps add; the contact loop asks for more if they outgrow it)
        n_act = self.n_active
        target = (self.h_new_ft, self.h_new_d0, self.h_new_slip, self.h_new_active)
        if len(target[3]) < n_act + 1 + int((_ROOM - 1.0) / 2 * n_act) + _ROOM_MIN:
            target = self._columns(int(_ROOM * (n_act + 1)) + _ROOM_MIN)
        slot = np.empty(len(pi), dtype=np.int32)
        count = np.array([1, 0], dtype=np.int64)
        args = (slot, count) + target
        merged = same_rows and remap_history_merged(
            old_rows[0], old_rows[1], *old, ids, pi, pj, *args) >= 0
        if merged:
            pass        # both lists in the canonical order by id: one merge
        elif old_rows is not None:
            count[0] = 1
            remap_history_rows(old_rows[0], old_rows[1], *old, len(ids), pi, pj,
                               *args)
        else:
            count[0] = 1
            remap_history(self.keys, self.sign, *old, ids[pi], ids[pj], *args)
        staged = (self.h_ft, self.h_d0, self.h_slip, self.h_active)
        if len(staged[3]) < len(target[3]):
            staged = self._columns(len(target[3]))
        self.h_ft, self.h_d0, self.h_slip, self.h_active = target
        self.h_new_ft, self.h_new_d0, self.h_new_slip, self.h_new_active = staged
        h = int(count[0])
        self.h_new_ft[:h] = 0.0
        self.h_new_d0[:h] = 0.0
        self.h_new_slip[:h] = False
        self.h_new_active[:h] = False
        self.slot = slot
        self.count = count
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
        if len(ids) == 0 or len(self.slot) == 0:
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

    _STATE = ("slot", "count", "h_ft", "h_d0", "h_slip", "h_active", "h_new_ft",
              "h_new_d0", "h_new_slip", "h_new_active")

    def stash(self):
        """Everything, to be put back by :meth:`unstash` (a peek between steps):
        copies of the slots and columns (a rebuild inside the peek reuses their
        buffers)."""
        return {"columns": {k: getattr(self, k).copy() for k in self._STATE},
                "keys": (self._keys, self._sign, self.rows, self.row_ids),
                "staged_diss": self.staged_diss}

    def unstash(self, saved):
        for k, v in saved["columns"].items():
            setattr(self, k, v)
        self._keys, self._sign, self.rows, self.row_ids = saved["keys"]
        self.staged_diss = saved["staged_diss"]

    def stage(self, e_diss):
        self.staged_diss = float(e_diss)

    def commit(self):
        self.h_ft, self.h_new_ft = self.h_new_ft, self.h_ft
        self.h_d0, self.h_new_d0 = self.h_new_d0, self.h_d0
        self.h_slip, self.h_new_slip = self.h_new_slip, self.h_slip
        self.h_active, self.h_new_active = self.h_new_active, self.h_active
        self.e_dissipated += self.staged_diss
        self.staged_diss = 0.0

    @property
    def n_active(self):
        """Rows touching at the committed step."""
        return int(np.count_nonzero(self.h_active[:int(self.count[0])]))

    @property
    def nbytes(self):
        held = {}
        for k in self._STATE + ("rows", "_keys", "_sign", "row_ids"):
            a = getattr(self, k)
            if a is not None:
                base = a if a.base is None else a.base
                held[id(base)] = base.nbytes
        return sum(held.values())
