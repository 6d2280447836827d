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
