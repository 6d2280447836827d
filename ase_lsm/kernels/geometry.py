"""Minimum-image separation shared by every pair and bond loop."""
import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def separation_2d(x, i, j, px, py, lx, ly):
    """:func:`separation_hoisted` of a planar model (z not periodic, every particle
    at one z): z is not read, its difference is 0.0."""
    dx = x[j, 0] - x[i, 0]
    dy = x[j, 1] - x[i, 1]
    if px:
        dx -= lx * np.rint(dx * (1.0 / lx))
    if py:
        dy -= ly * np.rint(dy * (1.0 / ly))
    return dx, dy, 0.0


@njit(cache=True, inline="always")
def separation_hoisted(x, i, j, px, py, pz, lx, ly, lz):
    """Vector x[j] - x[i], wrapped to the nearest periodic image on periodic axes.

    The periodic flags and orthorhombic lengths come as scalars, read from the
    ``per``/``box`` arrays once before the loop: numba cannot prove that force
    stores leave those arrays unchanged, and re-reading them for every pair made
    the wrap cost ~20 ns per pair (measured, granular scene)."""
    # 1 / l is loop-invariant (hoisted by the compiler): a multiply, not a divide.
    # rint(d / l) and rint(d * (1 / l)) can only differ where d / l is within an
    # ulp of a half-integer, i.e. |d| = l / 2 >= the interaction range (cells are
    # refused below two ranges), so no interacting pair's image changes.
    dx, dy, _ = separation_2d(x, i, j, px, py, lx, ly)
    dz = x[j, 2] - x[i, 2]
    if pz:
        dz -= lz * np.rint(dz * (1.0 / lz))
    return dx, dy, dz


@njit(cache=True, inline="always")
def displacement2(x, x_ref, a):
    """|x[a] - x_ref[a]|^2 (raw, unwrapped coordinates): the half-skin test's
    measure, one definition for the drift kernels and ``max_displacement2``."""
    dx = x[a, 0] - x_ref[a, 0]
    dy = x[a, 1] - x_ref[a, 1]
    dz = x[a, 2] - x_ref[a, 2]
    return dx * dx + dy * dy + dz * dz


@njit(cache=True)
def finite_and_planar(x, planar):
    """True if every coordinate is finite and, with ``planar``, every z equals the
    first (one pass, no temporaries: the check of positions set from outside)."""
    n = x.shape[0]
    z0 = x[0, 2] if n else 0.0
    acc = 0.0           # v - v is 0 for a finite v, NaN for NaN and +-inf
    dz = 0.0
    for a in range(n):
        acc += (x[a, 0] - x[a, 0]) + (x[a, 1] - x[a, 1]) + (x[a, 2] - x[a, 2])
        dz = max(dz, abs(x[a, 2] - z0))
    return acc == 0.0 and not (planar and dz != 0.0)
