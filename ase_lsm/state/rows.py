"""Keyed row blocks of effect state: merge, select and order them by global id.

An effect's :meth:`~ase_lsm.effects.base.Runtime.state` is made of blocks, each a
dict of equally long columns keyed by global particle ids:

========== ============ =================================================
kind       key columns  one row per
========== ============ =================================================
bond       id_i, id_j   bond (id_i < id_j)
pair       lo, hi       contact with history (lo < hi)
particle   id           particle
global     -            (scalars and small arrays, the same on every rank)
========== ============ =================================================

The framework moves these without knowing what the columns mean: checkpoints gather
them to one process (:func:`merge`), MPI migration sends the rows that touch leaving
particles (:func:`touching`) and keeps the rows a rank must hold (:func:`held`).
"""
import numpy as np

from ..kernels.history import fresh_keys

KEYS = {"bond": ("id_i", "id_j"), "pair": ("lo", "hi"), "particle": ("id",)}


def nrows(block):
    return len(next(iter(block.values()))) if block else 0


def take(block, rows):
    return {k: np.ascontiguousarray(v[rows]) for k, v in block.items()}


def concat(blocks):
    blocks = [b for b in blocks if b]
    if not blocks:
        return {}
    return {k: np.ascontiguousarray(np.concatenate([b[k] for b in blocks]))
            for k in blocks[0]}


def merge(kind, blocks):
    """Concatenate blocks of one kind and keep one row per key (the first seen),
    ordered by key (bond and pair tables are kept so)."""
    cat = concat(blocks)
    if not cat or kind not in KEYS:
        return cat
    keys = KEYS[kind]
    n = nrows(cat)
    if n < 2:
        return cat
    order = np.lexsort(tuple(cat[k] for k in reversed(keys)))   # stable
    first = np.ones(n, dtype=bool)
    for k in keys:
        s = cat[k][order]
        if k == keys[0]:
            first[1:] = s[1:] != s[:-1]
        else:
            first[1:] |= s[1:] != s[:-1]
    return take(cat, order[first])


# ------------------------------------------------------------------ fast paths
# (migration at every rebuild: the blocks hold every bond of a rank, the rows that
# move are few; these keep the work O(rows) with small constants and no sorting)

def id_mask(ids, values):
    """Bool mask: which entries of ``values`` are among ``ids`` (``np.isin``).

    A dense lookup table over the id range when it is not much larger than the
    arrays (ids are normally 0..N-1), else ``np.isin``."""
    values = np.asarray(values)
    ids = np.asarray(ids)
    if not len(values) or not len(ids):
        return np.zeros(len(values), dtype=bool)
    lo = min(int(ids.min()), int(values.min()))
    hi = max(int(ids.max()), int(values.max()))
    span = hi - lo + 1
    if span <= max(4 * (len(values) + len(ids)), 1 << 16):
        flag = np.zeros(span, dtype=bool)
        flag[ids - lo] = True
        return flag[values - lo]
    return np.isin(values, ids)


def touching(kind, block, ids):
    """Rows of ``block`` with a key particle among ``ids`` (bool mask): the rows a
    process holding particles ``ids`` keeps, and those that travel with them."""
    if not block:
        return np.zeros(0, dtype=bool)
    keys = KEYS[kind]
    m = id_mask(ids, block[keys[0]])
    for k in keys[1:]:
        m |= id_mask(ids, block[k])
    return m


def _combined_key(kind, block, span):
    keys = KEYS[kind]
    if len(keys) == 1:
        return block[keys[0]].astype(np.int64)
    return block[keys[0]].astype(np.int64) * span + block[keys[1]].astype(np.int64)


def _key_span(kind, blocks):
    """Factor for a single int64 key of two id columns (None if it could overflow or
    ids are negative)."""
    hi, lo = 0, 0
    for b in blocks:
        if b and nrows(b):
            for k in KEYS[kind]:
                hi = max(hi, int(b[k].max()))
                lo = min(lo, int(b[k].min()))
    if lo < 0:
        return None
    span = hi + 1
    if len(KEYS[kind]) == 2 and span > 3_000_000_000:
        return None
    return span


def update(kind, base, received, drop):
    """``base`` minus the rows ``drop`` (bool mask), plus the rows of ``received``
    whose key is not in it, in key order: the same as
    ``take(m, held rows)`` of ``merge(kind, [base] + received)`` when ``base`` is
    sorted by key with unique keys (a bond table always is) and the dropped rows are
    the rows no longer held.

    Cost O(rows of base) copies per column, no sort of the base. Falls back to
    :func:`merge` when ``base`` is not sorted-unique or the keys do not fit one int64.
    Returns the new block (``base`` itself when nothing changes).
    """
    received = [r for r in received if r and nrows(r)]
    nd = int(np.count_nonzero(drop)) if len(drop) else 0
    if not received and not nd:
        return base
    if not base:
        return merge(kind, received)
    span = _key_span(kind, [base] + received)
    if span is None or kind not in KEYS:
        return _fallback(kind, base, received, drop)
    kb = _combined_key(kind, base, span)
    if len(kb) > 1 and not np.all(kb[1:] > kb[:-1]):
        return _fallback(kind, base, received, drop)
    if nd:
        keep = ~drop
        kb = kb[keep]
        base = {k: v[keep] for k, v in base.items()}
    if not received:
        return {k: np.ascontiguousarray(v) for k, v in base.items()}
    rc = concat(received)
    kr = _combined_key(kind, rc, span)
    kr_u, first = np.unique(kr, return_index=True)    # first seen wins, as merge
    pos = np.searchsorted(kb, kr_u)
    present = np.zeros(len(kr_u), dtype=bool)
    inside = pos < len(kb)
    present[inside] = kb[pos[inside]] == kr_u[inside]
    new = first[~present]
    pos = pos[~present]
    if not len(new):
        return {k: np.ascontiguousarray(v) for k, v in base.items()}
    return {k: np.insert(v, pos, rc[k][new], axis=0) for k, v in base.items()}


def extend(kind, base, received):
    """``base`` (unique keys, any order) plus the rows of ``received`` whose key is
    neither in it nor seen before among them (the first seen wins, as
    :func:`merge`): one row per key, the base rows first in their order, then the
    new rows. For blocks whose order carries no meaning (a contact table is attached
    to its pair list by key), without sorting the base."""
    received = [r for r in received if r and nrows(r)]
    if not received:
        return base
    if not base:
        return merge(kind, received)
    span = _key_span(kind, [base] + received)
    if span is None:
        return merge(kind, [base] + received)
    rc = concat(received)
    new = fresh_keys(_combined_key(kind, base, span), _combined_key(kind, rc, span))
    if not len(new):
        return base
    return {k: np.ascontiguousarray(np.concatenate([v, rc[k][new]]))
            for k, v in base.items()}


def _fallback(kind, base, received, drop):
    b = take(base, np.flatnonzero(~drop)) if len(drop) and drop.any() else base
    return merge(kind, [b] + received)
