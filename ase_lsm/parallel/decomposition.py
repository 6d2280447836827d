"""Grid decomposition of the domain into one subdomain per rank.

The domain along axis d is ``[lo_d, hi_d)``: the periodic cell ``[0, L_d)`` on a
periodic axis, the particles' bounding box (at distribution time) on an open axis. It is
cut into ``grid[d]`` slabs; rank ``(cx * gy + cy) * gz + cz`` owns the box with grid
coordinates ``(cx, cy, cz)``. On an open axis the first and last slabs extend to
-inf / +inf, so a particle leaving the bounding box stays owned (by an edge rank).

The slabs are equal unless the cuts are moved (load balancing, LAMMPS' ``balance
shift``): ``cuts[d]`` holds the ``grid[d] + 1`` slab bounds along axis d (the first
and last: 0 and L on a periodic axis, nominal on an open one, where they follow the
particles' extent); a tensor-product grid, so the neighbours of
a rank never change. :func:`balanced_cuts` places them at the quantiles of a weighted
particle histogram.

Ghost rule: rank q sends to rank r (a neighbour in the 3 x 3 x 3 stencil) every particle
whose Euclidean distance to r's box (periodic minimum image on periodic axes) is below
the halo width. This needs halo < the subdomain width along every cut axis (so ghosts
come only from the stencil); the calculator refuses a wider halo.
"""
import itertools

import numpy as np
from mpi4py import MPI

from ..effects.selection import integer
from ..kernels.domain import owner_ranks, owner_ranks_cut

#: load-balancing modes of ``distribute(balance=...)``
BALANCE_MODES = ("work", "count", "time", None)
#: bins of the particle histograms the cuts are placed on, per cut axis
BALANCE_BINS = 1024
#: rebalance when the most loaded rank carries more than this times the least
BALANCE_THRESHOLD = 1.05
#: evaluations between two rebalances (at least)
BALANCE_EVERY = 50
#: balance="work": evaluations from the start (or a loaded state) to the first check
#: (the pair list and the contacts are then those of the run)
WORK_FIRST_CHECK = 5


def balance_min_width(r_max, halo=0.0):
    """Narrowest slab a rebalance may make: 1.5 x the ghost halo (room for the halo
    to grow before the next rebalance), and at least 6 R_max (a contact needs 2 R_max
    plus the skin)."""
    return max(6.0 * r_max, 1.5 * halo)


_GRID_FIX = ("grid=(gx, gy, gz) gives the subdomains per axis: three positive integers "
             "whose product is the number of ranks (grid=None chooses one)")


def as_grid(grid):
    """``grid`` as a tuple of 3 Python ints >= 1 (numpy integers accepted).

    Raises TypeError / ValueError naming ``grid``, the value and the fix.
    """
    if isinstance(grid, (str, bytes, dict)):
        raise TypeError(f"grid must be 3 positive integers, got {grid!r}; {_GRID_FIX}")
    try:
        items = list(grid)
    except TypeError:
        raise TypeError(f"grid must be 3 positive integers, got {grid!r}; "
                        f"{_GRID_FIX}") from None
    if len(items) != 3:
        raise ValueError(f"grid must be 3 positive integers, got {grid!r} "
                         f"({len(items)} values); {_GRID_FIX}")
    return tuple(integer(f"grid[{d}] (in grid={grid!r})", g, minimum=1, fix=_GRID_FIX)
                 for d, g in enumerate(items))


def choose_grid(size, lengths, dim=3, per=(False, False, False)):
    """Grid (gx, gy, gz) with gx * gy * gz = size minimising the cut area per rank.

    ``lengths``: domain lengths (3,); ``per``: periodic axes. In 2D (``dim == 2``) z is
    never cut. Cost of a grid: the largest halo area of a rank, i.e. the sum over cut
    axes of the subdomain face area times its number of cut faces (2, or 1 for an open
    axis cut in two). Ties go to MPI.Compute_dims' balanced order.
    """
    size = integer("choose_grid: size (the number of ranks)", size, minimum=1)
    lengths = np.maximum(np.asarray(lengths, dtype=float), 1e-300)
    axes = 2 if dim == 2 else 3
    best, best_cost = None, np.inf
    ref = list(MPI.Compute_dims(size, axes))
    cands = []
    for gx in range(1, size + 1):
        if size % gx:
            continue
        rest = size // gx
        for gy in range(1, rest + 1):
            if rest % gy:
                continue
            gz = rest // gy
            if axes == 2 and gz != 1:
                continue
            cands.append((gx, gy, gz))
    for g in cands:
        w = lengths / np.array(g)
        cost = 0.0
        for d in range(3):
            if g[d] > 1:
                face = np.prod([w[e] for e in range(axes) if e != d])
                cost += face * (2 if (per[d] or g[d] > 2) else 1)
        tie = 0 if sorted(g[:axes], reverse=True) == ref else 1
        key = (round(cost, 9), tie)
        if best is None or key < best_cost:
            best, best_cost = g, key
    return tuple(int(v) for v in best)


