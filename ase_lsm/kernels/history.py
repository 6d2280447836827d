"""Carry contact history to a rebuilt pair list, in O(pairs).

The committed history of a contact is keyed by its particles' global ids
``(lo, hi)``, lo < hi (``state/contacts.py``). After a rebuild each new pair row
looks its key up in an open-addressing hash table of the old active rows (linear
probing, capacity a power of two >= 2 x the active rows), instead of sorting the
old keys and binary-searching them: one pass over each list, no temporaries of the
lists' size beyond the table.

History lives in *slots*, not pair rows (``state/contacts.py``): ``slot[m]`` is
row m's index into the columns ``ft, d0, slip``, 0 where the row has no contact (a
row is active exactly where its slot is not 0). A remap gives the new rows that find
their history consecutive slots from ``count[0]`` on, in row order, and slot 0 to
the others (``new_slot``), so that the columns hold the touching pairs densely.
"""
import numpy as np
from numba import njit

from .neighbors import order_before, pair_order_key

_EMPTY = -1


@njit(cache=True, inline="always")
def _slot(lo, hi, mask):
    # 64-bit mix of the two ids (splitmix64 finaliser on lo * phi + hi)
    h = np.uint64(lo) * np.uint64(0x9E3779B97F4A7C15) + np.uint64(hi)
    h ^= h >> np.uint64(31)
    h *= np.uint64(0xBF58476D1CE4E5B9)
    h ^= h >> np.uint64(29)
    return np.int64(h & np.uint64(mask))


@njit(cache=True, inline="always")
def _key(m, id_i, id_j):
    """Row m's canonical key (lo, hi) and orientation sign."""
    a = id_i[m]
    b = id_j[m]
    if a <= b:
        return a, b, 1.0
    return b, a, -1.0


@njit(cache=True, inline="always")
def _carry(t, m, sg, old_sg, old_slot, ft, d0, slip, new_slot, count, new_ft, new_d0,
           new_slip):
    """Old row t's history into new row m, at the next free slot, turned to the
    new row's orientation (``old_sg * sg``: the rows' orientation signs). Past the
    end of the columns only counted (``count[0]``; the row gets slot 0): the caller
    grows them and remaps again (the hash path can give one old contact to several
    new rows, a particle held twice)."""
    s = count[0]
    count[0] = s + 1
    if s >= new_ft.shape[0]:
        new_slot[m] = 0
        return
    new_slot[m] = s
    o = old_slot[t]
    turn = old_sg * sg
    for d in range(3):
        new_ft[s, d] = ft[o, d] * turn
        new_d0[s, d] = d0[o, d] * turn
    new_slip[s] = slip[o]


@njit(cache=True, inline="always")
def _no_history(m, new_slot):
    """New row m starts without history (slot 0)."""
    new_slot[m] = 0


@njit(cache=True)
def remap_history(old_keys, old_sign, old_slot, ft, d0, slip, id_i, id_j,
                  new_slot, count, new_ft, new_d0, new_slip):
    """Attach the old active rows' history to the new rows (given by global ids).

    Old row k's history is in slot ``old_slot[k]`` of ``ft, d0, slip`` (0: none). A
    new row whose key (lo, hi) was active before gets the next slot (``new_slot``,
    from ``count[0]``) with ``new_ft``, ``new_d0`` turned to the row's orientation
    (``old_sign * new_sign``, a row's sign being +1 if id_i <= id_j else -1) and
    ``new_slip``; every other row gets slot 0 (no history). If an old key appears
    twice (never in a half list), the first active row wins. Returns the number of
    rows that found their history.
    """
    n_act = 0
    for k in range(old_slot.shape[0]):
        if old_slot[k] != 0:
            n_act += 1
    cap = 16
    while cap < 2 * n_act:
        cap *= 2
    mask = cap - 1
    # slots (row, lo, hi) side by side: one cache line per probe
    table = np.full((cap, 3), _EMPTY, dtype=np.int64)
    for k in range(old_slot.shape[0]):
        if old_slot[k] == 0:
            continue
        lo = old_keys[k, 0]
        hi = old_keys[k, 1]
        s = _slot(lo, hi, mask)
        while True:
            if table[s, 0] == _EMPTY:
                table[s, 0] = k
                table[s, 1] = lo
                table[s, 2] = hi
                break
            if table[s, 1] == lo and table[s, 2] == hi:
                break
            s = (s + 1) & mask
    found = 0
    for m in range(id_i.shape[0]):
        lo, hi, sg = _key(m, id_i, id_j)
        hit = False
        s = _slot(lo, hi, mask)
        while n_act:
            t = table[s, 0]
            if t == _EMPTY:
                break
            if table[s, 1] == lo and table[s, 2] == hi:
                _carry(t, m, sg, old_sign[t], old_slot, ft, d0, slip, new_slot,
                       count, new_ft, new_d0, new_slip)
                found += 1
                hit = True
                break
            s = (s + 1) & mask
        if not hit:
            _no_history(m, new_slot)
    return found


