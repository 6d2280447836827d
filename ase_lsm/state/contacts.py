"""Contact history of frictional pairs, attached to the rows of the Verlet pair list.

History per contact (committed state, changed only by :meth:`ContactTable.commit`):

``ft``      float64 (3,)  shear spring force on particle i [force]
``d0``      float64 (3,)  separation x_j - x_i at the last committed step [length]
``slip``    bool          the contact was sliding at the last committed step

History exists only while a pair touches: a separated pair has none, so the spring
starts from zero at the next contact. It is kept in *slots*, not pair rows:
``slot[k]`` (uint32, one per pair row) is row k's slot in the columns, 0 where the row
was not touching at the committed step (``active`` is ``slot != 0``). The contact
loop stages each evaluation's contacts into the staged columns densely and in row
order (``new_slot``), and a commit swaps them in; a rebuild carries the touching
pairs to the new rows by global id pair (never by local index), again densely in
row order. So the columns hold the pairs that touch, in the order the loop reads
them, not every row of the list: a skin list has about twice as many rows as
contacts, and in a bonded rock nearly every row is a bond, which has no contact while
it is intact (~100 B per contact for both sets of columns, 8 B per row for the two
slot maps). The per-row views :attr:`ContactTable.ft`, ``d0``, ``slip``, ``active``
(read-only copies) show the history row by row.
"""
import numpy as np

from ..kernels.domain import localize_dense
from ..kernels.history import (canonical_history, remap_history,
                               remap_history_merged, remap_history_rows,
                               touching_history)
from ..kernels.integrate import same_values
from . import rows as keyed
from .neighbors import PAIR_INDEX, check_rows

_NO_MISSING = np.zeros(0, dtype=np.bool_)     # (localize_dense: no end may be absent)
#: room the slot columns get when they are (re)allocated: ``_ROOM`` times the slots
#: needed plus ``_ROOM_MIN`` (contacts start between rebuilds; tests set 1.0 and 0)
_ROOM = 1.25
_ROOM_MIN = 64


def _dense(lo, hi, n):
    """Is a table over the id range [lo, hi] affordable for ``n`` rows of ids (as
    a bond table's)?"""
    return hi - lo + 1 <= 4 * n + 1024


def _rows_block(c):
    """Uninitialised canonical rows (``lo, hi, ft, d0, slip``) for ``c``
    contacts."""
    return {"lo": np.empty(c, dtype=np.int64), "hi": np.empty(c, dtype=np.int64),
            "ft": np.empty((c, 3)), "d0": np.empty((c, 3)),
            "slip": np.empty(c, dtype=np.bool_)}


