"""Verlet neighbour list with a skin, rebuilt from a cell grid when needed.

Rebuild rule (LAMMPS ``neigh_modify check yes``, ESyS ``verletDist/2``): the list built
at positions X_b holds every pair with |d| < R_i + R_j + skin; it stays valid while no
particle has moved more than skin / 2 from X_b, which is tested before every force
evaluation, however far particles move in one step.
"""
import math

import numpy as np

from ..kernels.neighbors import (bin_particles, build_pairs, max_displacement2)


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


class NeighborList:
    """Half pair list (i < j) of particles closer than R_i + R_j + skin.

    Attributes
    ----------
    pi, pj : (capacity,) int64
        Pair indices; valid entries are [:npairs].
    npairs : int
    nbuilds : int
        How many times the list has been built (for benchmarks and tests).
    """

    def __init__(self, skin):
        if not (skin > 0 and np.isfinite(skin)):
            raise ValueError(f"skin must be a positive finite length, got {skin!r}")
        self.skin = float(skin)
        self.pi = np.zeros(0, dtype=np.int64)
        self.pj = np.zeros(0, dtype=np.int64)
        self.npairs = 0
        self.nbuilds = 0
        self.x_build = None
        self._n = -1

    def needs_rebuild(self, x):
        if self.x_build is None or self.x_build.shape != x.shape:
            return True
        return max_displacement2(x, self.x_build) > (0.5 * self.skin) ** 2

    def build(self, x, radius, box, per):
        n = len(x)
        rmax = float(radius.max()) if n else 0.0
        h_min = 2.0 * rmax + self.skin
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
            lo = x.min(axis=0)
            hi = x.max(axis=0)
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
            while math.prod(int(c) for c in ncell) > cap:
                grow = ~per & (ncell > 1)
                if not grow.any():
                    break
                h[grow] *= 2.0
                ncell[grow] = np.maximum(1, ncell[grow] // 2 + 1)
        nc = int(ncell.prod())
        cell_of = np.empty(n, dtype=np.int64)
        cell_start = np.empty(nc + 1, dtype=np.int64)
        order = np.empty(n, dtype=np.int64)
        bin_particles(x, origin, h, ncell, per, box, cell_of, cell_start, order)
        if len(self.pi) == 0:
            self._grow(max(16, 8 * n))
        while True:
            m = build_pairs(x, radius, self.skin, ncell, per, box, cell_of,
                            cell_start, order, self.pi, self.pj)
            if m <= len(self.pi):
                break
            self._grow(int(1.25 * m) + 16)
        self.npairs = m
        self.x_build = x.copy()
        self.nbuilds += 1
        return m

    def install(self, pi, pj, x_build, nbuilds):
        """Put a saved list back (its rows in their order: contact forces are summed
        in list order, so a rebuilt list would change the last bits)."""
        m = len(pi)
        if len(self.pi) < m:
            self._grow(int(1.25 * m) + 16)
        self.pi[:m] = pi
        self.pj[:m] = pj
        self.npairs = m
        self.x_build = np.array(x_build, dtype=float)
        self.nbuilds = int(nbuilds)

    def _grow(self, cap):
        self.pi = np.zeros(cap, dtype=np.int64)
        self.pj = np.zeros(cap, dtype=np.int64)

    @property
    def nbytes(self):
        xb = 0 if self.x_build is None else self.x_build.nbytes
        return self.pi.nbytes + self.pj.nbytes + xb