@njit(cache=True)
def remap_history_merged(old_ri, old_rj, old_slot, ft, d0, slip, key, pi,
                         pj, new_slot, count, new_ft, new_d0, new_slip):
    """:func:`remap_history_rows` for two lists in the canonical order of ``key``
    (``neighbors.canonical_pair_order``, compared by ``neighbors.pair_order_key``;
    the old rows are those of the last list,
    the new ones of the rebuilt list, over the same particle rows): one merge of the
    two sequences, no buckets. Returns the number of rows that found their history,
    or -1 if either list turns out not to be in that order, or an old row names no
    particle (what was written is then to be discarded: the caller takes
    :func:`remap_history_rows`, with ``count`` as it was)."""
    n_old = old_slot.shape[0]
    s = 0
    found = 0
    c0 = c1 = c2 = c3 = np.int64(0)
    if n_old:
        if old_ri[0] < 0 or old_rj[0] < 0:
            return -1
        c0, c1, c2, c3 = pair_order_key(old_ri[0], old_rj[0], key)
    q0 = q1 = q2 = q3 = np.int64(-1)
    for m in range(pi.shape[0]):
        t0, t1, t2, t3 = pair_order_key(pi[m], pj[m], key)
        if m and not order_before(q0, q1, q2, q3, t0, t1, t2, t3):
            return -1                   # the new list is not in canonical order
        q0, q1, q2, q3 = t0, t1, t2, t3
        while s < n_old and order_before(c0, c1, c2, c3, t0, t1, t2, t3):
            s += 1
            if s < n_old:
                if old_ri[s] < 0 or old_rj[s] < 0:
                    return -1
                p0, p1, p2, p3 = c0, c1, c2, c3
                c0, c1, c2, c3 = pair_order_key(old_ri[s], old_rj[s], key)
                if not order_before(p0, p1, p2, p3, c0, c1, c2, c3):
                    return -1           # the old rows are not in canonical order
        if (s < n_old and old_slot[s] != 0 and c0 == t0 and c1 == t1 and c2 == t2
                and c3 == t3):
            _carry(s, m, 1.0 if old_ri[s] == pi[m] else -1.0, 1.0, old_slot, ft, d0,
                   slip, new_slot, count, new_ft, new_d0, new_slip)
            found += 1
        else:
            _no_history(m, new_slot)
    # the old rows not reached: their order too (a table out of order must not pass
    # for a merge that merely found little)
    while s + 1 < n_old:
        s += 1
        if old_ri[s] < 0 or old_rj[s] < 0:
            return -1
        p0, p1, p2, p3 = c0, c1, c2, c3
        c0, c1, c2, c3 = pair_order_key(old_ri[s], old_rj[s], key)
        if not order_before(p0, p1, p2, p3, c0, c1, c2, c3):
            return -1
    return found