class ContactTable:
    """History columns in slots over the rows of a pair list (see the module
    docstring).

    A row's key (lo, hi) and orientation sign (+1 if the row runs lo -> hi) are not
    stored: they follow from the local rows the table is attached to (``rows``) and the
    global ids of those particle rows (``row_ids``), and are derived on demand
    (:attr:`keys`, :attr:`sign`). Only a table installed from canonical rows (a loaded
    state, before its first :meth:`remap`) holds them explicitly.

    Arrays: the slot maps ``slot`` (committed) and ``new_slot`` (staged) per row; the
    columns ``h_ft, h_d0, h_slip`` (committed) and ``h_new_ft, h_new_d0, h_new_slip``
    (staged) per slot, slot 0 unused; ``count[0]`` is the slots staged + 1 (after a
    commit: the committed ones), ``count[1]`` what an evaluation asked for when the
    staged columns were too short (:meth:`grow`).
    """

    def __init__(self):
        self.slot = np.zeros(0, dtype=np.uint32)
        self.new_slot = np.zeros(0, dtype=np.uint32)
        self.count = np.array([1, 0], dtype=np.int64)
        self.h_ft, self.h_d0, self.h_slip = self._columns(1)
        self.h_new_ft, self.h_new_d0, self.h_new_slip = self._columns(1)
        self._keys = np.zeros((0, 2), dtype=np.int64)
        self._sign = np.zeros(0)
        # local rows of the list the history is attached to, and the ids of the
        # particle rows then (None: unknown, e.g. after install)
        self.rows = np.zeros((0, 2), dtype=PAIR_INDEX)   # (the pair list's dtype)
        self.row_ids = None
        # rows taken in by absorb() since the last remap/install: a contact may then
        # be held twice (identical copies; the first row wins, as in the remaps)
        self._absorbed = False
        self.e_dissipated = 0.0      # committed frictional dissipation [energy]
        self.staged_diss = 0.0
        # two slot-map buffers with room to spare: a rebuild writes the new rows'
        # slots into the one the committed map does not use and clears the other for
        # staging, so that they are not new memory (fresh pages cost ~1.4 us each at
        # first touch)
        self._maps = [None, None]

    @staticmethod
    def _columns(cap):
        """One set of columns (ft, d0, slip) of ``cap`` slots, slot 0 zero (the rest
        uninitialised: written before they are read)."""
        cols = (np.empty((cap, 3)), np.empty((cap, 3)), np.empty(cap, dtype=np.bool_))
        for a in cols:
            a[0] = 0
        return cols

    @staticmethod
    def _room(n):
        return int(_ROOM * n) + _ROOM_MIN

    @property
    def capacity(self):
        """Slots the staged columns hold (slot 0 included)."""
        return len(self.h_new_ft)

    def loop_arrays(self):
        """The contact loop's history arguments: ``slot, new_slot, count``, the
        committed columns, the staged ones."""
        return (self.slot, self.new_slot, self.count, self.h_ft, self.h_d0,
                self.h_slip, self.h_new_ft, self.h_new_d0, self.h_new_slip)

    def grow(self, need):
        """Staged columns of at least ``need`` slots (the contact loop returned -2
        for want of them: it stopped before writing anything it would not write the
        same again)."""
        if need > self.capacity:
            self.h_new_ft, self.h_new_d0, self.h_new_slip = self._columns(
                self._room(need))

    # per-row views: a column's entry of every row's slot, zero (False) where the
    # row has none; read-only copies (a write into one would change nothing: it
    # raises instead)
    @staticmethod
    def _per_row(column, slot):
        v = column[slot]
        v[slot == 0] = 0
        v.flags.writeable = False
        return v

    @property
    def active(self):
        """(P,) bool: touching at the committed step."""
        v = self.slot != 0
        v.flags.writeable = False
        return v

    @property
    def ft(self):
        """(P, 3) committed shear force of every row."""
        return self._per_row(self.h_ft, self.slot)

    @property
    def d0(self):
        """(P, 3) committed separation of every row."""
        return self._per_row(self.h_d0, self.slot)

    @property
    def slip(self):
        return self._per_row(self.h_slip, self.slot)

    @property
    def new_active(self):
        """(P,) bool: touching at the last evaluation (its staged proposal)."""
        v = self.new_slot != 0
        v.flags.writeable = False
        return v

    @property
    def new_ft(self):
        return self._per_row(self.h_new_ft, self.new_slot)

    def set_rows(self, ft, d0, slip, active, staged=False):
        """Put per-row history in (tests, a table made row by row): the active rows
        get slots 1, 2, ... in row order, with their ``ft, d0, slip``; ``staged``:
        as the staged proposals instead of the committed history."""
        n = len(self.slot)
        active = np.asarray(active, dtype=bool)
        slot = np.zeros(n, dtype=np.uint32)
        act = np.flatnonzero(active)
        slot[act] = np.arange(1, len(act) + 1)
        cols = self._columns(self._room(len(act) + 1))
        cols[0][1:len(act) + 1] = np.asarray(ft)[act]
        cols[1][1:len(act) + 1] = np.asarray(d0)[act]
        cols[2][1:len(act) + 1] = np.asarray(slip, dtype=bool)[act]
        if staged:
            self.new_slot = slot
            self.h_new_ft, self.h_new_d0, self.h_new_slip = cols
        else:
            self.slot = slot
            self.h_ft, self.h_d0, self.h_slip = cols
            if len(self.new_slot) != n:
                self.new_slot = np.zeros(n, dtype=np.uint32)
        self.count[0] = len(act) + 1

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
        ``slip`` (bool). Rows taken in by :meth:`absorb` that the table held
        already are listed once (the first, as the remap takes)."""
        out = self._canonical_rows()
        if self._absorbed:
            # (a contact held here and received too: its first row, as the remap)
            out = keyed.merge("pair", [out])
        return out

    def _canonical_rows(self):
        if self._keys is None:             # derived keys: one pass over the rows
            out = _rows_block(self.n_active)
            canonical_history(self.rows[:, 0], self.rows[:, 1], self.row_ids,
                              self.slot, self.h_ft, self.h_d0, self.h_slip, out["lo"],
                              out["hi"], out["ft"], out["d0"], out["slip"])
            return out
        act = np.flatnonzero(self.slot)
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
        self.slot = np.zeros(n, dtype=np.uint32)
        self.new_slot = np.zeros(n, dtype=np.uint32)
        self.set_rows(rows["ft"], rows["d0"], rows["slip"], np.ones(n, dtype=bool))
        self.rows = np.zeros((0, 2), dtype=PAIR_INDEX)   # (the pair list's dtype)
        self.row_ids = None
        self._absorbed = False
        self.staged_diss = 0.0

    def rows_touching(self, ids):
        """The committed contacts with an end among the global ``ids``, as
        :meth:`canonical_rows` (the rows an MPI migration sends with leaving
        particles), without exporting the others: one pass over the rows."""
        ids = np.asarray(ids, dtype=np.int64)
        if not len(ids):
            return _rows_block(0)
        if (self._keys is None and not self._absorbed and self.row_ids is not None
                and len(self.row_ids)):
            return dict(zip(("lo", "hi", "ft", "d0", "slip"), touching_history(
                self.rows[:, 0], self.rows[:, 1], self.row_ids, self.slot,
                self.h_ft, self.h_d0, self.h_slip, keyed.id_mask(ids, self.row_ids))))
        rows = self.canonical_rows()         # (installed or absorbed rows)
        return keyed.take(rows, np.flatnonzero(keyed.touching("pair", rows, ids)))

    def absorb(self, rows):
        """Take in committed contacts (canonical rows, e.g. received with
        migrating particles) until the next :meth:`remap`, which attaches them by
        id pair like the table's own: no export and re-install of the held ones.

        A contact may then be held twice (it was held here and is received too:
        both holders evaluated it from the same positions, so the copies are the
        same); the table's own row comes first and wins in the remap, and
        :meth:`canonical_rows` lists it once."""
        m = len(rows["lo"])
        if not m:
            return
        if self._keys is None:
            # (before anything changes: the rows of the received ends are int32)
            check_rows(len(self.row_ids) + 2 * m, "contact ends")
        act = self.n_active
        top = act + 1 + m                  # (slots 1..act are the committed ones)
        if len(self.h_ft) < top:
            cols = self._columns(self._room(top))
            for new, old in zip(cols, (self.h_ft, self.h_d0, self.h_slip)):
                new[:act + 1] = old[:act + 1]
            self.h_ft, self.h_d0, self.h_slip = cols
        self.h_ft[act + 1:top] = rows["ft"]
        self.h_d0[act + 1:top] = rows["d0"]
        self.h_slip[act + 1:top] = rows["slip"]
        slots = np.arange(act + 1, top, dtype=np.uint32)
        lo = np.asarray(rows["lo"], dtype=np.int64)
        hi = np.asarray(rows["hi"], dtype=np.int64)
        if self._keys is not None:         # installed: keys explicit, rows lo -> hi
            self._keys = np.concatenate([self._keys, np.stack([lo, hi], axis=1)])
            self._sign = np.concatenate([self._sign, np.ones(m)])
        else:
            # attached: the received contacts as rows of particle rows appended to
            # row_ids (their ends, lo then hi), so keys and signs derive as before
            n0 = len(self.row_ids)
            self.row_ids = np.concatenate([self.row_ids, lo, hi])
            extra = np.empty((m, 2), dtype=PAIR_INDEX)
            extra[:, 0] = np.arange(n0, n0 + m)
            extra[:, 1] = extra[:, 0] + m
            self.rows = np.concatenate([self.rows, extra])
        self.slot = np.concatenate([self.slot, slots])
        self.new_slot = np.zeros(len(self.slot), dtype=np.uint32)
        self.count[0] = top
        self._absorbed = True

    def __len__(self):
        """Rows of the pair list the table is attached to."""
        return len(self.slot)

    def remap(self, ids, pi, pj):
        """Re-attach committed history to a new pair list: rows ``pi, pj`` (local)
        of particles with global ids ``ids``.

        History is matched by global id pair; vectors are carried in the canonical
        orientation (lower id -> higher id) and turned to each new row's own
        orientation i -> j; the rows that find history get slots 1, 2, ... in row
        order. When the particle rows are those of the last remap
        (same ids in the same rows: serial runs between rebuilds), the old and new
        rows, both in the pair lists' canonical order by id, are merged
        (``remap_history_merged``), or, if either is not in that order, the old rows
        are bucketed by local row (``remap_history_rows``); when they changed (an MPI
        migration, a loaded state) the old rows are first translated to the new rows
        through a dense id -> row table (``kernels.domain.localize_dense``, as a bond
        table is localized); with sparse ids or an id
        held twice the old keys are hashed (``remap_history``). All give the same
        table. The staged proposals are dropped (a rebuild starts an evaluation).
        """
        ids = np.ascontiguousarray(ids, dtype=np.int64)
        pi = np.ascontiguousarray(pi, dtype=PAIR_INDEX)
        pj = np.ascontiguousarray(pj, dtype=PAIR_INDEX)
        old = (self.slot, self.h_ft, self.h_d0, self.h_slip)
        same_rows = (not self._absorbed and self.row_ids is not None
                     and same_values(self.row_ids, ids))
        old_rows = (self.rows[:, 0], self.rows[:, 1]) if same_rows \
            else self._translated(ids)
        # the kernels write the carried history into the staged columns (what they
        # held is superseded: this evaluation stages anew), which then become the
        # committed ones, and the new rows' slots into the map buffer the committed
        # map does not use: no new memory per rebuild unless the contacts outgrow
        # the columns
        self.grow(self.n_active + 1)
        t = 1 if self._holds_committed(0) else 0
        slot = self._map(t, len(pi))
        count = np.array([1, 0], dtype=np.int64)
        merge = same_rows
        while True:
            target = (self.h_new_ft, self.h_new_d0, self.h_new_slip)
            args = (slot, count) + target
            count[0] = 1
            if not (merge and remap_history_merged(
                    old_rows[0], old_rows[1], *old, ids, pi, pj, *args) >= 0):
                merge = False
                count[0] = 1
                if old_rows is not None:
                    remap_history_rows(old_rows[0], old_rows[1], *old, len(ids), pi,
                                       pj, *args)
                else:
                    remap_history(self.keys, self.sign, *old, ids[pi], ids[pj],
                                  *args)
            if count[0] <= len(target[0]):
                break
            # (more carried contacts than old ones: a particle held twice, whose
            # contact two rows carry; the kernels counted them: grow, remap again)
            self.grow(int(count[0]))
        (self.h_new_ft, self.h_new_d0, self.h_new_slip) = (self.h_ft, self.h_d0,
                                                            self.h_slip)
        self.h_ft, self.h_d0, self.h_slip = target
        self.slot = slot
        self.new_slot = self._map(1 - t, len(pi))
        self.new_slot[:] = 0
        self.count = count
        self._keys = self._sign = None
        self._absorbed = False
        self.row_ids = ids.copy()
        rows = np.empty((len(pi), 2), dtype=PAIR_INDEX)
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
        if not _dense(lo, hi, len(ids) + len(a)):
            return None
        ri = np.empty(len(a), dtype=np.int64)
        rj = np.empty(len(a), dtype=np.int64)
        found = localize_dense(ids, lo, a, b, _NO_MISSING,
                               np.empty(hi - lo + 1, dtype=np.int64), ri, rj)
        return None if found == -2 else (ri, rj)

    def _holds_committed(self, b):
        """Is the committed slot map a view of map buffer b?"""
        buf = self._maps[b]
        return buf is not None and self.slot.base is buf

    def _map(self, b, n):
        """A view of n entries of slot-map buffer b (grown to 1.05 n if it is
        smaller: the pair count drifts by about a percent between rebuilds)."""
        buf = self._maps[b]
        if buf is None or len(buf) < n:
            buf = self._maps[b] = np.empty(int(1.05 * n) + 64, dtype=np.uint32)
        return buf[:n]

    _STATE = ("slot", "new_slot", "count", "h_ft", "h_d0", "h_slip", "h_new_ft",
              "h_new_d0", "h_new_slip")

    def stash(self):
        """Everything, to be put back by :meth:`unstash` (a peek between steps):
        copies of the slot maps and columns (a rebuild inside the peek reuses their
        buffers)."""
        return {"columns": {k: getattr(self, k).copy() for k in self._STATE},
                "keys": (self._keys, self._sign, self.rows, self.row_ids,
                         self._absorbed),
                "staged_diss": self.staged_diss}

    def unstash(self, saved):
        for k, v in saved["columns"].items():
            setattr(self, k, v)
        (self._keys, self._sign, self.rows, self.row_ids,
         self._absorbed) = saved["keys"]
        self.staged_diss = saved["staged_diss"]

    def stage(self, e_diss):
        self.staged_diss = float(e_diss)

    def commit(self):
        self.slot, self.new_slot = self.new_slot, self.slot
        self.h_ft, self.h_new_ft = self.h_new_ft, self.h_ft
        self.h_d0, self.h_new_d0 = self.h_new_d0, self.h_d0
        self.h_slip, self.h_new_slip = self.h_new_slip, self.h_slip
        self.e_dissipated += self.staged_diss
        self.staged_diss = 0.0

    @property
    def n_active(self):
        """Rows touching at the committed step."""
        return int(np.count_nonzero(self.slot))

    @property
    def nbytes(self):
        held = {}
        for k in self._STATE + ("rows", "_keys", "_sign", "row_ids"):
            a = getattr(self, k)
            if a is not None:
                base = a if a.base is None else a.base
                held[id(base)] = base.nbytes
        for a in self._maps:
            if a is not None:
                held[id(a)] = a.nbytes
        return sum(held.values())