class Decomposition:
    """A grid of subdomains over [lo, hi) and the geometry questions about it.

    Parameters
    ----------
    grid : 3 ints, product = number of ranks
    lo, hi : (3,) float [length]; domain bounds (periodic axes: 0 and L)
    per : (3,) bool; periodic axes
    rank : int; this process
    """

    def __init__(self, grid, lo, hi, per, rank):
        self.grid = np.array(as_grid(grid), dtype=np.int64)
        self.size = int(self.grid.prod())
        self.lo = np.asarray(lo, dtype=float).copy()
        self.hi = np.asarray(hi, dtype=float).copy()
        self.per = np.asarray(per, dtype=bool).copy()
        self.rank = int(rank)
        if not 0 <= self.rank < self.size:
            raise ValueError(f"rank {rank} outside a grid of {self.size}")
        span = self.hi - self.lo
        for d in range(3):
            if self.grid[d] > 1 and not span[d] > 0:
                raise ValueError(f"cannot cut axis {d} into {self.grid[d]}: the domain "
                                 f"has zero extent [{self.lo[d]}, {self.hi[d]}] there")
        span[span <= 0] = 1.0
        self.length = span
        self.width = span / self.grid          # nominal subdomain widths
        #: slab bounds per axis (grid[d] + 1 values); equal slabs until set_cuts
        self.cuts = [self.lo[d] + self.width[d] * np.arange(self.grid[d] + 1)
                     for d in range(3)]
        self.uniform = True
        self.balance = None         # distribute(balance=...): the calculator's policy
        self.coords = self.coords_of(self.rank)
        self.box_lo, self.box_hi = self.box_of(self.rank)
        self.neighbours = self._stencil()

    def set_cuts(self, cuts):
        """Move the slab bounds: ``cuts[d]`` (grid[d] + 1 increasing values; on a
        periodic or uncut axis the outer two are kept, on an open one they are
        nominal: the edge slabs extend to infinity). The same call on every rank (the
        calculator's load balancing broadcasts them); particles then migrate at the
        next rebuild."""
        new = []
        for d in range(3):
            c = np.array(cuts[d], dtype=float)
            g = int(self.grid[d])
            if self.per[d] or g == 1:
                c[0], c[-1] = self.cuts[d][0], self.cuts[d][-1]
            if c.shape != (g + 1,) or not np.all(np.diff(c) > 0):
                raise ValueError(f"cuts along axis {d} must be {g + 1} increasing "
                                 f"values, got {c.tolist()}")
            new.append(c)
        self.cuts = new
        self.uniform = False
        self.box_lo, self.box_hi = self.box_of(self.rank)

    def layout(self):
        """The slab bounds as they are (a copy): what :meth:`set_layout` puts back."""
        return [c.copy() for c in self.cuts], self.uniform

    def set_layout(self, layout):
        """Put back a :meth:`layout` (equal slabs again if it was taken of them)."""
        cuts, uniform = layout
        if not uniform:
            self.set_cuts(cuts)
            return
        self.cuts = [np.array(c, dtype=float) for c in cuts]
        self.uniform = True
        self.box_lo, self.box_hi = self.box_of(self.rank)

    # ----------------------------------------------------------------- indexing
    def coords_of(self, rank):
        g = self.grid
        return np.array([rank // (g[1] * g[2]), (rank // g[2]) % g[1], rank % g[2]])

    def rank_of(self, c):
        g = self.grid
        return int((c[0] * g[1] + c[1]) * g[2] + c[2])

    def box_of(self, rank):
        """(lo, hi) of a rank's subdomain; open edge slabs extend to -inf / +inf."""
        c = self.coords_of(rank)
        if self.uniform:
            blo = self.lo + c * self.width
            bhi = self.lo + (c + 1) * self.width
        else:
            blo = np.array([self.cuts[d][c[d]] for d in range(3)])
            bhi = np.array([self.cuts[d][c[d] + 1] for d in range(3)])
        for d in range(3):
            if self.grid[d] == 1:
                blo[d], bhi[d] = -np.inf, np.inf
            elif not self.per[d]:
                if c[d] == 0:
                    blo[d] = -np.inf
                if c[d] == self.grid[d] - 1:
                    bhi[d] = np.inf
        return blo, bhi

    def _stencil(self):
        offs = [(-1, 0, 1) if self.grid[d] > 1 else (0,) for d in range(3)]
        out = set()
        for o in itertools.product(*offs):
            c = self.coords + np.array(o)
            ok = True
            for d in range(3):
                if self.per[d]:
                    c[d] %= self.grid[d]
                elif not 0 <= c[d] < self.grid[d]:
                    ok = False
            if ok:
                out.add(self.rank_of(c))
        out.discard(self.rank)
        return sorted(out)

    # ----------------------------------------------------------------- geometry
    def wrap(self, x):
        """Positions with periodic axes wrapped into [0, L) (as the cell-list kernel)."""
        xw = np.array(x, dtype=float, copy=True)
        for d in range(3):
            if self.per[d]:
                L = self.length[d]
                xw[:, d] -= L * np.floor(xw[:, d] / L)
        return xw

    def owner(self, x):
        """Rank owning each position (N,) int64."""
        x = np.ascontiguousarray(x, dtype=float)
        out = np.empty(len(x), dtype=np.int64)
        if self.uniform:
            owner_ranks(x, self.grid, self.lo, self.width, self.per, self.length, out)
        else:
            owner_ranks_cut(x, self.grid, np.concatenate(self.cuts), self.per,
                            self.length, out)
        return out

    def distance2_to(self, rank, xw):
        """Squared distance from wrapped positions to a rank's box (minimum image)."""
        blo, bhi = self.box_of(rank)
        d2 = np.zeros(len(xw))
        for d in range(3):
            if self.grid[d] == 1:
                continue
            xd = xw[:, d]
            if self.per[d]:
                L = self.length[d]
                inside = (xd >= blo[d]) & (xd < bhi[d])
                dd = np.minimum(np.mod(blo[d] - xd, L), np.mod(xd - bhi[d], L))
                dd[inside] = 0.0
            else:
                dd = np.maximum(np.maximum(blo[d] - xd, xd - bhi[d]), 0.0)
            d2 += dd * dd
        return d2

    def export_lists(self, x, halo):
        """For every neighbour q: the rows of ``x`` (raw positions of this rank's
        particles) within ``halo`` of q's box (the ghost rule), ascending.

        Only rows within ``halo`` of a face of this rank's own box along a cut axis
        can be near another box, so the distances are computed for those only (the
        same lists as testing every row against every neighbour box)."""
        nbrs = self.neighbours
        if not nbrs:
            return {}
        x = np.asarray(x, dtype=float)
        cand = np.zeros(len(x), dtype=bool)
        for d in range(3):
            if self.grid[d] == 1:
                continue
            xw_c = self.coordinate(x, d)
            cand |= (xw_c - self.box_lo[d]) < halo
            cand |= (self.box_hi[d] - xw_c) < halo
        rows = np.flatnonzero(cand)
        xw = self.wrap(x[rows])
        h2 = halo * halo
        return {q: rows[self.distance2_to(q, xw) < h2] for q in nbrs}

    def min_width(self):
        """Smallest subdomain width along a cut axis (inf if nothing is cut)."""
        cut = self.grid > 1
        if not cut.any():
            return np.inf
        if self.uniform:
            return float(self.width[cut].min())
        return float(min(np.diff(self.cuts[d]).min() for d in range(3) if cut[d]))

    def describe(self):
        out = (f"grid {tuple(int(g) for g in self.grid)} over "
               f"[{', '.join(f'{a:.4g}' for a in self.lo)}] - "
               f"[{', '.join(f'{b:.4g}' for b in self.hi)}], "
               f"periodic {tuple(bool(p) for p in self.per)}")
        if not self.uniform:
            out += ", cuts " + "; ".join(
                f"{'xyz'[d]} {', '.join(f'{v:.4g}' for v in self.cuts[d][1:-1])}"
                for d in range(3) if self.grid[d] > 1)
        return out

    def coordinate(self, x, d):
        """Coordinate ``d`` of positions ``x`` as the owner test sees it (wrapped into
        [0, L) on a periodic axis)."""
        xd = np.asarray(x, dtype=float)[:, d]
        if self.per[d]:
            L = self.length[d]
            xd = xd - L * np.floor(xd / L)
        return xd


def balanced_cuts(dom, hist, bins, w_min, ranges=None, margin=0.0):
    """New slab bounds from weighted particle histograms (LAMMPS' ``balance shift``).

    ``hist[d]``: the summed weight of the particles in each of ``bins`` equal bins over
    ``ranges[d]`` (default: the current outer bounds; on an open axis the caller
    passes the particles' present extent, particles outside it counted in the edge
    bins; a periodic axis keeps [0, L)). The interior cuts go to the quantiles
    ``k / grid[d]`` of the weight (linear within a bin), then are held to two limits,
    so that a rebalance is a rebuild like any other:

    * a cut stays between its old neighbour cuts, ``max(margin, 1/10 of the slab)``
      away from them (``margin``: at least how far a particle may be outside its
      owner's box at a rebuild): a particle then changes slab by at most one per
      axis, so its new owner is a neighbour of the old;
    * every slab is at least ``w_min`` wide (the ghost halo needs a wider subdomain);
      on an open axis the outer bounds are nominal (the edge slabs extend to
      infinity) and move out as needed.

    A cut that cannot meet both keeps its place. Returns the list of cut arrays, or
    None if no cut moves."""
    new = [c.copy() for c in dom.cuts]
    moved = False
    for d in range(3):
        g = int(dom.grid[d])
        if g == 1:
            continue
        per = bool(dom.per[d])
        old = dom.cuts[d]
        lo, hi = (old[0], old[-1]) if ranges is None or ranges[d] is None \
            or per else ranges[d]
        h = np.asarray(hist[d], dtype=float)
        total = h.sum()
        if not total > 0 or not hi > lo:
            continue
        edges = np.linspace(lo, hi, bins + 1)
        cum = np.concatenate([[0.0], np.cumsum(h)])
        c = old.copy()
        c[0], c[-1] = lo, hi
        for k in range(1, g):
            t = total * k / g
            b = int(np.searchsorted(cum, t, side="left"))
            b = min(max(b, 1), bins)
            lo_w, hi_w = cum[b - 1], cum[b]
            f = (t - lo_w) / (hi_w - lo_w) if hi_w > lo_w else 0.5
            c[k] = edges[b - 1] + f * (edges[b] - edges[b - 1])
        lim_lo = np.full(g + 1, -np.inf)
        lim_hi = np.full(g + 1, np.inf)
        for k in range(1, g):
            if k > 1 or per:
                gap = old[k] - old[k - 1]
                lim_lo[k] = min(old[k - 1] + max(margin, 0.1 * gap), old[k])
            if k < g - 1 or per:
                gap = old[k + 1] - old[k]
                lim_hi[k] = max(old[k + 1] - max(margin, 0.1 * gap), old[k])
            c[k] = min(max(c[k], lim_lo[k]), lim_hi[k])
        for k in range(1, g):               # slabs at least w_min wide
            if k > 1 or per:
                c[k] = max(c[k], c[k - 1] + w_min)
        for k in range(g - 1, 0, -1):
            if k < g - 1 or per:
                c[k] = min(c[k], c[k + 1] - w_min)
        for k in range(1, g):               # (pushed past a limit: stays)
            if not lim_lo[k] <= c[k] <= lim_hi[k]:
                c[k] = old[k]
        if not per:
            c[0] = min(c[0], c[1] - w_min)
            c[-1] = max(c[-1], c[-2] + w_min)
        if np.all(np.diff(c) >= w_min * (1 - 1e-12)) and np.any(c[1:-1] != old[1:-1]):
            new[d] = c
            moved = True
    return new if moved else None


def decomposition_for(atoms, size, rank, grid=None):
    """The decomposition of a full (global) Atoms over ``size`` ranks."""
    from ..state import geometry_of
    box, per = geometry_of(atoms)
    x = atoms.arrays["positions"]
    dim = int(atoms.info.get("lsm_dim", 3))
    lo = np.zeros(3)
    hi = np.zeros(3)
    for d in range(3):
        if per[d]:
            hi[d] = box[d]
        elif len(x):
            lo[d], hi[d] = x[:, d].min(), x[:, d].max()
    if grid is None:
        grid = choose_grid(size, hi - lo, dim, per)
    grid = as_grid(grid)
    if int(np.prod(grid)) != size:
        raise ValueError(f"grid {grid} has {int(np.prod(grid))} subdomains but the job "
                         f"has {size} ranks: prod(grid) must equal the rank count")
    if dim == 2 and grid[2] != 1:
        raise ValueError(f"a 2D model cannot be cut along z: grid {grid}")
    return Decomposition(grid, lo, hi, per, rank)
