"""Verlet neighbour list with a skin, rebuilt from a cell grid when needed.

Rebuild rule (LAMMPS ``neigh_modify check yes``, ESyS ``verletDist/2``): the list built
at positions X_b holds every pair with |d| < R_i + R_j + skin; it stays valid while no
particle has moved more than skin / 2 from X_b, which is tested before every force
evaluation, however far particles move in one step.
"""
import math

import numpy as np

from ..kernels.neighbors import (bin_particles, bounds, build_pairs,
                                 canonical_pair_order, max_displacement2,
                                 touching_pairs_sorted)
from .memory import refuse_huge

#: bytes per particle of a cell binning (cell_of, order: int64 each; cell_start ~ N)
_BIN_BYTES = 24


def cell_grid(x, h_min, box, per):
    """Cell grid of edge >= h_min over the particles: (origin, h, ncell).

    Periodic axes: floor(L / h_min) cells of size L / ncell; open axes: the particles'
    bounding box, cells of h_min. Refuses (ValueError) a periodic axis shorter than
    2 h_min: a particle would meet its own image. Cells are capped at ~2N in total,
    so a sparse open domain never allocates a huge dense grid (larger cells are
    always valid, only slower).
    """
    n = len(x)
    for d in range(3):
        if per[d] and box[d] < 2.0 * h_min:
            raise ValueError(
                f"periodic cell length {box[d]:.6g} along axis {d} is shorter than "
                f"2 x the interaction range 2*R_max + skin = {h_min:.6g}: a particle "
                "would meet its own image. Enlarge the box or reduce the skin.")
    origin = np.zeros(3)
    ncell = np.ones(3, dtype=np.int64)
    h = np.ones(3)
    if n:
        lo, hi = bounds(x, np.empty(3), np.empty(3))
        # per axis at most `cap` cells (also keeps tiny radii from overflowing the
        # cell count); larger cells are always valid, only slower
        cap = 2 * n + 27
        for d in range(3):
            if per[d]:
                ncell[d] = int(max(1.0, min(box[d] // h_min, cap)))
                h[d] = box[d] / ncell[d]
            else:
                origin[d] = lo[d]
                span = hi[d] - lo[d]
                if span // h_min < cap - 1:
                    ncell[d] = int(span // h_min) + 1
                    h[d] = h_min
                else:                      # capped: cells of span / (cap - 1)
                    ncell[d] = cap
                    h[d] = max(h_min, span / (cap - 1))
        # A sparse open domain must not allocate a huge dense grid: at most ~2N cells.
        # (an open axis of 2 cells merges into 1: n // 2 + 1 would keep it at 2, and
        # with the periodic axes holding most of the cells the loop never ended)
        while math.prod(int(c) for c in ncell) > cap:
            grow = ~per & (ncell > 1)
            if not grow.any():
                break
            h[grow] *= 2.0
            ncell[grow] = np.where(ncell[grow] > 2, ncell[grow] // 2 + 1, 1)
    return origin, h, ncell


def _binned(x, origin, h, ncell, box, per):
    n = len(x)
    nc = int(ncell.prod())
    refuse_huge(_BIN_BYTES * n + 8 * nc, f"a cell list of {n:,} particles",
                "use fewer particles or more MPI ranks")
    cell_of = np.empty(n, dtype=np.int64)
    cell_start = np.empty(nc + 1, dtype=np.int64)
    order = np.empty(n, dtype=np.int64)
    bin_particles(x, origin, h, ncell, per, box, cell_of, cell_start, order)
    return cell_of, cell_start, order


def _pair_capacity(n):
    # a bonded 2D lattice has ~3 pairs within 2 R + skin per particle, 3D FCC ~6-9:
    # 8 per particle (128 B) covers both without a second pass
    return max(16, 8 * n)


def touching_pairs(x, radius, box, per, tol):
    """Index pairs (i < j) with r <= (1 + tol)(R_i + R_j); (n_pairs, 2) int64.

    The bond search of a new table: the same set of pairs as filtering a
    :class:`NeighborList` of skin ``max(4 tol R_max, 1e-9 R_max)`` by
    ``r <= (1 + tol)(R_i + R_j)`` (same minimum-image separations, same float
    operations), with the same refusal of too-small periodic cells, but without the
    list: one pass over a cell grid writes only the touching pairs, sorted by
    (i, j). Memory: the positions' binning (24 B per particle) and the result
    (16 B per pair), plus ~3 pairs per particle of spare capacity in 3D.

    Parameters
    ----------
    x : (N, 3) float64 [length]
    radius : (N,) float64 [length]
    box, per : from :func:`geometry_of`
    tol : float, relative gap tolerance (>= 0)
    """
    n = len(x)
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    x = np.ascontiguousarray(x, dtype=float)
    radius = np.ascontiguousarray(radius, dtype=float)
    rmax = float(radius.max())
    skin = max(2.0 * tol * 2.0 * rmax, 1e-9 * rmax)
    origin, h, ncell = cell_grid(x, 2.0 * rmax + skin, box, per)
    cell_of, cell_start, order = _binned(x, origin, h, ncell, box, per)
    # 2D (all z equal) needs at most 3 per particle for equal discs, 3D 6; more is
    # found by the count and a second pass
    planar = bool(np.all(x[:, 2] == x[0, 2]))
    cap = (3 if planar else 6) * n + 16
    while True:
        refuse_huge(16 * cap, f"a bond search of {n:,} particles ({cap:,} pairs)",
                    "use fewer particles or more MPI ranks")
        out = np.empty((cap, 2), dtype=np.int64)
        m = touching_pairs_sorted(x, radius, float(tol), ncell, per, box, cell_of,
                                  cell_start, order, out)
        if m <= cap:
            break
        out = None
        cap = m
    if m < cap // 2:
        return out[:m].copy()
    return out[:m]


def geometry_of(atoms):
    """(box, per) for the kernels: orthorhombic periodic lengths and pbc flags.

    Raises a ValueError for a periodic axis of a non-orthorhombic or empty cell.
    """
    cell = np.asarray(atoms.cell[:], dtype=float)
    per = np.asarray(atoms.pbc, dtype=np.bool_).copy()
    box = np.diag(cell).copy()
    if per.any():
        off = cell - np.diag(box)
        if np.any(off != 0.0):
            raise ValueError(
                "periodic boundaries need an orthorhombic cell (diagonal atoms.cell); "
                f"got {cell.tolist()}. Use a rectangular box or switch pbc off.")
        if np.any(box[per] <= 0):
            raise ValueError(f"periodic axis with cell length <= 0: {box.tolist()}, "
                             f"pbc={per.tolist()}; set atoms.cell")
    box[~per] = 1.0   # unused on open axes
    return box, per


#: the dtype of pair-list rows (and of the pair-to-bond index): see NeighborList
PAIR_INDEX = np.int32


def check_rows(n, what):
    """Refuse ``n`` rows of ``what`` on one process if int32 (:data:`PAIR_INDEX`)
    cannot index them (before anything is allocated or changed)."""
    if n >= 2 ** 31:
        raise ValueError(f"{n:,} {what} on one process: int32 rows index at most "
                         "2**31 - 1; use more MPI ranks")


class NeighborList:
    """Half pair list (i < j) of particles closer than R_i + R_j + skin.

    Attributes
    ----------
    pi, pj : (capacity,) int32
        Pair indices (rows); valid entries are [:npairs]. int32: 8 B per pair
        instead of 16 (64 B per particle of a 3D rock); a process holds fewer than
        2**31 rows (:meth:`build` checks).
    npairs : int
    nbuilds : int
        How many times the list has been built (for benchmarks and tests).
    """

    def __init__(self, skin):
        if not (skin > 0 and np.isfinite(skin)):
            raise ValueError(f"skin must be a positive finite length, got {skin!r}")
        self.skin = float(skin)
        self.pi = np.zeros(0, dtype=PAIR_INDEX)
        self.pj = np.zeros(0, dtype=PAIR_INDEX)
        self.npairs = 0
        self.nbuilds = 0
        self.x_build = None
        self._n = -1

    def needs_rebuild(self, x):
        if self.x_build is None or self.x_build.shape != x.shape:
            return True
        return max_displacement2(x, self.x_build) > (0.5 * self.skin) ** 2

    def build(self, x, radius, box, per, keys=None):
        """Build the list of the particles at ``x``; ``keys`` (rows,) int: the
        particles' global ids (default: the rows). The pairs come in the canonical
        order of :func:`~ase_lsm.kernels.neighbors.canonical_pair_order` by these
        keys, so that contact sums do not depend on when the list was built."""
        n = len(x)
        check_rows(n, "particle rows of a pair list")
        rmax = float(radius.max()) if n else 0.0
        h_min = 2.0 * rmax + self.skin
        origin, h, ncell = cell_grid(x, h_min, box, per)
        cell_of, cell_start, order = _binned(x, origin, h, ncell, box, per)
        if len(self.pi) == 0:
            self._grow(_pair_capacity(n))
        while True:
            m = build_pairs(x, radius, self.skin, ncell, per, box, cell_of,
                            cell_start, order, self.pi, self.pj)
            if m <= len(self.pi):
                break
            self._grow(int(1.25 * m) + 16)
        self._canonical(m, n, keys)
        if 2 * m + 1024 < len(self.pi):
            # (the first build's capacity of 8 pairs per particle: 3 are used in a 2D
            # lattice) keep 1.25 x the pairs between builds, not the capacity
            cap = int(1.25 * m) + 16
            self.pi = self.pi[:cap].copy()
            self.pj = self.pj[:cap].copy()
        self.npairs = m
        self.x_build = x.copy()
        self.nbuilds += 1
        return m

    def _canonical(self, m, n, keys):
        """Put the pairs [:m] in canonical order (a temporary of 8 B per pair)."""
        if m < 2:
            return
        if keys is None:
            key, kmin, nb = np.arange(n, dtype=np.int64), 0, n
        else:
            key = np.asarray(keys, dtype=np.int64)
            kmin = int(key.min())
            nb = int(key.max()) - kmin + 1
            if nb > 4 * n + 1024:
                # sparse ids: their ranks (the same order, dense)
                rank = np.empty(n, dtype=np.int64)
                rank[np.argsort(key, kind="stable")] = np.arange(n)
                key, kmin, nb = rank, 0, n
        out_i = np.empty(m, dtype=PAIR_INDEX)
        out_j = np.empty(m, dtype=PAIR_INDEX)
        canonical_pair_order(self.pi, self.pj, m, key, kmin, nb, out_i, out_j)
        self.pi[:m] = out_i
        self.pj[:m] = out_j

    def install(self, pi, pj, x_build, nbuilds):
        """Put a saved list back, its rows in their order (the states of ase_lsm
        before 2026-12-25 keep the list; later ones keep its positions only, and the
        list is built again: see ``LatticeSolid.state_dict``)."""
        m = len(pi)
        check_rows(len(x_build), "particle rows of a pair list")
        if len(self.pi) < m:
            self._grow(int(1.25 * m) + 16)
        self.pi[:m] = pi
        self.pj[:m] = pj
        self.npairs = m
        self.x_build = np.array(x_build, dtype=float)
        self.nbuilds = int(nbuilds)

    def _grow(self, cap):
        refuse_huge(8 * cap, f"a neighbour list of {cap:,} pairs",
                    "use fewer particles, a smaller skin, or more MPI ranks")
        # release the old buffers first: the peak is one set, not two
        self.pi = self.pj = None
        self.pi = np.zeros(cap, dtype=PAIR_INDEX)
        self.pj = np.zeros(cap, dtype=PAIR_INDEX)

    @property
    def nbytes(self):
        xb = 0 if self.x_build is None else self.x_build.nbytes
        return self.pi.nbytes + self.pj.nbytes + xb
