"""Cell lists and Verlet pair lists (linear in N), plus the half-skin rebuild test.

Binning: cell index c_d = floor((x_d - origin_d) / h_d). On a periodic axis x is first
wrapped into [0, L) (half-open, so a particle exactly at L goes to cell 0) and the grid
has ncell_d = floor(L / h_min) cells of size L / ncell_d >= h_min; on an open axis the
grid spans the particles' bounding box and an index is clamped into [0, ncell_d - 1].

Pairs: every unordered pair {i, j} with |d| < R_i + R_j + skin is listed once (i < j
by index, each distinct neighbour cell visited once even when a periodic axis has
fewer than 3 cells), with d the minimum-image separation.
"""
import numpy as np
from numba import njit

from .geometry import displacement2, separation_hoisted


@njit(cache=True)
def bounds(x, lo, hi):
    """lo, hi = x.min(axis=0), x.max(axis=0) of an (N >= 1, 3) array in one pass
    (numpy's strided reductions took ~1 ms each at 5e4 particles); NaN on an axis
    with a NaN, as numpy."""
    nan = np.zeros(3, dtype=np.bool_)
    for d in range(3):
        lo[d] = x[0, d]
        hi[d] = x[0, d]
    for a in range(x.shape[0]):
        for d in range(3):
            v = x[a, d]
            lo[d] = min(lo[d], v)
            hi[d] = max(hi[d], v)
            nan[d] |= v != v
    for d in range(3):
        if nan[d]:
            lo[d] = np.nan
            hi[d] = np.nan
    return lo, hi


@njit(cache=True)
def bin_particles(x, origin, h, ncell, per, box, cell_of, cell_start, order):
    """Counting sort of particles into cells.

    Writes cell_of (N,), cell_start (ncells + 1,), order (N,): the particles of cell c
    are order[cell_start[c]:cell_start[c + 1]].
    """
    n = x.shape[0]
    nc = ncell[0] * ncell[1] * ncell[2]
    for c in range(nc + 1):
        cell_start[c] = 0
    for a in range(n):
        idx = 0
        for d in range(3):
            xd = x[a, d]
            if per[d]:
                xd = xd - box[d] * np.floor(xd / box[d])
                ci = int(xd / h[d])
                if ci >= ncell[d]:     # xd rounded up to L: half-open [0, L)
                    ci = 0
            else:
                ci = int(np.floor((xd - origin[d]) / h[d]))
                if ci < 0:
                    ci = 0
                elif ci >= ncell[d]:
                    ci = ncell[d] - 1
            if d == 0:
                idx = ci
            else:
                idx = idx * ncell[d] + ci
        cell_of[a] = idx
        cell_start[idx + 1] += 1
    for c in range(nc):
        cell_start[c + 1] += cell_start[c]
    fill = cell_start[:nc].copy()
    for a in range(n):
        c = cell_of[a]
        order[fill[c]] = a
        fill[c] += 1


@njit(cache=True)
def _axis_offsets(nd, periodic):
    # distinct neighbour offsets along one axis
    if periodic and nd == 1:
        return np.array([0])
    if periodic and nd == 2:
        return np.array([0, 1])
    return np.array([-1, 0, 1])


@njit(cache=True, inline="always")
def _z_runs(cz, nz, periodic):
    """The z neighbour cells of cell row cz as at most two runs of consecutive
    cells (lo0..hi0, then lo1..hi1; hi1 < lo1 if there is one), in the order of
    :func:`_axis_offsets` (-1, 0, +1 with wrapping)."""
    if not periodic:
        return max(cz - 1, 0), min(cz + 1, nz - 1), 1, 0
    if nz == 1:
        return 0, 0, 1, 0
    if nz == 2:
        if cz == 0:
            return 0, 1, 1, 0
        return 1, 1, 0, 0
    if cz == 0:
        return nz - 1, nz - 1, 0, 1
    if cz == nz - 1:
        return nz - 2, nz - 1, 0, 0
    return cz - 1, cz + 1, 1, 0


