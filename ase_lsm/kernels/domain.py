"""Domain decomposition kernels: the owner rank of each position on a regular grid,
bond ends mapped from global ids to rows (one pass each), the rows a rank keeps
at a migration (:func:`take_rows`), and interactions' costs added to their ends
(:func:`add_end_costs`, load balancing by work)."""
import numpy as np
from numba import njit


@njit(cache=True)
def owner_ranks(x, grid, lo, width, per, length, out):
    """``out[a]``: the rank owning ``x[a]`` (``ase_lsm.parallel.decomposition``).

    Along each cut axis d the coordinate is wrapped into ``[0, L_d)`` on a periodic
    axis (``x - L floor(x / L)``), its slab is ``floor((x - lo) / width)`` clipped to
    ``[0, grid_d - 1]`` (the edge slabs of an open axis extend to infinity), and a
    non-finite coordinate counts as slab 0. Rank = ``(cx * gy + cy) * gz + cz``."""
    s = (grid[1] * grid[2], grid[2], 1)
    for a in range(x.shape[0]):
        r = 0
        for d in range(3):
            g = grid[d]
            if g == 1:
                continue
            xd = x[a, d]
            if per[d]:
                ln = length[d]
                xd = xd - ln * np.floor(xd / ln)
            c = np.floor((xd - lo[d]) / width[d])
            k = 0
            if c >= g:
                k = g - 1 if np.isfinite(c) else 0
            elif c > 0.0:
                k = int(c)
            r += k * s[d]
        out[a] = r


@njit(cache=True)
def owner_ranks_cut(x, grid, cuts, per, length, out):
    """:func:`owner_ranks` for slabs of any widths: ``cuts`` holds the slab bounds of
    the three axes one after the other (``grid[d] + 1`` values each); a coordinate's
    slab along d is the last k with ``cuts_d[k] <= x`` (clipped to ``[0, grid_d - 1]``;
    a non-finite coordinate counts as slab 0)."""
    s = (grid[1] * grid[2], grid[2], 1)
    for a in range(x.shape[0]):
        r = 0
        off = 0
        for d in range(3):
            g = grid[d]
            if g > 1:
                xd = x[a, d]
                if per[d]:
                    ln = length[d]
                    xd = xd - ln * np.floor(xd / ln)
                k = 0
                if np.isfinite(xd):
                    while k < g - 1 and cuts[off + k + 1] <= xd:
                        k += 1
                r += k * s[d]
            off += g + 1
        out[a] = r


@njit(cache=True)
def localize_dense(ids, lo, id_i, id_j, allow_missing, where, out_i, out_j):
    """Rows of the bond ends ``id_i``, ``id_j`` among ``ids`` through a position-of-id
    table ``where`` (length: the id span from ``lo``), as ``BondTable.localize``'s
    dense path. A row of ``allow_missing`` (length 0: none) may lack one end: the
    absent end then gets the present end's row.

    Returns -1 if every end was found, -2 if ``ids`` has a duplicate, else the first
    bond row with an end missing (the caller then reports, nothing is to be used)."""
    for k in range(where.shape[0]):
        where[k] = -1
    for a in range(ids.shape[0]):
        s = ids[a] - lo
        if where[s] >= 0:
            return -2
        where[s] = a
    use_missing = allow_missing.shape[0] == id_i.shape[0]
    first_bad = -1
    for b in range(id_i.shape[0]):
        pi = where[id_i[b] - lo]
        pj = where[id_j[b] - lo]
        if pi < 0 or pj < 0:
            if use_missing and allow_missing[b] and (pi >= 0 or pj >= 0):
                if pi < 0:
                    pi = pj
                else:
                    pj = pi
            elif first_bad < 0:
                first_bad = b
        out_i[b] = pi
        out_j[b] = pj
    return first_bad


def take_rows(src, rows, out):
    """out = src[rows] along the first axis (``np.take(src, rows, axis=0, out=out)``),
    by a numba loop for 1D and 2D arrays of bools, ints and floats, which numpy's
    take on narrow 2D rows is 4x slower than (2.3 against 0.6 ms for the ten arrays
    of 2.6e4 rotating particles); other arrays (a user's strings, 3D) by numpy."""
    if (src.dtype.kind in "biuf" and src.dtype == out.dtype and src.ndim in (1, 2)
            and src.flags.c_contiguous and out.flags.c_contiguous
            and out.shape == (len(rows),) + src.shape[1:]):
        if src.ndim == 1:
            _take_rows_1d(src, rows, out)
        else:
            _take_rows_2d(src, rows, out)
    else:
        np.take(src, rows, axis=0, out=out)
    return out


@njit(cache=True)
def _take_rows_1d(src, rows, out):
    for r in range(rows.shape[0]):
        out[r] = src[rows[r]]


@njit(cache=True)
def _take_rows_2d(src, rows, out):
    for r in range(rows.shape[0]):
        a = rows[r]
        for c in range(src.shape[1]):
            out[r, c] = src[a, c]


@njit(cache=True)
def add_end_costs(w, i, j, on, m, half):
    """``w[e] += half`` for each end ``e`` of the first ``m`` interactions ``(i, j)``
    with ``on`` nonzero (``on`` of length 0: all of them) that is one of ``w``'s
    rows (``e < len(w)``: under MPI the ghosts' halves are their owners'). One
    pass, no temporaries."""
    n = w.shape[0]
    every = on.shape[0] == 0
    for b in range(m):
        if every or on[b]:
            a = i[b]
            if 0 <= a < n:
                w[a] += half
            a = j[b]
            if 0 <= a < n:
                w[a] += half