@njit(cache=True)
def remap_history_rows(old_ri, old_rj, old_slot, ft, d0, slip, n_rows, pi,
                       pj, new_slot, count, new_ft, new_d0, new_slip):
    """:func:`remap_history` when the particle rows are those of the old list
    (``old_ri, old_rj``: its local rows): the old active rows are bucketed by their
    lower row (a counting sort, CSR) and each new row (``pi, pj``) scans the bucket
    of its lower row. The same result as matching global ids, with the lists'
    locality (no hashing, no ids: a row that lists the pair the other way round is
    turned, as ``old_sign * new_sign`` does). Slots as :func:`remap_history`.
    Returns the number of rows that found their history. An old row with a
    negative row (a particle no longer held, ``ContactTable`` after a migration) is
    skipped."""
    start = np.zeros(n_rows + 1, dtype=np.int64)
    n_old = old_slot.shape[0]
    for k in range(n_old):
        if old_slot[k] != 0 and old_ri[k] >= 0 and old_rj[k] >= 0:
            start[min(old_ri[k], old_rj[k]) + 1] += 1
    for a in range(n_rows):
        start[a + 1] += start[a]
    fill = start[:n_rows].copy()
    entry = np.empty(start[n_rows], dtype=np.int64)
    for k in range(n_old):
        if old_slot[k] != 0 and old_ri[k] >= 0 and old_rj[k] >= 0:
            a = min(old_ri[k], old_rj[k])
            entry[fill[a]] = k
            fill[a] += 1
    found = 0
    for m in range(pi.shape[0]):
        lo = min(pi[m], pj[m])
        hi = max(pi[m], pj[m])
        hit = False
        for e in range(start[lo], start[lo + 1]):
            t = entry[e]
            if max(old_ri[t], old_rj[t]) == hi:
                _carry(t, m, 1.0 if old_ri[t] == pi[m] else -1.0, 1.0, old_slot, ft,
                       d0, slip, new_slot, count, new_ft, new_d0, new_slip)
                found += 1
                hit = True
                break
        if not hit:
            _no_history(m, new_slot)
    return found


@njit(cache=True)
def canonical_history(ri, rj, row_ids, slot, ft, d0, slip, lo, hi, ft_out, d0_out,
                      slip_out):
    """The active rows (rows ``ri, rj`` of particles with ids ``row_ids``, their
    vectors in slots ``slot``) in the canonical orientation, lower id -> higher id,
    in row order: ``lo, hi``, ``ft`` and ``d0`` turned (x -1 where the row runs the
    other way), ``slip``. The outputs have one row per active row."""
    c = 0
    for k in range(slot.shape[0]):
        t = slot[k]
        if t == 0:
            continue
        a = row_ids[ri[k]]
        b = row_ids[rj[k]]
        sg = 1.0 if a <= b else -1.0
        lo[c] = min(a, b)
        hi[c] = max(a, b)
        for d in range(3):
            ft_out[c, d] = ft[t, d] * sg
            d0_out[c, d] = d0[t, d] * sg
        slip_out[c] = slip[t]
        c += 1


@njit(cache=True)
def fresh_keys(kb, kr):
    """Indices, in order, of the entries of ``kr`` whose value is neither in ``kb``
    nor earlier in ``kr`` (int64 keys; one open-addressing set of both, linear
    probing as :func:`remap_history`)."""
    n = kb.shape[0] + kr.shape[0]
    cap = 16
    while cap < 2 * n:
        cap *= 2
    mask = cap - 1
    used = np.zeros(cap, dtype=np.bool_)
    slot = np.empty(cap, dtype=np.int64)
    out = np.empty(kr.shape[0], dtype=np.int64)
    c = 0
    for t in range(n):
        v = kb[t] if t < kb.shape[0] else kr[t - kb.shape[0]]
        s = _slot(v, 0, mask)
        while used[s] and slot[s] != v:
            s = (s + 1) & mask
        if not used[s]:
            used[s] = True
            slot[s] = v
            if t >= kb.shape[0]:
                out[c] = t - kb.shape[0]
                c += 1
    return out[:c]


@njit(cache=True)
def touching_history(ri, rj, row_ids, slot, ft, d0, slip, mark):
    """:func:`canonical_history` of the active rows with an end on a marked
    particle row (``mark``, bool per particle row): the contacts that travel with
    leaving particles at an MPI migration, found in one pass over the rows without
    exporting the others. Returns ``lo, hi, ft, d0, slip``."""
    picked = np.zeros_like(slot)        # the slots of the rows that travel, else 0
    c = 0
    for k in range(slot.shape[0]):
        if slot[k] == 0:
            continue
        if mark[ri[k]] or mark[rj[k]]:
            picked[k] = slot[k]
            c += 1
    lo = np.empty(c, dtype=np.int64)
    hi = np.empty(c, dtype=np.int64)
    ft_out = np.empty((c, 3))
    d0_out = np.empty((c, 3))
    slip_out = np.empty(c, dtype=np.bool_)
    canonical_history(ri, rj, row_ids, picked, ft, d0, slip, lo, hi, ft_out, d0_out,
                      slip_out)
    return lo, hi, ft_out, d0_out, slip_out