@njit(cache=True)
def build_pairs(x, radius, skin, ncell, per, box, cell_of, cell_start, order,
                out_i, out_j):
    """Fill out_i/out_j with the pair list; returns the number of pairs found.

    A half stencil by cell index: particle i (in cell C) meets the particles after
    it in C and every particle of the distinct neighbour cells C' > C (each
    unordered pair of cells is visited once, from its lower cell, also where a
    periodic axis has fewer than 3 cells); a pair is stored as (min, max) of its
    rows. Against the full 27-cell stencil with a ``j > i`` test this halves the
    candidates (12.4 -> 8.7 ms for 5e4 spheres, the same pairs in another order).
    The candidates are read from copies of the positions and radii in cell order,
    and stored without a branch on the distance test: 9.2 -> 5.9 ms (the granular
    bench scene, 50,653 spheres) and 3.1 -> 1.9 ms (the 2D compression sample of
    ``bench walls``, 28,502 discs), the same pairs in the same order.

    If the return value exceeds len(out_i) the buffers were too small: only the first
    len(out_i) pairs were stored; the caller reallocates and calls again.
    """
    cap = out_i.shape[0]
    npair = 0
    # the positions and radii in cell order: a neighbour cell's particles are then
    # consecutive in memory (with the rows' order they are scattered over the
    # arrays: a cache miss per candidate at tens of thousands of particles)
    n = order.shape[0]
    xs = np.empty((n, 3))
    rs = np.empty(n)
    for s in range(n):
        a = order[s]
        xs[s, 0] = x[a, 0]
        xs[s, 1] = x[a, 1]
        xs[s, 2] = x[a, 2]
        rs[s] = radius[a]
    ox = _axis_offsets(ncell[0], per[0])
    oy = _axis_offsets(ncell[1], per[1])
    # scalars, not array reads: numba cannot prove that the stores into out_i/out_j
    # leave ncell/per/box unchanged, and re-reading them every candidate costs more
    # than the distance test
    nx, ny, nz = ncell[0], ncell[1], ncell[2]
    px, py, pz = per[0], per[1], per[2]
    lx, ly, lz = box[0], box[1], box[2]
    for s in range(order.shape[0]):
        i = order[s]
        c = cell_of[i]
        cz = c % nz
        col = c // nz
        cy = col % ny
        cx = col // ny
        xi = xs[s, 0]
        yi = xs[s, 1]
        zi = xs[s, 2]
        ri = rs[s]
        zlo0, zhi0, zlo1, zhi1 = _z_runs(cz, nz, pz)
        for a in range(ox.shape[0]):
            gx = cx + ox[a]
            if gx < 0:
                if not px:
                    continue
                gx += nx
            elif gx >= nx:
                if not px:
                    continue
                gx -= nx
            for b in range(oy.shape[0]):
                gy = cy + oy[b]
                if gy < 0:
                    if not py:
                        continue
                    gy += ny
                elif gy >= ny:
                    if not py:
                        continue
                    gy -= ny
                gcol = gx * ny + gy
                if gcol < col:
                    continue            # (visited from that column's cells)
                # the z neighbours of a column are consecutive cells, so their
                # particles are one run of `order` (two where z wraps); in i's own
                # column only the cells above C, and C itself after i
                own = gcol == col
                base = gcol * nz
                for seg in range(3):
                    if seg == 0:
                        if not own:
                            continue
                        t0 = s + 1
                        t1 = cell_start[c + 1]
                    elif seg == 1:
                        lo = max(zlo0, cz + 1) if own else zlo0
                        t0 = cell_start[base + lo]
                        t1 = cell_start[base + zhi0 + 1]
                    else:
                        if zhi1 < zlo1:
                            break
                        lo = max(zlo1, cz + 1) if own else zlo1
                        t0 = cell_start[base + lo]
                        t1 = cell_start[base + zhi1 + 1]
                    for t in range(t0, t1):
                        dx = xs[t, 0] - xi
                        dy = xs[t, 1] - yi
                        dz = xs[t, 2] - zi
                        if px:
                            dx -= lx * np.rint(dx * (1.0 / lx))
                        if py:
                            dy -= ly * np.rint(dy * (1.0 / ly))
                        if pz:
                            dz -= lz * np.rint(dz * (1.0 / lz))
                        rc = ri + rs[t] + skin
                        # without a branch on the distance test (a quarter to a
                        # half of the candidates pass: mispredicted often), the
                        # candidate is written where the next pair goes and
                        # counted if it is one
                        j = order[t]
                        if npair < cap:
                            out_i[npair] = min(i, j)
                            out_j[npair] = max(i, j)
                        npair += dx * dx + dy * dy + dz * dz < rc * rc
    return npair


