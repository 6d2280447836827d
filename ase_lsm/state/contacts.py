"""Contact history of frictional pairs, attached to the rows of the Verlet pair list.

Columns per pair row (committed state, changed only by :meth:`ContactTable.commit`):

``ft``      float64 (P, 3)  shear spring force on particle i [force]
``d0``      float64 (P, 3)  separation x_j - x_i at the last committed step [length]
``slip``    bool (P,)       the contact was sliding at the last committed step
``active``  bool (P,)       the pair was touching at the last committed step

History exists only while a pair touches: a separated pair's row is inactive, so the
spring starts from zero at the next contact. When the pair list is rebuilt, rows of
touching pairs are carried to the new rows by global id pair (never by local index).
"""
import numpy as np

from ..kernels.history import remap_history, remap_history_rows
from ..kernels.integrate import same_values


class ContactTable:
    def __init__(self):
        self._alloc(0)
        self.keys = np.zeros((0, 2), dtype=np.int64)
        self.sign = np.zeros(0)
        # local rows of the list the history is attached to, and the ids of the
        # particle rows then (None: unknown, e.g. after install)
        self.rows = np.zeros((0, 2), dtype=np.int64)
        self.row_ids = None
        self.e_dissipated = 0.0      # committed frictional dissipation [energy]
        self.staged_diss = 0.0

    def _alloc(self, n):
        self.ft = np.zeros((n, 3))
        self.d0 = np.zeros((n, 3))
        self.slip = np.zeros(n, dtype=np.bool_)
        self.active = np.zeros(n, dtype=np.bool_)
        self.new_ft = np.zeros((n, 3))
        self.new_d0 = np.zeros((n, 3))
        self.new_slip = np.zeros(n, dtype=np.bool_)
        self.new_active = np.zeros(n, dtype=np.bool_)

    def canonical_rows(self):
        """Committed history of touching pairs, canonical (lower id -> higher id):
        ``lo, hi`` (int64), ``ft, d0`` ((C, 3), turned to the lo -> hi orientation),
        ``slip`` (bool)."""
        act = np.flatnonzero(self.active)
        sg = self.sign[act][:, None] if len(self.sign) else np.ones((len(act), 1))
        keys = self.keys[act] if len(self.keys) else np.zeros((0, 2), dtype=np.int64)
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
        self.keys = np.stack([rows["lo"], rows["hi"]], axis=1).astype(np.int64)
        self.sign = np.ones(n)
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
        (same ids in the same rows: serial runs between rebuilds), the old rows are
        bucketed by local row (``remap_history_rows``); otherwise (migration, a
        loaded state) the old keys are hashed (``remap_history``). Both give the
        same table.
        """
        ids = np.ascontiguousarray(ids, dtype=np.int64)
        pi = np.ascontiguousarray(pi, dtype=np.int64)
        pj = np.ascontiguousarray(pj, dtype=np.int64)
        id_i = ids[pi]
        id_j = ids[pj]
        old_keys, old_sign = self.keys, self.sign
        ft, d0, slip, active = self.ft, self.d0, self.slip, self.active
        same_rows = self.row_ids is not None and same_values(self.row_ids, ids)
        self._alloc(len(pi))
        self.keys = np.empty((len(pi), 2), dtype=np.int64)
        self.sign = np.empty(len(pi))
        if len(old_keys) == 0:
            old_keys = np.zeros((0, 2), dtype=np.int64)
            old_sign = np.zeros(0)
            active = np.zeros(0, dtype=np.bool_)
        new = (self.keys, self.sign, self.ft, self.d0, self.slip, self.active)
        if same_rows:
            remap_history_rows(self.rows[:, 0], self.rows[:, 1], old_sign, ft, d0,
                               slip, active, len(ids), pi, pj, id_i, id_j, *new)
        else:
            remap_history(old_keys, old_sign, ft, d0, slip, active, id_i, id_j,
                          *new)
        self.row_ids = ids.copy()
        self.rows = np.stack([pi, pj], axis=1)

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
        return sum(a.nbytes for a in (self.ft, self.d0, self.slip, self.active,
                                      self.new_ft, self.new_d0, self.new_slip,
                                      self.new_active, self.keys, self.sign,
                                      self.rows)) + \
            (0 if self.row_ids is None else self.row_ids.nbytes)
