"""Minimum-image separation shared by every pair and bond loop."""
import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def separation(x, i, j, box, per):
    """Vector x[j] - x[i], wrapped to the nearest periodic image on periodic axes.

    box : (3,) float64, orthorhombic periodic lengths; per : (3,) bool.
    """
    dx = x[j, 0] - x[i, 0]
    dy = x[j, 1] - x[i, 1]
    dz = x[j, 2] - x[i, 2]
    if per[0]:
        dx -= box[0] * np.rint(dx / box[0])
    if per[1]:
        dy -= box[1] * np.rint(dy / box[1])
    if per[2]:
        dz -= box[2] * np.rint(dz / box[2])
    return dx, dy, dz


@njit(cache=True, inline="always")
def separation_hoisted(x, i, j, px, py, pz, lx, ly, lz):
    """:func:`separation` with the periodic flags and lengths passed as scalars: loops
    hoist them out of the loop body (numba cannot prove that force stores leave the
    ``box``/``per`` arrays unchanged, so array reads would repeat every iteration)."""
    dx = x[j, 0] - x[i, 0]
    dy = x[j, 1] - x[i, 1]
    dz = x[j, 2] - x[i, 2]
    if px:
        dx -= lx * np.rint(dx / lx)
    if py:
        dy -= ly * np.rint(dy / ly)
    if pz:
        dz -= lz * np.rint(dz / lz)
    return dx, dy, dz
