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


def merge(kind, blocks, sort=True):
    """Concatenate blocks of one kind and keep one row per key (the first seen).

    ``sort``: rows ordered by key (bond and pair tables are kept so); otherwise the
    order of first appearance.
    """
    cat = concat(blocks)
    if not cat or kind not in KEYS:
        return cat
    keys = KEYS[kind]
    n = nrows(cat)
    if n < 2:
        return cat
    order = np.lexsort(tuple(cat[k] for k in reversed(keys)))   # stable
    first = np.ones(n, dtype=bool)
    sk = [cat[k][order] for k in keys]
    first[1:] = np.zeros(n - 1, dtype=bool)
    for s in sk:
        first[1:] |= s[1:] != s[:-1]
    rows = order[first]
    if not sort:
        rows = np.sort(rows)
    return take(cat, rows)


def touching(kind, block, ids):
    """Rows of ``block`` with a key particle among ``ids`` (bool mask)."""
    if not block:
        return np.zeros(0, dtype=bool)
    return np.logical_or.reduce([np.isin(block[k], ids) for k in KEYS[kind]])


def held(kind, block, ids):
    """Rows a process holding particles ``ids`` keeps: a bond or contact with an end
    among them, a particle row that is one of them."""
    return touching(kind, block, ids)
