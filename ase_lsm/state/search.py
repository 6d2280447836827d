"""Touching pairs: the default bond search (gap within a tolerance)."""
import numpy as np

from .neighbors import NeighborList


def touching_pairs(x, radius, box, per, tol):
    """Index pairs (i < j) with gap r - R_i - R_j <= tol (R_i + R_j); (n, 2) int64."""
    n = len(x)
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    rmax = float(radius.max())
    nl = NeighborList(skin=max(2.0 * tol * 2.0 * rmax, 1e-9 * rmax))
    nl.build(x, radius, box, per)
    pi, pj = nl.pi[:nl.npairs], nl.pj[:nl.npairs]
    d = np.empty((len(pi), 3))
    d[:] = x[pj] - x[pi]
    for ax in range(3):
        if per[ax]:
            d[:, ax] -= box[ax] * np.rint(d[:, ax] / box[ax])
    r = np.sqrt((d * d).sum(axis=1))
    keep = r <= (1.0 + tol) * (radius[pi] + radius[pj])
    return np.stack([pi[keep], pj[keep]], axis=1)