@njit(cache=True)
def canonical_pair_order(pi, pj, m, key, kmin, nbuckets, out_i, out_j):
    """out_i/out_j[:m] = the pairs [:m] in canonical order, :func:`pair_order_key`:
    by the key of their lower-key end, then the key of the other end (ties, i.e.
    one key on two rows: by rows). ``key`` (rows,) int64 in [kmin, kmin +
    nbuckets): global ids, or any dense ranking of the rows. Each pair keeps its
    rows' orientation.

    Contact forces are summed in list order, so this order makes each particle's
    sum independent of when and from which positions the list was built (a rebuild
    one step earlier, a restart, other cells): only the set of touching pairs and
    their keys count. A counting sort over the keys and an insertion sort within
    each particle's few pairs: O(m + nbuckets)."""
    start = np.zeros(nbuckets + 1, dtype=np.int64)
    for k in range(m):
        k_lo, _, _, _ = pair_order_key(pi[k], pj[k], key)
        start[k_lo - kmin + 1] += 1
    for c in range(nbuckets):
        start[c + 1] += start[c]
    fill = start[:nbuckets].copy()
    for k in range(m):
        k_lo, _, _, _ = pair_order_key(pi[k], pj[k], key)
        c = k_lo - kmin
        out_i[fill[c]] = pi[k]
        out_j[fill[c]] = pj[k]
        fill[c] += 1
    for c in range(nbuckets):
        for t in range(start[c] + 1, start[c + 1]):
            a = out_i[t]
            b = out_j[t]
            t0, t1, t2, t3 = pair_order_key(a, b, key)
            u = t - 1
            while u >= start[c]:
                u0, u1, u2, u3 = pair_order_key(out_i[u], out_j[u], key)
                if order_before(u0, u1, u2, u3, t0, t1, t2, t3):
                    break
                out_i[u + 1] = out_i[u]
                out_j[u + 1] = out_j[u]
                u -= 1
            out_i[u + 1] = a
            out_j[u + 1] = b


@njit(cache=True, inline="always")
def pair_order_key(a, b, key):
    """The canonical sort key of the pair of rows (a, b): (key of the lower-key end,
    key of the other end, the other end's row, the lower end's row); equal keys:
    the lower row is the lower end."""
    ka = key[a]
    kb = key[b]
    if ka < kb or (ka == kb and a < b):
        return ka, kb, b, a
    return kb, ka, a, b


@njit(cache=True, inline="always")
def order_before(a0, a1, a2, a3, b0, b1, b2, b3):
    """(a0, a1, a2, a3) < (b0, b1, b2, b3), lexicographically (two
    :func:`pair_order_key`)."""
    if a0 != b0:
        return a0 < b0
    if a1 != b1:
        return a1 < b1
    if a2 != b2:
        return a2 < b2
    return a3 < b3


