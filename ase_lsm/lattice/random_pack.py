"""Dense polydisperse random packings of discs (2D) or spheres (3D) for LSM samples.

Algorithm
---------
Constructive *insertion by tangency*, the geometric packing family of the open-front
/ "drop and touch" generators (Feng, Han & Owen 2003, Int. J. Numer. Meth. Eng. 56,
1115) and of the insertion generators used for Lattice Solid Model samples (Place &
Mora 2001; S. Abe's GenGeo). Apart from a seed cluster, every particle is placed so
that it *touches* ``dim`` objects (particles or box walls) exactly, so the packing is
one connected contact network, which is what a bond search with a small relative gap
tolerance needs.

The packing grows from a seed of ``dim`` mutually touching particles at a random place
(one particle if the box is too narrow for the cluster). One insertion attempt:

1. Draw a radius ``r`` (see *Radius distribution*) and a probe point ``P`` uniformly
   in a randomly chosen *active* cell of a cell grid (cells of size ~ 2 rmax).
2. *Projection onto the packing.* If a sphere of radius ``r`` at ``P`` would touch no
   particle, move ``P`` straight towards the particle with the nearest surface until
   it touches. The nearest particle is found on the grid: the local stencil first,
   then, if none is near, the occupied blocks of cells nearest first (only needed
   while the box is still mostly empty; the original expanding rings of cells visit
   every empty cell out to the packing, which made large packings quadratic, and
   give the same packings: ``_SEARCH = "rings"``).
3. *Vertex search.* Take the ``k = 6`` objects with the nearest surfaces and, for every
   ``dim``-subset, solve for the centres ``Q`` of the radius-``r`` spheres touching all
   members: ``|Q - c_j| = R_j + r`` for a particle, ``Q_a = r`` or ``L_a - r`` for a
   wall. Subtracting one sphere's equation from the others leaves ``dim - 1`` linear
   equations, i.e. a line ``Q(t) = Q0 + t u``, which is intersected with that sphere
   (a quadratic), so a subset gives at most two candidates. Subsets of walls only
   (corners) are skipped: every new particle touches at least one earlier particle,
   so the contact network is connected by construction. In 3D each (reference,
   object) equation is formed once per attempt (``_plane_rows``), not once for each
   of the subsets it occurs in (the same operations: the same packings).
4. Keep the candidates within ``h = 2 rmax`` of ``P`` (less in a periodic box narrower
   than 8 rmax) that lie inside the box; insert
   the one closest to ``P`` that overlaps no particle by more than
   ``overlap_tol * (R_i + R_j)`` (particles within ``r + rmax + h`` of ``P`` are
   checked).

An attempt with no valid candidate is a failure; ``30`` consecutive failures of probes
drawn in the same cell retire that cell, and the generator stops when every cell is
retired (or at ``max_particles``). Retiring cells instead of counting global failures
concentrates the late probes on the remaining gaps and keeps the total work O(N): an
attempt costs O(1) (a fixed stencil of cells), and there are ~10-20 per particle.

Memory access
-------------
The probes are uniformly random over the box, so beyond ~1e5 particles every
attempt's cells are cache misses. The random numbers of the next attempts are drawn
in advance (the same stream in the same order: the packing is unchanged) and the
cells of the next attempt are prefetched while the current one computes (see
:func:`_prefetch_stencil`); each cell keeps up to ``_SLOTS = 6`` particles inline,
cache-line aligned (a fuller cell, ~0.2%, is read through its linked list of
dependent loads). The candidate test tries first the particle that refused the
previous candidate. The gather writes every particle it tests into the next
row and counts it only when it is within reach (no branch on the distance to
mispredict: the gather took 27% less time), and an attempt makes one call for
all its 3D tangency subsets and inlines the overlap test (numba updates two
reference counts per array passed to a call: ~40 calls of ~10 arrays per attempt
cost ~15% of a packing). The kernels use numba's ``error_model="numpy"``: a float
division has no zero test of its own (a degenerate tangency gives inf / NaN
candidates, which every distance test refuses, instead of a ZeroDivisionError):
2.5% of the time at 1e5 particles. None of this changes a packing bit for bit.

Radius distribution
-------------------
Small particles fit into more gaps, so accepting every drawn ``r ~ U[rmin, rmax]``
would pile the radii up near ``rmin`` (for ``rmax = 2 rmin`` in 3D ~40% of them would
fall in the lowest fifth of the range). Radii are therefore drawn from a 16-bin
histogram with a cap: bin ``b`` has weight ``max(1.25 T - n_b, 0)``, where ``n_b`` is
the number of radii accepted in it so far and ``T = (n + 16) / 16`` its uniform share,
and ``r`` is uniform within the chosen bin; so no bin exceeds ``1.25 T + 1``. The upper
bins stay somewhat under-filled: the mean radius is ~1.46 rmin (2D) / 1.44 rmin (3D)
for ``rmax = 2 rmin`` instead of 1.5 rmin. The cap costs little density: packing
fractions are ~0.79 / 0.53 (2D / 3D, walls) with it, ~0.80 / 0.56 without it and
~0.76 / 0.49 with a strict cap of 1.0.

Results
-------
Radii in ``[rmin, 2 rmin]``, seed 0, one core of a shared 2-core machine, numba
cache warm (the first call in a fresh environment compiles for ~10 s):

====  ===========  =====  =====  ========  =================  ======
dim   box / rmin   pbc    N      packing   near contacts per  time
                                 fraction  particle
====  ===========  =====  =====  ========  =================  ======
2     206 x 206    no     4747   0.784     3.99               0.5 s
2     206 x 206    yes    4792   0.792     4.04               0.5 s
2     412 x 412    no     19111  0.789     4.02               2.6 s
3     51 x 51 x 51 no     5012   0.530     5.71               0.8 s
3     51 x 51 x 51 yes    5222   0.555     6.09               1.0 s
====  ===========  =====  =====  ========  =================  ======

"Near contacts" are pairs with a gap <= 1% of ``R_i + R_j``; nearly all of them are
exact tangencies (relative gap < 1e-9). Each placement creates ``dim`` contacts, so the
mean coordination is ~``2 dim`` (wall contacts not counted; 6.4 in 3D away from the
walls). No particle is isolated and the near-contact network is connected. Walls
loosen the packing near them, so small walled 3D boxes are less dense (0.51 for a
28 rmin cube). The largest empty sphere left is ~1.1 rmin (2D) / ~1.3 rmin (3D).
"""
import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from ..state.memory import refuse_huge
from .order import spatial_order
from .particles import make_particles

_PHI_MAX = {2: 0.9069, 3: 0.7405}   # densest packings: caps the particle count
_K_NEAR = {2: 6, 3: 6}              # objects considered for the tangency vertices
_NBIN = 16                          # radius histogram bins for the uniformity feedback
_SLACK = 0.25                       # a radius bin may hold 1.25x its uniform share
_FAIL_CELL = 30                     # failed attempts that retire a grid cell
#: bytes per particle of capacity: pos, rad, nxt in _pack, then the trimmed copies
#: and the ase.Atoms arrays (positions, numbers, masses, radius, lsm_id)
_BYTES_PER_CAP = 40 + 32 + 64


