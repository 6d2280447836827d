"""Spatial order of particles: neighbours in space become neighbours in memory.

The force loops visit the pair rows in the order of the particles' global ids
(``neighbors.canonical_pair_order``) and read both ends of every row. When the ids
and the rows of ``atoms`` follow the particles through space, consecutive rows read
nearby memory and each particle's data is fetched into the cache once for all its
rows; when they are random in space (the insertion order of a random packing, a file
written by another tool), nearly every read is a cache miss. LAMMPS sorts its atoms
by bins for the same reason (``atom_modify sort``); an ASE calculator cannot reorder
the user's atoms, so the order is chosen when a sample is built:
:func:`~ase_lsm.lattice.random_packing` returns its particles in this order, and
:func:`spatially_sorted` puts any other sample in it before a calculator is attached.

The order is that of LAMMPS's sort: bins of the mean particle spacing
``(volume / N) ** (1 / dim)``, taken row by row with the shortest axis of the sample
fastest and the longest slowest (an axis thinner than a spacing has one bin). A
row sweep keeps the rows of the last two slabs of bins in the cache and reads
memory in streams the CPU prefetches. Measured by ``python -m ase_lsm.bench
order`` (polydisperse packings, radii 0.2-1.0; docs/benchmarks.md): insertion
order takes 1.0x the time per step of this order at 15,438 particles, 1.08x
(Friction) and 1.29x (rotating grains) at 51,992, 1.46x and 1.86x at 195,831. A
Z-order (Morton) curve gained less (1.41x against 1.58x at 85,809 rotating grains,
1.90x against 2.18x at 351,418, radii 0.1-1.0): the prefetcher cannot follow its
jumps between blocks.
"""
import numpy as np

from .particles import DIM, ID


def _bins(x):
    """(lo, span, h, nb) of the bins of the mean spacing over the sample ``x``
    (N, d): origin and extent per axis, the bins' edge, their count per axis. An
    axis thinner than a spacing (a flat 3D sample, a single row) is not counted in
    the spacing and has one bin."""
    n = len(x)
    # (column by column: numpy's reduction over axis 0 of rows of 2-3 values took
    # 10x as long, 0.27 s at 1e7 particles)
    lo = np.array([x[:, a].min() for a in range(x.shape[1])])
    span = np.array([x[:, a].max() for a in range(x.shape[1])]) - lo
    thick = span > 0
    while True:
        h = float(np.prod(span[thick]) / n) ** (1.0 / max(int(thick.sum()), 1))
        thin = thick & (span < h)
        if not thin.any():
            break
        thick &= ~thin
    if not thick.any() or not h > 0:
        return lo, span, 1.0, np.ones(len(span), dtype=np.int64)
    nb = np.where(thick, np.floor(span / h), 0).astype(np.int64) + 1
    if float(np.prod(nb.astype(float))) >= 2.0 ** 62:
        raise ValueError(f"positions span {span.tolist()} in bins of {h:.3g}: too "
                         "many bins for a 64-bit key (is a coordinate far off?)")
    return lo, span, h, nb


def spatial_order(positions, dim=3):
    """The permutation that puts ``positions`` (N, 3) in bin order: ``positions[p]``
    runs through bins of the mean spacing row by row, the shortest axis fastest
    (within a bin, the particles keep their order). ``dim`` 2 orders by x and y."""
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {dim!r}")
    x = np.asarray(positions, dtype=float)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {x.shape}")
    n = len(x)
    if n < 2:
        return np.arange(n, dtype=np.int64)
    if not np.all(np.isfinite(x)):
        raise ValueError("positions contain NaN or inf: they have no spatial order")
    x = x[:, :dim]
    lo, span, h, nb = _bins(x)
    key = np.zeros(n, dtype=np.int64)
    for a in np.argsort(-span, kind="stable"):       # the longest axis slowest
        c = np.minimum(((x[:, a] - lo[a]) / h).astype(np.int64), nb[a] - 1)
        key = key * nb[a] + c
    return np.argsort(key, kind="stable")


#: samples below this many particles fit the caches in any order (docs/benchmarks.md,
#: bench order: 1.0x at 15,438 particles, 1.08-1.29x at 51,992)
SCATTER_MIN_N = 40_000
#: the median step between consecutive particles, in mean spacings, beyond which an
#: order counts as scattered (bin order and lattices: ~1; random: ~0.5 N^(1/2) in
#: 2D, ~0.66 N^(1/3) in 3D, i.e. > 100 and > 20 at 40,000 particles)
SCATTER_STEP = 10.0


#: consecutive pairs whose median step is taken (evenly spaced through the rows):
#: the measure then costs O(N) passes, not a sort (1.6-2.2 s at 1e7 particles)
SCATTER_SAMPLE = 20_000


def scattered(positions, ids, dim=3):
    """None if consecutive rows, and consecutive ids, are mostly near in space (or
    the sample is small); else the median distance between consecutive particles
    of the worse of the two orders, in mean spacings (over :data:`SCATTER_SAMPLE`
    evenly spaced pairs). The force loops visit the pair rows by id and read the
    rows: both orders decide their memory locality."""
    x = np.asarray(positions, dtype=float)[:, :dim]
    n = len(x)
    if n < SCATTER_MIN_N or not np.all(np.isfinite(x)):
        return None
    h = _bins(x)[2]
    k = np.unique(np.linspace(0, n - 2, min(SCATTER_SAMPLE, n - 1)).astype(np.int64))
    ids = np.asarray(ids)
    orders = [None]
    if not np.all(ids[1:] > ids[:-1]):          # (ids in row order: the same order)
        orders.append(np.argsort(ids, kind="stable"))
    worst = 0.0
    for rows in orders:
        a, b = (k, k + 1) if rows is None else (rows[k], rows[k + 1])
        step = np.sqrt(((x[b] - x[a]) ** 2).sum(axis=1))
        worst = max(worst, float(np.median(step)) / h)
    return worst if worst > SCATTER_STEP else None


def spatially_sorted(atoms, renumber=True):
    """A copy of ``atoms`` with its particles in :func:`spatial_order` (every per-
    particle array permuted alike; a sample with constraints is refused, as they
    refer to rows: add them after sorting).

    ``renumber`` (default): the global ids ``lsm_id`` become 0..N-1 in the new order,
    so that the pair rows, ordered by id, follow space too (what gives the force
    loops their locality); ``renumber=False`` keeps each particle's id. Use it on a
    sample before a calculator is attached: the copy has none, and a calculator's
    bond and contact state refers to the old rows.
    """
    if getattr(atoms, "constraints", None):
        raise ValueError("spatially_sorted: these atoms have constraints, which "
                         "refer to rows; sort the sample first, then add them")
    dim = int(atoms.info.get(DIM, 3))
    p = spatial_order(atoms.positions, dim)
    out = atoms[p]
    out.calc = None
    if renumber or ID not in out.arrays:
        out.arrays[ID] = np.arange(len(out), dtype=np.int64)
    return out