@njit(cache=True)
def touching_pairs_sorted(x, radius, tol, ncell, per, box, cell_of, cell_start, order,
                          out):
    """Pairs (i < j) with r <= (1 + tol)(R_i + R_j) into out (cap, 2), sorted by (i, j).

    Cells must be at least (1 + tol) 2 R_max wide. Returns the number of pairs; if it
    exceeds cap only the first cap were stored and the caller calls again with a
    larger buffer. Particles are visited in index order and each one's partners
    j > i are sorted (insertion sort of a handful), so the output is sorted without
    a global sort.
    """
    cap = out.shape[0]
    n = x.shape[0]
    m = 0
    ox = _axis_offsets(ncell[0], per[0])
    oy = _axis_offsets(ncell[1], per[1])
    oz = _axis_offsets(ncell[2], per[2])
    ny = ncell[1]
    nz = ncell[2]
    px, py, pz = per[0], per[1], per[2]
    lx, ly, lz = box[0], box[1], box[2]
    buf = np.empty(64, np.int64)
    for i in range(n):
        c = cell_of[i]
        cz = c % nz
        cy = (c // nz) % ny
        cx = c // (nz * ny)
        ri = radius[i]
        nb = 0
        for a in range(ox.shape[0]):
            gx = cx + ox[a]
            if px:
                gx %= ncell[0]
            elif gx < 0 or gx >= ncell[0]:
                continue
            for b in range(oy.shape[0]):
                gy = cy + oy[b]
                if py:
                    gy %= ncell[1]
                elif gy < 0 or gy >= ncell[1]:
                    continue
                for e in range(oz.shape[0]):
                    gz = cz + oz[e]
                    if pz:
                        gz %= ncell[2]
                    elif gz < 0 or gz >= ncell[2]:
                        continue
                    g = (gx * ny + gy) * nz + gz
                    for t in range(cell_start[g], cell_start[g + 1]):
                        j = order[t]
                        if j <= i:
                            continue
                        dx, dy, dz = separation_hoisted(x, i, j, px, py, pz,
                                                        lx, ly, lz)
                        r = np.sqrt(dx * dx + dy * dy + dz * dz)
                        if r <= (1.0 + tol) * (ri + radius[j]):
                            if nb == buf.shape[0]:
                                grown = np.empty(2 * nb, np.int64)
                                grown[:nb] = buf
                                buf = grown
                            buf[nb] = j
                            nb += 1
        for a in range(1, nb):
            v = buf[a]
            k = a - 1
            while k >= 0 and buf[k] > v:
                buf[k + 1] = buf[k]
                k -= 1
            buf[k + 1] = v
        for a in range(nb):
            if m < cap:
                out[m, 0] = i
                out[m, 1] = buf[a]
            m += 1
    return m


@njit(cache=True)
def max_displacement2(x, x_ref):
    """max_i |x_i - x_ref_i|^2 (raw, unwrapped coordinates)."""
    m = 0.0
    for a in range(x.shape[0]):
        d2 = displacement2(x, x_ref, a)
        if d2 > m:
            m = d2
    return m


@njit(cache=True)
def bond_csr(n, bi, bj, start, other, index):
    """Per-particle adjacency of the bond table, each bond listed once, under its
    smaller row (``other`` the larger; pairs of a pair list have i < j): the bonds of
    row a are ``index[start[a]:start[a + 1]]``, in table order."""
    nb = bi.shape[0]
    for a in range(n + 1):
        start[a] = 0
    for b in range(nb):
        start[min(bi[b], bj[b]) + 1] += 1
    for a in range(n):
        start[a + 1] += start[a]
    fill = start[:n].copy()
    for b in range(nb):
        i = bi[b]
        j = bj[b]
        lo = min(i, j)
        other[fill[lo]] = max(i, j)
        index[fill[lo]] = b
        fill[lo] += 1


@njit(cache=True)
def mark_bonded_pairs(pi, pj, npairs, start, other, index, pb):
    """pb[p] = index of the (first, in table order) bond joining pair p, or -1;
    pairs have pi < pj (:func:`bond_csr` lists a bond under its smaller row)."""
    for p in range(npairs):
        i = pi[p]
        j = pj[p]
        pb[p] = -1
        for t in range(start[i], start[i + 1]):
            if other[t] == j:
                pb[p] = index[t]
                break