# ---------------------------------------------------------------------------------
# cell grid helpers
# ---------------------------------------------------------------------------------
@intrinsic
def _prefetch(typingctx, arr, idx):
    """Hint the CPU to load element ``idx`` (flat index) of C-contiguous ``arr``
    into the cache (LLVM ``llvm.prefetch``: read, keep in every level).

    A hint only: nothing waits for it and no value changes. The address is not
    checked (a prefetch never faults, and no load is made through it).
    """
    if not (isinstance(arr, types.Array) and arr.layout == "C"
            and isinstance(idx, types.Integer)):
        return None
    sig = types.void(arr, idx)

    def codegen(context, builder, signature, args):
        aryty, idxty = signature.args
        ary = context.make_array(aryty)(context, builder, args[0])
        i = context.cast(builder, args[1], idxty, types.intp)
        ptr = builder.gep(ary.data, [i])
        i8p = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32])
        # (the typed-pointer name; LLVM with opaque pointers remangles it to .p0)
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.prefetch.p0i8")
        builder.call(fn, [builder.bitcast(ptr, i8p), i32(0), i32(3), i32(1)])
        return context.get_dummy_value()

    return sig, codegen


@njit(cache=True, error_model="numpy")
def _cell_id(x, L, ncell, dim):
    """Flat cell index of point x (clamped into the grid)."""
    idx = 0
    for a in range(3):
        if a < dim:
            ci = int(x[a] / L[a] * ncell[a])
            if ci < 0:
                ci = 0
            elif ci >= ncell[a]:
                ci = ncell[a] - 1
        else:
            ci = 0
        idx = idx * ncell[a] + ci
    return idx


@njit(cache=True, error_model="numpy")
def _insert(i, pos, rad, head, nxt, L, ncell, dim, blk, blist, slots, count):
    """File particle i (pos[i], rad[i] set) in its cell: the cell's linked list, its
    inline slots (see :func:`_gather`), and mark the cell's block occupied (see
    :func:`_nearest_blocks`)."""
    c = _cell_id(pos[i], L, ncell, dim)
    nxt[i] = head[c]
    head[c] = i
    k = count[c]
    if k < slots.shape[1]:
        slots[c, k, 0] = pos[i, 0]
        slots[c, k, 1] = pos[i, 1]
        slots[c, k, 2] = pos[i, 2]
        slots[c, k, 3] = rad[i]
    count[c] = k + 1
    bs = blk[0]
    b = (((c // (ncell[1] * ncell[2])) // bs) * blk[2]
         + ((c // ncell[2]) % ncell[1]) // bs) * blk[3] + (c % ncell[2]) // bs
    if blk[5 + b] == 0:
        blk[5 + b] = 1
        blist[blk[4]] = b
        blk[4] += 1


@njit(cache=True, error_model="numpy")
def _axis_range(x, Rs, La, na, pa):
    """Cell range [lo, hi] along one axis covering x +- Rs; wrap says use modulo."""
    hc = La / na
    c = min(max(int(x / hc), 0), na - 1)
    m = int(math.ceil(Rs / hc))
    if pa:
        if 2 * m + 1 >= na:
            return 0, na - 1, False
        return c - m, c + m, True
    return max(c - m, 0), min(c + m, na - 1), False


@njit(cache=True, error_model="numpy")
def _gather(P, Rs, pos, rad, head, nxt, L, ncell, per, dim, gx, gr, slots, count):
    """Particles whose centre is within Rs of P: relative centres gx and radii gr.

    Every distinct cell is visited once, also when a periodic axis has fewer cells
    than the stencil. Returns the count.

    A cell holding at most ``slots.shape[1]`` particles is read from its inline
    slots (x, y, z, R contiguous: two cache lines, independent of the other cells'
    loads); a fuller one through its linked list (head, then pos, rad, nxt of each
    particle: a chain of dependent loads through particles stored in insertion
    order). Beyond ~1e5 particles the arrays outgrow the cache and that chain of
    misses was ~80% of a packing's time. The order of the gathered particles does
    not change the packing (the nearest objects are selected by value).
    """
    lo0, hi0, w0 = _axis_range(P[0], Rs, L[0], ncell[0], per[0])
    lo1, hi1, w1 = _axis_range(P[1], Rs, L[1], ncell[1], per[1])
    if dim == 3:
        lo2, hi2, w2 = _axis_range(P[2], Rs, L[2], ncell[2], per[2])
    else:
        lo2, hi2, w2 = 0, 0, False
    ng = 0
    Rs2 = Rs * Rs
    # the cell scan is written out here, not called per cell: a call passing arrays
    # costs numba two atomic reference-count updates per array, which made this
    # loop ~4x slower than its arithmetic (and the gather ~80% of a packing)
    px, py, pz = per[0], per[1], dim == 3 and per[2]
    lx, ly, lz = L[0], L[1], L[2]
    cap = gr.shape[0] - 1          # (the last row: where a rejected one is written)
    nslot = slots.shape[1]
    # cells whose box lies beyond Rs of P are skipped (the corners of the stencil:
    # ~half the particles tested); the margin keeps rounding of the cell bounds from
    # skipping a cell that holds a particle within Rs
    h0 = L[0] / ncell[0]
    h1 = L[1] / ncell[1]
    h2 = L[2] / ncell[2]
    lim2 = Rs2 * (1.0 + 1e-9) + 1e-9 * (h0 * h0 + h1 * h1)
    for ix in range(lo0, hi0 + 1):
        cx = ix % ncell[0] if w0 else ix
        # (no skipping along a periodic axis whose cells are all visited: the
        # nearest image would have to be taken)
        ex = 0.0 if (per[0] and not w0) else max(ix * h0 - P[0],
                                                 P[0] - (ix + 1) * h0, 0.0)
        ex2 = ex * ex
        if ex2 > lim2:
            continue
        for iy in range(lo1, hi1 + 1):
            cy = iy % ncell[1] if w1 else iy
            ey = 0.0 if (per[1] and not w1) else max(iy * h1 - P[1],
                                                     P[1] - (iy + 1) * h1, 0.0)
            exy2 = ex2 + ey * ey
            if exy2 > lim2:
                continue
            base = (cx * ncell[1] + cy) * ncell[2]
            for iz in range(lo2, hi2 + 1):
                cz = iz % ncell[2] if w2 else iz
                if dim == 3 and not (per[2] and not w2):
                    ez = max(iz * h2 - P[2], P[2] - (iz + 1) * h2, 0.0)
                    if exy2 + ez * ez > lim2:
                        continue
                c = base + cz
                kc = count[c]
                if kc <= nslot:
                    for k in range(kc):
                        dx = slots[c, k, 0] - P[0]
                        dy = slots[c, k, 1] - P[1]
                        dz = slots[c, k, 2] - P[2]
                        if px:
                            dx -= lx * np.floor(dx / lx + 0.5)
                        if py:
                            dy -= ly * np.floor(dy / ly + 0.5)
                        if pz:
                            dz -= lz * np.floor(dz / lz + 0.5)
                        # (written unconditionally into the next row, kept by
                        # counting it: no branch to mispredict on the distance)
                        gx[ng, 0] = dx
                        gx[ng, 1] = dy
                        gx[ng, 2] = dz
                        gr[ng] = slots[c, k, 3]
                        ng += np.int64((dx * dx + dy * dy + dz * dz <= Rs2)
                                       & (ng < cap))
                    continue
                j = head[c]
                while j >= 0:
                    dx = pos[j, 0] - P[0]
                    dy = pos[j, 1] - P[1]
                    dz = pos[j, 2] - P[2]
                    if px:
                        dx -= lx * np.floor(dx / lx + 0.5)
                    if py:
                        dy -= ly * np.floor(dy / ly + 0.5)
                    if pz:
                        dz -= lz * np.floor(dz / lz + 0.5)
                    gx[ng, 0] = dx
                    gx[ng, 1] = dy
                    gx[ng, 2] = dz
                    gr[ng] = rad[j]
                    ng += np.int64((dx * dx + dy * dy + dz * dz <= Rs2) & (ng < cap))
                    j = nxt[j]
    return ng


@njit(cache=True, error_model="numpy")
def _prefetch_stencil(P, Rs, L, ncell, per, dim, slots, count, lines):
    """Prefetch what :func:`_gather` (P, Rs) will read first: the count and inline
    slots of the cells it visits (the same cells, corners of the stencil skipped).

    Called for the *next* attempt, whose probe point is known in advance (its
    random numbers are drawn ahead, see :func:`_pack`): the ~70 cells of an attempt
    are scattered over the grid (the probes are uniformly random), so beyond ~1e5
    particles each was a cache miss waited for in turn. Each (x, y) column of the
    stencil is one contiguous run of cells along z.
    """
    lo0, hi0, w0 = _axis_range(P[0], Rs, L[0], ncell[0], per[0])
    lo1, hi1, w1 = _axis_range(P[1], Rs, L[1], ncell[1], per[1])
    if dim == 3:
        lo2, hi2, w2 = _axis_range(P[2], Rs, L[2], ncell[2], per[2])
    else:
        lo2, hi2, w2 = 0, 0, False
    h0 = L[0] / ncell[0]
    h1 = L[1] / ncell[1]
    lim2 = Rs * Rs * (1.0 + 1e-9) + 1e-9 * (h0 * h0 + h1 * h1)
    nd = slots.shape[1] * slots.shape[2]          # doubles per cell
    for ix in range(lo0, hi0 + 1):
        cx = ix % ncell[0] if w0 else ix
        ex = 0.0 if (per[0] and not w0) else max(ix * h0 - P[0],
                                                 P[0] - (ix + 1) * h0, 0.0)
        if ex * ex > lim2:
            continue
        for iy in range(lo1, hi1 + 1):
            cy = iy % ncell[1] if w1 else iy
            ey = 0.0 if (per[1] and not w1) else max(iy * h1 - P[1],
                                                     P[1] - (iy + 1) * h1, 0.0)
            if ex * ex + ey * ey > lim2:
                continue
            base = (cx * ncell[1] + cy) * ncell[2]
            for iz in range(lo2, hi2 + 1):
                c = base + (iz % ncell[2] if w2 else iz)
                if iz == lo2 or iz == hi2 or w2:
                    _prefetch(count, c)
                for q in range(lines):
                    _prefetch(slots, c * nd + 8 * q)


@njit(cache=True, error_model="numpy")
def _ring_cell(P, cx, cy, cz, pos, rad, head, nxt, L, ncell, per, dim, best, bdir):
    """Update the nearest-surface search with cell (cx, cy, cz) (unwrapped indices)."""
    if per[0]:
        cx %= ncell[0]
    elif cx < 0 or cx >= ncell[0]:
        return best
    if per[1]:
        cy %= ncell[1]
    elif cy < 0 or cy >= ncell[1]:
        return best
    if per[2]:
        cz %= ncell[2]
    elif cz < 0 or cz >= ncell[2]:
        return best
    j = head[(cx * ncell[1] + cy) * ncell[2] + cz]
    while j >= 0:
        dx = pos[j, 0] - P[0]
        dy = pos[j, 1] - P[1]
        dz = pos[j, 2] - P[2]
        if per[0]:
            dx -= L[0] * np.floor(dx / L[0] + 0.5)
        if per[1]:
            dy -= L[1] * np.floor(dy / L[1] + 0.5)
        if dim == 3 and per[2]:
            dz -= L[2] * np.floor(dz / L[2] + 0.5)
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        s = dist - rad[j]
        if s < best and dist > 0.0:
            best = s
            bdir[0] = dx / dist
            bdir[1] = dy / dist
            bdir[2] = dz / dist
        j = nxt[j]
    return best


@njit(cache=True, error_model="numpy")
def _nearest_ring(P, pos, rad, head, nxt, L, ncell, per, dim, rmax, best, bdir):
    """Smallest surface distance from P to a particle (expanding Chebyshev rings).

    ``best`` is the bound to beat (e.g. the nearest wall); bdir receives the unit vector
    towards the nearest particle's centre when one beats it. Cells reached twice
    through a periodic wrap are harmless (the minimum image is used).
    """
    hmin = 1e300
    kmax = 0
    for a in range(dim):
        hmin = min(hmin, L[a] / ncell[a])
        km = ncell[a] // 2 + 1 if per[a] else ncell[a]
        kmax = max(kmax, km)
    pc0 = min(max(int(P[0] / (L[0] / ncell[0])), 0), ncell[0] - 1)
    pc1 = min(max(int(P[1] / (L[1] / ncell[1])), 0), ncell[1] - 1)
    pc2 = min(max(int(P[2] / (L[2] / ncell[2])), 0), ncell[2] - 1) if dim == 3 else 0
    for k in range(kmax + 1):
        if (k - 1) * hmin - rmax > best:
            break
        kz = k if dim == 3 else 0
        for i in range(-k, k + 1):
            edge_i = abs(i) == k
            for j in range(-k, k + 1):
                if edge_i or abs(j) == k:
                    for l in range(-kz, kz + 1):
                        best = _ring_cell(P, pc0 + i, pc1 + j, pc2 + l, pos, rad, head,
                                          nxt, L, ncell, per, dim, best, bdir)
                elif kz > 0:
                    best = _ring_cell(P, pc0 + i, pc1 + j, pc2 - kz, pos, rad, head,
                                      nxt, L, ncell, per, dim, best, bdir)
                    best = _ring_cell(P, pc0 + i, pc1 + j, pc2 + kz, pos, rad, head,
                                      nxt, L, ncell, per, dim, best, bdir)
    return best


@njit(cache=True, error_model="numpy")
def _nearest_blocks(P, pos, rad, head, nxt, L, ncell, per, dim, rmax, best, bdir,
                    blk, blist, lb):
    """:func:`_nearest_ring`'s answer (the smallest surface distance from P to a
    particle, if below ``best``, and the direction bdir to that particle) from the
    occupied blocks of cells, nearest block first.

    The ring search visits every cell out to the nearest particle: while the box is
    still mostly empty that is most of the grid per call, which made a packing of
    1e6 particles quadratic. Here only occupied blocks (``blk[0]``^dim cells each)
    are visited, in order of the lower bound ``|P - block box| - rmax`` (minimum
    image), until the bound reaches ``best``. The minimum is the same number as the
    ring search's (both are exact); only among particles at exactly the same surface
    distance could the chosen direction differ (visit order). Layout of ``blk``:
    [block edge in cells, blocks along x, y, z, number of occupied blocks, one
    occupied flag per block]; ``blist[:blk[4]]`` lists the occupied blocks.
    """
    bs = blk[0]
    nb = blk[4]
    for t in range(nb):
        b = blist[t]
        bc = (b // (blk[2] * blk[3]), (b // blk[3]) % blk[2], b % blk[3])
        d2 = 0.0
        for a in range(dim):
            h = L[a] / ncell[a]
            lo = bc[a] * bs * h
            hi = min((bc[a] + 1) * bs, ncell[a]) * h
            x = P[a]
            d = max(lo - x, x - hi, 0.0)
            if per[a]:
                # the images of P one period away (minimum image)
                d = min(d, max(lo - (x - L[a]), (x - L[a]) - hi, 0.0),
                        max(lo - (x + L[a]), (x + L[a]) - hi, 0.0))
            d2 += d * d
        # 1e-12 relative: rounding must never prune a block holding the minimum
        lb[t] = math.sqrt(d2) * (1.0 - 1e-12) - rmax
    while True:
        m = -1
        low = best
        for t in range(nb):
            if lb[t] < low:
                low = lb[t]
                m = t
        if m < 0:
            return best
        lb[m] = 1e300
        b = blist[m]
        b0 = b // (blk[2] * blk[3])
        b1 = (b // blk[3]) % blk[2]
        b2 = b % blk[3]
        for cx in range(b0 * bs, min((b0 + 1) * bs, ncell[0])):
            for cy in range(b1 * bs, min((b1 + 1) * bs, ncell[1])):
                base = (cx * ncell[1] + cy) * ncell[2]
                for cz in range(b2 * bs, min((b2 + 1) * bs, ncell[2])):
                    j = head[base + cz]
                    while j >= 0:
                        dx = pos[j, 0] - P[0]
                        dy = pos[j, 1] - P[1]
                        dz = pos[j, 2] - P[2]
                        if per[0]:
                            dx -= L[0] * np.floor(dx / L[0] + 0.5)
                        if per[1]:
                            dy -= L[1] * np.floor(dy / L[1] + 0.5)
                        if dim == 3 and per[2]:
                            dz -= L[2] * np.floor(dz / L[2] + 0.5)
                        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
                        s = dist - rad[j]
                        if s < best and dist > 0.0:
                            best = s
                            bdir[0] = dx / dist
                            bdir[1] = dy / dist
                            bdir[2] = dz / dist
                        j = nxt[j]


# ---------------------------------------------------------------------------------
# tangency solver
# ---------------------------------------------------------------------------------
@njit(cache=True, inline="always", error_model="numpy")
def _plane(o, c0x, c0y, c0z, rho0, cc0, gx, gr, wall_ax, wall_val, r):
    """(a, b) of the linear equation ``a . Q = b`` of object o against the reference
    sphere (centre c0, radius rho0, cc0 = |c0|^2): for a particle, its sphere's
    equation minus the reference's; for a wall ``-1 - w``, its plane."""
    ax = ay = az = 0.0
    if o >= 0:
        rhoj = gr[o] + r
        ax = 2.0 * (gx[o, 0] - c0x)
        ay = 2.0 * (gx[o, 1] - c0y)
        az = 2.0 * (gx[o, 2] - c0z)
        bb = (rho0 * rho0 - rhoj * rhoj + gx[o, 0] * gx[o, 0]
              + gx[o, 1] * gx[o, 1] + gx[o, 2] * gx[o, 2] - cc0)
    else:
        w = -1 - o
        if wall_ax[w] == 0:
            ax = 1.0
        elif wall_ax[w] == 1:
            ay = 1.0
        else:
            az = 1.0
        bb = wall_val[w]
    return ax, ay, az, bb


@njit(cache=True, error_model="numpy")
def _touching(combo, nc, obj, gx, gr, wall_ax, wall_val, r, dim, out):
    """Centres Q (relative to P) of radius-r spheres touching the ``dim`` objects.

    obj[combo[i]] >= 0 is a gathered particle, < 0 a wall ``-1 - w`` with plane
    ``Q[wall_ax[w]] = wall_val[w]`` (already offset by r). At least one object must be a
    particle. Writes up to two rows of ``out``; returns their number.
    """
    ref = -1
    for i in range(nc):
        if obj[combo[i]] >= 0:
            ref = obj[combo[i]]
            break
    if ref < 0:
        # only walls (a corner): refused, so that every new particle touches an
        # earlier one and the contact network stays connected
        return 0
    c0x = gx[ref, 0]
    c0y = gx[ref, 1]
    c0z = gx[ref, 2]
    rho0 = gr[ref] + r
    cc0 = c0x * c0x + c0y * c0y + c0z * c0z
    # the dim - 1 linear equations a_e . Q = b_e
    a1x = a1y = a1z = b1 = 0.0
    a2x = a2y = a2z = b2 = 0.0
    ne = 0
    for i in range(nc):
        o = obj[combo[i]]
        if o == ref:
            continue
        ax, ay, az, bb = _plane(o, c0x, c0y, c0z, rho0, cc0, gx, gr, wall_ax,
                                wall_val, r)
        if ne == 0:
            a1x, a1y, a1z, b1 = ax, ay, az, bb
        else:
            a2x, a2y, a2z, b2 = ax, ay, az, bb
        ne += 1
    # the solution line Q(t) = q0 + t u
    if dim == 2:
        aa = a1x * a1x + a1y * a1y
        if aa < 1e-24 * (1.0 + cc0):
            return 0
        q0x = b1 * a1x / aa
        q0y = b1 * a1y / aa
        na = math.sqrt(aa)
        return _on_sphere(q0x, q0y, 0.0, -a1y / na, a1x / na, 0.0, c0x, c0y, c0z,
                          rho0, out)
    return _solve3(a1x, a1y, a1z, b1, a2x, a2y, a2z, b2, c0x, c0y, c0z, rho0, out)


@njit(cache=True, inline="always", error_model="numpy")
def _solve3(a1x, a1y, a1z, b1, a2x, a2y, a2z, b2, c0x, c0y, c0z, rho0, out):
    """The points of the line a1 . Q = b1, a2 . Q = b2 on the sphere |Q - c0| = rho0
    (3D); writes up to two rows of ``out``, returns their number."""
    ux = a1y * a2z - a1z * a2y
    uy = a1z * a2x - a1x * a2z
    uz = a1x * a2y - a1y * a2x
    n11 = a1x * a1x + a1y * a1y + a1z * a1z
    n22 = a2x * a2x + a2y * a2y + a2z * a2z
    n12 = a1x * a2x + a1y * a2y + a1z * a2z
    den = ux * ux + uy * uy + uz * uz
    if den <= 1e-12 * n11 * n22 or den == 0.0:
        return 0
    f1 = (b1 * n22 - b2 * n12) / den
    f2 = (b2 * n11 - b1 * n12) / den
    q0x = f1 * a1x + f2 * a2x
    q0y = f1 * a1y + f2 * a2y
    q0z = f1 * a1z + f2 * a2z
    nu = math.sqrt(den)
    return _on_sphere(q0x, q0y, q0z, ux / nu, uy / nu, uz / nu, c0x, c0y, c0z, rho0,
                      out)


@njit(cache=True, inline="always", error_model="numpy")
def _on_sphere(q0x, q0y, q0z, ux, uy, uz, c0x, c0y, c0z, rho0, out):
    """The points q0 + t u (u a unit vector) on the sphere |Q - c0| = rho0."""
    wx = q0x - c0x
    wy = q0y - c0y
    wz = q0z - c0z
    bu = wx * ux + wy * uy + wz * uz
    disc = bu * bu - (wx * wx + wy * wy + wz * wz - rho0 * rho0)
    if disc < 0.0:
        return 0
    sq = math.sqrt(disc)
    t = -bu - sq
    out[0, 0] = q0x + t * ux
    out[0, 1] = q0y + t * uy
    out[0, 2] = q0z + t * uz
    t = -bu + sq
    out[1, 0] = q0x + t * ux
    out[1, 1] = q0y + t * uy
    out[1, 2] = q0z + t * uz
    return 2 if sq > 0.0 else 1


@njit(cache=True, error_model="numpy")
def _plane_rows(k, obj, gx, gr, wall_ax, wall_val, r, rows):
    """The linear equations :func:`_touching` forms, once per attempt instead of once
    per subset: ``rows[i, j]`` = (a, b) of object j relative to the reference
    particle i (``a . Q = b``), for j > i when j is a particle (its sphere minus
    i's), for every j when j is a wall (its plane: the same for any reference). The
    same operations as :func:`_touching`'s, so the same numbers."""
    for i in range(k):
        ref = obj[i]
        if ref < 0:
            continue
        c0x = gx[ref, 0]
        c0y = gx[ref, 1]
        c0z = gx[ref, 2]
        rho0 = gr[ref] + r
        cc0 = c0x * c0x + c0y * c0y + c0z * c0z
        for j in range(k):
            o = obj[j]
            if j == i or (o >= 0 and j < i):
                continue
            ax, ay, az, bb = _plane(o, c0x, c0y, c0z, rho0, cc0, gx, gr, wall_ax,
                                    wall_val, r)
            rows[i, j, 0] = ax
            rows[i, j, 1] = ay
            rows[i, j, 2] = az
            rows[i, j, 3] = bb


@njit(cache=True, error_model="numpy")
def _touching_rows(i0, i1, i2, obj, gx, gr, r, rows, out):
    """:func:`_touching` of the 3D subset (i0 < i1 < i2) from :func:`_plane_rows`."""
    if obj[i0] >= 0:
        ref, e1, e2 = i0, i1, i2
    elif obj[i1] >= 0:
        ref, e1, e2 = i1, i0, i2
    elif obj[i2] >= 0:
        ref, e1, e2 = i2, i0, i1
    else:
        return 0                  # only walls (a corner): refused, as _touching
    o = obj[ref]
    return _solve3(rows[ref, e1, 0], rows[ref, e1, 1], rows[ref, e1, 2],
                   rows[ref, e1, 3], rows[ref, e2, 0], rows[ref, e2, 1],
                   rows[ref, e2, 2], rows[ref, e2, 3], gx[o, 0], gx[o, 1], gx[o, 2],
                   gr[o] + r, out)


@njit(cache=True, error_model="numpy")
def _vertices3(k, obj, gx, gr, r, rows, cand, P, h2, L, per, qbuf, dbuf):
    """The kept candidates (:func:`_keep`) of every 3-subset of the k nearest
    objects (:func:`_touching_rows`), in subset order; returns their number. One
    call per attempt: the two calls per subset passed ~10 arrays each, and numba
    updates two reference counts per array passed (~30% of an attempt)."""
    nbuf = 0
    for i0 in range(k):
        for i1 in range(i0 + 1, k):
            for i2 in range(i1 + 1, k):
                nq = _touching_rows(i0, i1, i2, obj, gx, gr, r, rows, cand)
                nbuf = _keep(cand, nq, P, r, h2, L, per, 3, qbuf, dbuf, nbuf)
    return nbuf


@njit(cache=True, error_model="numpy")
def _keep(cand, nq, P, r, h2, L, per, dim, qbuf, dbuf, nbuf):
    """Append the candidates within h of P that lie inside the walls to qbuf."""
    eps = 1e-9 * r
    for q in range(nq):
        d2 = cand[q, 0] ** 2 + cand[q, 1] ** 2 + cand[q, 2] ** 2
        if d2 > h2:
            continue
        ok = True
        for a in range(dim):
            if not per[a]:
                x = P[a] + cand[q, a]
                if x < r - eps or x > L[a] - r + eps:
                    ok = False
        if ok and nbuf < dbuf.shape[0]:
            for a in range(3):
                qbuf[nbuf, a] = cand[q, a]
            dbuf[nbuf] = d2
            nbuf += 1
    return nbuf


@njit(cache=True, inline="always", error_model="numpy")
def _too_close(qx, qy, qz, r, cx, cy, cz, rc, f):
    """A radius-r sphere at q overlaps the one of radius rc at c by more than the
    tolerance (``f = 1 - tol``). Scalars only: inlined, no array reference counts
    (see :func:`_gather`)."""
    dx = qx - cx
    dy = qy - cy
    dz = qz - cz
    lim = (r + rc) * f
    return dx * dx + dy * dy + dz * dz < lim * lim


@njit(cache=True, inline="always", error_model="numpy")
def _free(Q, r, gx, gr, ng, obj, k, tol, first):
    """-1 if no gathered particle overlaps a radius-r sphere at Q by more than tol,
    else the index of one that does.

    Gathered particle ``first`` (the one that refused the previous candidate of
    the attempt, if >= 0) is tested first, then the k nearest objects, then all:
    the candidates of an attempt lie close together, so one particle often refuses
    several; the answer (free or not) does not depend on the order.
    """
    qx, qy, qz = Q[0], Q[1], Q[2]
    f = 1.0 - tol
    if first >= 0 and _too_close(qx, qy, qz, r, gx[first, 0], gx[first, 1],
                                 gx[first, 2], gr[first], f):
        return first
    for i in range(k):
        j = obj[i]
        if j >= 0 and _too_close(qx, qy, qz, r, gx[j, 0], gx[j, 1], gx[j, 2], gr[j],
                                 f):
            return j
    for j in range(ng):
        if _too_close(qx, qy, qz, r, gx[j, 0], gx[j, 1], gx[j, 2], gr[j], f):
            return j
    return -1


@njit(cache=True, error_model="numpy")
def _draw_radius(ub, ui, hist, n, rmin, rmax, slack):
    """Radius from U[rmin, rmax] with a cap on over-represented radii; ub and ui
    are uniform random numbers in [0, 1) (bin choice, place within the bin).

    Bin b of the accepted-radius histogram (hist, n entries so far) is chosen with
    weight max((1 + slack) T - hist[b], 0), T = (n + nbin) / nbin being the count of a
    uniform histogram; r is then uniform within the bin. Small particles fit into more
    gaps, so without this cap the accepted radii would pile up near rmin; with it no
    bin exceeds (1 + slack) times its uniform share (+1).
    """
    nb = hist.shape[0]
    cap = (1.0 + slack) * (n + nb) / nb
    wsum = 0.0
    for b in range(nb):
        wsum += max(cap - hist[b], 0.0)
    u = ub * wsum
    b = 0
    acc = max(cap - hist[0], 0.0)
    while acc < u and b < nb - 1:
        b += 1
        acc += max(cap - hist[b], 0.0)
    return rmin + (rmax - rmin) * (b + ui) / nb


# ---------------------------------------------------------------------------------
# main loop
# ---------------------------------------------------------------------------------
@njit(cache=True, error_model="numpy")
def _pack(rng, L, per, dim, rmin, rmax, tol, h, kn, ncell, pos, rad, n0, cap,
          fail_cell, slack, gbuf, bs, use_blocks, work, slots, pf_lines):
    """Insertion-by-tangency packing; pos[:n0], rad[:n0] hold seed particles.

    ``work``: (head, nxt, count) int64 buffers of ncells, cap, ncells entries and
    ``slots`` (ncells, nslot, 4), allocated by numpy: it asks the kernel for huge
    pages for large arrays (numba's own allocations do not), which spares TLB
    misses in the random cell accesses of the probes.
    ``bs``: edge in cells of the blocks of :func:`_nearest_blocks`, used when
    ``use_blocks`` (else the original ring search, same packings).
    Returns (number of particles, number of attempts).
    """
    head = work[0]
    nxt = work[1]
    head[:] = -1
    nxt[:] = -1
    nbk = (ncell + bs - 1) // bs
    nblocks = nbk[0] * nbk[1] * nbk[2]
    blk = np.zeros(5 + nblocks, np.int64)
    blk[0] = bs
    blk[1] = nbk[0]
    blk[2] = nbk[1]
    blk[3] = nbk[2]
    blist = np.empty(nblocks, np.int64)
    lb = np.empty(nblocks)
    count = work[2]
    count[:] = 0
    for i in range(n0):
        _insert(i, pos, rad, head, nxt, L, ncell, dim, blk, blist, slots, count)
    n = n0
    gx = np.zeros((gbuf + 1, 3))       # (+1: see _gather)
    gr = np.zeros(gbuf + 1)
    nw = 2 * dim
    nobj_max = gbuf + nw
    obj = np.empty(nobj_max, np.int64)
    sval = np.empty(nobj_max)
    wall_ax = np.empty(nw, np.int64)
    wall_val = np.empty(nw)
    P = np.zeros(3)
    best_q = np.zeros(3)
    bdir = np.zeros(3)
    cand = np.zeros((2, 3))
    combo = np.zeros(3, np.int64)
    rows = np.zeros((kn, kn, 4))
    nbmax = 2 * kn * (kn - 1) * (kn - 2) // 6 + 2 * kn * kn
    qbuf = np.zeros((nbmax, 3))
    dbuf = np.zeros(nbmax)
    h2 = h * h
    # probe points are drawn uniformly from the active cells; a cell is retired after
    # fail_cell consecutive failed attempts started in it
    ntot = ncell[0] * ncell[1] * ncell[2]
    active = np.arange(ntot)
    nact = ntot
    fails = np.zeros(ntot, np.int64)
    hist = np.zeros(_NBIN, np.int64)
    # The random numbers of an attempt (cell, radius bin, place in the bin, dim
    # coordinates) are drawn _AHEAD attempts in advance, in the same order as if
    # drawn when used (the stream, hence the packing, is unchanged), so that the
    # next attempt's cells can be prefetched while this one computes: row
    # a % (_AHEAD + 1) of ``ahead`` holds attempt a's numbers.
    nr = 3 + dim
    na = _AHEAD + 1
    ahead = np.zeros((na, 6))
    for t in range(_AHEAD):
        for q in range(nr):
            ahead[t, q] = rng.random()
    Pn = np.zeros(3)
    rsmax = 2.0 * rmax + h
    attempts = 0
    while n < cap and nact > 0:
        row = attempts % na
        for q in range(nr):                      # attempt + _AHEAD's numbers
            ahead[(attempts + _AHEAD) % na, q] = rng.random()
        attempts += 1
        # prefetch: the active-list entry of the attempt after next; the grid
        # cells of the next attempt (as long as no cell is retired meanwhile)
        nrow = attempts % na
        _prefetch(active, min(int(ahead[(attempts + 1) % na, 0] * nact), nact - 1))
        ncl = active[min(int(ahead[nrow, 0] * nact), nact - 1)]
        if pf_lines >= 0:
            Pn[0] = (ncl // (ncell[1] * ncell[2]) + ahead[nrow, 3]) * (L[0] / ncell[0])
            Pn[1] = ((ncl // ncell[2]) % ncell[1] + ahead[nrow, 4]) * (L[1] / ncell[1])
            if dim == 3:
                Pn[2] = (ncl % ncell[2] + ahead[nrow, 5]) * (L[2] / ncell[2])
            _prefetch_stencil(Pn, rsmax, L, ncell, per, dim, slots, count, pf_lines)
        _prefetch(fails, ncl)
        slot = min(int(ahead[row, 0] * nact), nact - 1)
        cell = active[slot]
        ci = (cell // (ncell[1] * ncell[2]), (cell // ncell[2]) % ncell[1],
              cell % ncell[2])
        r = _draw_radius(ahead[row, 1], ahead[row, 2], hist, n - n0, rmin, rmax,
                         slack)
        for a in range(dim):
            P[a] = (ci[a] + ahead[row, 3 + a]) * (L[a] / ncell[a])
        Rs = r + rmax + h
        # --- nearest particle and projection onto it ---
        ng = _gather(P, Rs, pos, rad, head, nxt, L, ncell, per, dim, gx, gr,
                     slots, count)
        best = 1e300
        for a in range(3):
            bdir[a] = 0.0
        # (the candidate objects of the unmoved P are listed in the same pass)
        # (appended without a branch, as in _gather; the nearest one's direction
        # is taken once, after the loop)
        no = 0
        jb = -1
        db = 0.0
        for j in range(ng):
            dist = math.sqrt(gx[j, 0] ** 2 + gx[j, 1] ** 2 + gx[j, 2] ** 2)
            s = dist - gr[j]
            if s < best and dist > 0.0:
                best = s
                jb = j
                db = dist
            obj[no] = j
            sval[no] = s - r
            no += np.int64(s - r <= h)
        if jb >= 0:
            for a in range(3):
                bdir[a] = gx[jb, a] / db
        if best >= r + h:            # nothing close: search further out
            if use_blocks:
                best = _nearest_blocks(P, pos, rad, head, nxt, L, ncell, per, dim,
                                       rmax, best, bdir, blk, blist, lb)
            else:
                best = _nearest_ring(P, pos, rad, head, nxt, L, ncell, per, dim,
                                     rmax, best, bdir)
        if best > r:
            for a in range(dim):
                P[a] += (best - r) * bdir[a]
                if per[a]:
                    P[a] -= L[a] * np.floor(P[a] / L[a])
            ng = _gather(P, Rs, pos, rad, head, nxt, L, ncell, per, dim, gx, gr,
                         slots, count)
            # --- candidate objects: particles and walls within reach of P ---
            no = 0
            for j in range(ng):
                dist = math.sqrt(gx[j, 0] ** 2 + gx[j, 1] ** 2 + gx[j, 2] ** 2)
                s = dist - gr[j] - r
                if s <= h:
                    obj[no] = j
                    sval[no] = s
                    no += 1
        for a in range(dim):
            if not per[a]:
                wall_ax[2 * a] = a
                wall_val[2 * a] = r - P[a]
                wall_ax[2 * a + 1] = a
                wall_val[2 * a + 1] = L[a] - r - P[a]
                if P[a] - r <= h:
                    obj[no] = -1 - 2 * a
                    sval[no] = P[a] - r
                    no += 1
                if L[a] - P[a] - r <= h:
                    obj[no] = -1 - (2 * a + 1)
                    sval[no] = L[a] - P[a] - r
                    no += 1
        # k nearest by surface gap (partial selection sort)
        k = min(kn, no)
        for i in range(k):
            m = i
            for j in range(i + 1, no):
                if sval[j] < sval[m]:
                    m = j
            sval[i], sval[m] = sval[m], sval[i]
            obj[i], obj[m] = obj[m], obj[i]
        # --- vertices of every dim-subset of the k nearest objects ---
        nbuf = 0
        if dim == 2:
            for i0 in range(k):
                for i1 in range(i0 + 1, k):
                    combo[0] = i0
                    combo[1] = i1
                    nq = _touching(combo, 2, obj, gx, gr, wall_ax, wall_val, r, dim,
                                   cand)
                    nbuf = _keep(cand, nq, P, r, h2, L, per, dim, qbuf, dbuf, nbuf)
        else:
            _plane_rows(k, obj, gx, gr, wall_ax, wall_val, r, rows)
            nbuf = _vertices3(k, obj, gx, gr, r, rows, cand, P, h2, L, per, qbuf,
                              dbuf)
        # the closest overlap-free candidate: every candidate nearer than the best
        # free one so far is tested (the same choice as testing them sorted by
        # distance, without the sort: most attempts fail, i.e. test all of them)
        found = False
        blocker = -1
        dbest = 1e300
        for it in range(nbuf):
            if dbuf[it] < dbest:
                j = _free(qbuf[it], r, gx, gr, ng, obj, k, tol, blocker)
                if j < 0:
                    found = True
                    dbest = dbuf[it]
                    for a in range(3):
                        best_q[a] = qbuf[it, a]
                else:
                    blocker = j
        if not found:
            fails[cell] += 1
            if fails[cell] >= fail_cell:
                nact -= 1
                active[slot] = active[nact]
                active[nact] = cell
            continue
        fails[cell] = 0
        for a in range(3):
            x = P[a] + best_q[a] if a < dim else 0.0
            if a < dim:
                if per[a]:
                    x -= L[a] * np.floor(x / L[a])
                    if x >= L[a]:
                        x = 0.0
                else:
                    x = min(max(x, r), L[a] - r)
            pos[n, a] = x
        rad[n] = r
        _insert(n, pos, rad, head, nxt, L, ncell, dim, blk, blist, slots, count)
        if rmax > rmin:
            hist[min(int((r - rmin) / (rmax - rmin) * _NBIN), _NBIN - 1)] += 1
        n += 1
    return n, attempts


# ---------------------------------------------------------------------------------
# public API
# ---------------------------------------------------------------------------------
#: "blocks" (default) or "rings": how a probe far from every particle finds the
#: nearest one (the same packings; "rings" is the original search, kept for tests)
_SEARCH = "blocks"
#: inline particle slots per grid cell (see _gather; 0: linked lists only)
_SLOTS = 6
#: cache lines of each cell's slots prefetched for the next attempt (see _pack)
_PF_LINES = 2


def _aligned_empty(shape, align=64):
    """np.empty(shape) whose data starts on an ``align``-byte boundary (a cache
    line), so that a cell's slots occupy whole lines."""
    n = int(np.prod(shape))
    buf = np.empty(n + align // 8)
    off = (-buf.ctypes.data % align) // 8
    return buf[off:off + n].reshape(shape)
#: attempts whose random numbers are drawn in advance (prefetching, see _pack)
_AHEAD = 2


def _block_edge(ncell, dim):
    """Block edge in cells: ~sqrt(#cells) / 2 blocks of a few hundred cells."""
    total = float(np.prod(ncell))
    return max(1, int(round((total / 4.0) ** (1.0 / (2 * dim)))))


def _seed_cluster(rng, L, dim, rmin, rmax, periodic):
    """``dim`` mutually touching particles at a random place and orientation.

    In a walled box the cluster must lie inside; if 20 random orientations do not fit
    (a box only a few rmax wide) a single particle is used instead.
    """
    for _ in range(20):
        r = rmin + (rmax - rmin) * rng.random(dim)
        rel = np.zeros((dim, 3))
        e = rng.normal(size=dim)
        e /= np.linalg.norm(e)
        rel[1, :dim] = (r[0] + r[1]) * e
        if dim == 3:
            v = rng.normal(size=3)
            v -= v.dot(e) * e
            v /= np.linalg.norm(v)
            d01 = r[0] + r[1]
            rho0, rho1 = r[0] + r[2], r[1] + r[2]
            a = (d01 ** 2 + rho0 ** 2 - rho1 ** 2) / (2.0 * d01)
            rel[2] = a * e + math.sqrt(max(rho0 ** 2 - a ** 2, 0.0)) * v
        if periodic:
            pos = rel.copy()
            pos[:, :dim] += rng.random(dim) * L[:dim]
            pos[:, :dim] %= L[:dim]
            pos[:, :dim][pos[:, :dim] >= L[:dim]] = 0.0   # -tiny % L rounds to L
            return pos, r
        lo = np.max(r[:, None] - rel[:, :dim], axis=0)
        hi = np.min(L[:dim] - r[:, None] - rel[:, :dim], axis=0)
        if np.all(lo <= hi):
            pos = rel.copy()
            pos[:, :dim] += lo + rng.random(dim) * (hi - lo)
            return pos, r
    r = rmin + (rmax - rmin) * rng.random(1)
    pos = np.zeros((1, 3))
    pos[0, :dim] = r + rng.random(dim) * (L[:dim] - 2 * r)
    return pos, r


def random_packing(size, rmin, rmax, dim=3, seed=0, density=1.0, mass=None,
                   pbc=False, overlap_tol=1e-3, max_particles=None, order="spatial"):
    """Dense polydisperse random packing of spheres (3D) or discs in the xy plane (2D).

    Built by insertion by tangency (see the module docstring): every particle touches
    ``dim`` particles or walls, so the packing is a connected near-contact network.
    Typical packing fractions for ``rmax = 2 rmin``: ~0.79 (2D), ~0.53 (3D, walls) /
    ~0.555 (3D, periodic); mean near contacts per particle ~4 (2D), ~5.7-6.1 (3D).

    Parameters
    ----------
    size : sequence of ``dim`` floats [length]
        Box edges; the box is ``[0, size[0]] x [0, size[1]] (x [0, size[2]])``.
    rmin, rmax : float [length]
        Radii are drawn uniformly from ``[rmin, rmax]`` (``0 < rmin <= rmax``), with a
        cap that keeps each 1/16 of the range below 1.25x its uniform share (small
        radii would otherwise dominate the final gap filling).
    dim : 2 or 3
        2: discs with z = 0 (cell ``[Lx, Ly, 2 rmax]``, pbc ``(pbc, pbc, False)``).
    seed : int
        Seed for ``numpy.random.default_rng``; equal seeds give identical packings.
    density : float [mass / length**dim]
        Mass density used when ``mass`` is None: ``m = density * 4/3 pi R**3`` (3D) or
        ``density * pi R**2`` (2D, unit thickness).
    mass : float, optional [mass]
        One mass for every particle instead of ``density * volume``.
    pbc : bool
        Periodic box (in x, y for 2D) instead of walls. Needs every edge >= 6 rmax.
    overlap_tol : float
        No two particles overlap by more than ``overlap_tol * (R_i + R_j)``;
        ``0 < overlap_tol < 0.1``.
    max_particles : int, optional
        Stop after this many particles (default: until the box is full).
    order : "spatial" or "insertion"
        The particles' order (and ids): through the box bin by bin
        (:func:`~ase_lsm.lattice.order.spatial_order`: the force loops read nearby
        memory; steps up to 1.3x faster at 5e4 particles and 1.9x at 2e5, ``bench
        order``), or the order in which they were inserted (random in space; the
        packings of ase_lsm before 2026-12-24).

    Returns
    -------
    ase.Atoms
        Centres, arrays ``radius`` and ``lsm_id``, masses, ``info["lsm_dim"] = dim``;
        with ``pbc=False`` every particle lies fully inside the box.
    """
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {dim!r}")
    try:
        size = np.asarray(size, dtype=float).ravel()
    except (TypeError, ValueError):
        raise ValueError(f"size must be a sequence of {dim} numbers, got {size!r}")
    if size.shape != (dim,):
        raise ValueError(f"size must have {dim} entries for dim={dim} (the box "
                         f"edges), got {len(size)}: {size.tolist()}")
    if not np.all(np.isfinite(size)) or np.any(size <= 0):
        raise ValueError(f"box edges must be finite and > 0, got {size.tolist()}")
    rmin = float(rmin)
    rmax = float(rmax)
    if not (math.isfinite(rmin) and rmin > 0):
        raise ValueError(f"rmin must be > 0, got {rmin}")
    if not (math.isfinite(rmax) and rmax >= rmin):
        raise ValueError(f"rmax must be >= rmin (= {rmin}), got {rmax}; use "
                         "rmax == rmin for a monodisperse packing")
    if np.any(size < 2 * rmax):
        raise ValueError(f"box {size.tolist()} is too small for particles of radius "
                         f"up to {rmax}: every edge must be >= 2 * rmax = {2 * rmax}")
    if pbc and np.any(size < 6 * rmax):
        raise ValueError(f"a periodic box needs every edge >= 6 * rmax = {6 * rmax} "
                         f"(got {size.tolist()}); enlarge the box or reduce rmax")
    if not (0 < overlap_tol < 0.1):
        raise ValueError(f"overlap_tol must be in (0, 0.1), got {overlap_tol!r}")
    if mass is not None and not (np.isscalar(mass) and float(mass) > 0):
        raise ValueError(f"mass must be None (density * volume) or a scalar > 0, "
                         f"got {mass!r}")
    if not (np.isscalar(density) and float(density) > 0):
        raise ValueError(f"density must be a scalar > 0, got {density!r}")
    if order not in ("spatial", "insertion"):
        raise ValueError(f"order must be 'spatial' (bin by bin through the box) "
                         f"or 'insertion', got {order!r}")

    L = np.zeros(3)
    L[:dim] = size
    if dim == 2:
        L[2] = 2.0 * rmax
    per = np.zeros(3, np.bool_)
    per[:dim] = bool(pbc)
    # how far a new centre may be from the (projected) probe point; a periodic box
    # must hold the whole gather sphere of radius 2 rmax + h (minimum image)
    h = 2.0 * rmax
    if pbc:
        h = max(rmax, min(h, 0.5 * size.min() - 2.0 * rmax))
    reach = 2.0 * rmax + h           # largest gather radius
    cs = reach / 2.0                 # cell size: a 5^dim stencil covers the reach
    ncell = np.ones(3, np.int64)
    ncell[:dim] = np.maximum(1, (size // cs).astype(np.int64))
    unit = math.pi if dim == 2 else 4.0 * math.pi / 3.0
    vol = float(np.prod(size))
    cap = int(_PHI_MAX[dim] * vol / (unit * rmin ** dim) * 1.05) + 16
    if max_particles is not None:
        max_particles = int(max_particles)
        if max_particles < 1:
            raise ValueError(f"max_particles must be >= 1, got {max_particles}")
        cap = min(cap, max_particles)
    # particles with a centre within `reach` of a point lie inside a ball of radius
    # reach + rmax, so at most ((reach + rmax) / rmin)**dim of them (overlap-free)
    gbuf = int(1.01 * ((reach + rmax) / rmin) ** dim) + 32

    ncells = int(np.prod(ncell))
    refuse_huge(cap * _BYTES_PER_CAP + ncells * (24 + 32 * _SLOTS),
                f"a random packing of up to {cap:,} particles (box {size.tolist()}, "
                f"rmin {rmin})", "use a smaller box, a larger rmin or max_particles")
    rng = np.random.default_rng(seed)
    pos = np.zeros((cap, 3))
    rad = np.zeros(cap)
    sp, sr = _seed_cluster(rng, L, dim, rmin, rmax, bool(pbc))
    n0 = min(len(sr), cap)
    pos[:n0] = sp[:n0]
    rad[:n0] = sr[:n0]
    n, _ = _pack(rng, L, per, dim, rmin, rmax, float(overlap_tol), h, _K_NEAR[dim],
                 ncell, pos, rad, n0, cap, _FAIL_CELL, _SLACK, gbuf,
                 _block_edge(ncell, dim), _SEARCH == "blocks",
                 (np.empty(ncells, np.int64), np.empty(cap, np.int64),
                  np.empty(ncells, np.int64)), _aligned_empty((ncells, _SLOTS, 4)),
                 _PF_LINES)
    if order == "spatial":
        p = spatial_order(pos[:n], dim)
        pos = pos[p]
        rad = rad[p]
    else:
        pos = pos[:n].copy()
        rad = rad[:n].copy()
    if mass is None:
        masses = float(density) * unit * rad ** dim
    else:
        masses = float(mass)
    cell = L.copy()
    pbc3 = (bool(pbc), bool(pbc), bool(pbc) if dim == 3 else False)
    return make_particles(pos, rad, masses, cell=cell, pbc=pbc3, dim=dim)
