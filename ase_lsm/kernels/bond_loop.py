"""Bond loop: eq. (1) of Abe, Place & Mora (2004), F = k (r - r0) e, broken beyond r_break.

Sign convention: d = x_j - x_i, r = |d|. For an intact bond with r <= r_break the force
on i is ``+k (r - r0) d / r`` (pulled towards j when stretched) and on j the opposite;
energy ``k/2 (r - r0)^2``; virial (ASE stress numerator, tension positive)
``k (r - r0) / r * d (x) d``.

A bond with r > r_break exerts no force at this evaluation and its index is written to
``broken``; the caller decides whether that is committed (see calculator.py). A bond of
length 0 is reported through ``status`` instead of producing NaN.

``n_local`` (domain decomposition, LAMMPS ``nlocal``): rows ``>= n_local`` are ghost
copies of another rank's particles. A bond with one ghost end is also evaluated on the
ghost's rank, so its energy and virial are counted with weight 1/2 here (weight 1 when
both ends are local); forces are written for both ends and the caller discards ghost
rows. Serial callers pass ``n_local = len(x)``: every weight is exactly 1.0.
"""
import numpy as np
from numba import njit

from .geometry import separation


@njit(cache=True)
def bond_loop(x, bi, bj, r0, k, r_break, intact, box, per,
              f, e_atom, want_e_atom, vir, want_vir, broken, n_local, r_now):
    """Accumulate bond forces into ``f`` (N, 3).

    Returns (energy, n_broken, bad_bond): ``broken[:n_broken]`` are the bond indices
    found beyond r_break; ``bad_bond`` is the index of a zero-length bond or -1.
    ``r_now[b]`` receives the length of every intact bond (the energy accounting of
    breaks needs the length at the previous step).
    """
    # periodic lengths and flags, and the virial sums, live in scalars: numba cannot
    # prove that the force stores leave them unchanged, so array reads would repeat
    px, py, pz = per[0], per[1], per[2]
    lx, ly, lz = box[0], box[1], box[2]
    e_tot = 0.0
    v0 = v1 = v2 = v3 = v4 = v5 = 0.0
    nb = 0
    bad = -1
    for b in range(bi.shape[0]):
        if not intact[b]:
            continue
        i = bi[b]
        j = bj[b]
        dx = x[j, 0] - x[i, 0]
        dy = x[j, 1] - x[i, 1]
        dz = x[j, 2] - x[i, 2]
        if px:
            dx -= lx * np.rint(dx / lx)
        if py:
            dy -= ly * np.rint(dy / ly)
        if pz:
            dz -= lz * np.rint(dz / lz)
        r = np.sqrt(dx * dx + dy * dy + dz * dz)
        r_now[b] = r
        if r > r_break[b]:
            broken[nb] = b
            nb += 1
            continue
        if r == 0.0:
            bad = b
            continue
        s = r - r0[b]
        fr = k[b] * s / r
        fx = fr * dx
        fy = fr * dy
        fz = fr * dz
        f[i, 0] += fx
        f[i, 1] += fy
        f[i, 2] += fz
        f[j, 0] -= fx
        f[j, 1] -= fy
        f[j, 2] -= fz
        e = 0.5 * k[b] * s * s
        w = 1.0 if (i < n_local and j < n_local) else 0.5
        e_tot += w * e
        if want_e_atom:
            e_atom[i] += 0.5 * e
            e_atom[j] += 0.5 * e
        if want_vir:
            fw = w * fr
            v0 += fw * dx * dx
            v1 += fw * dy * dy
            v2 += fw * dz * dz
            v3 += fw * dy * dz
            v4 += fw * dx * dz
            v5 += fw * dx * dy
    if want_vir:
        vir[0] += v0
        vir[1] += v1
        vir[2] += v2
        vir[3] += v3
        vir[4] += v4
        vir[5] += v5
    return e_tot, nb, bad


@njit(cache=True)
def bond_lengths(x, bi, bj, box, per, out):
    """Current length of every bond (intact or not) into ``out``."""
    for b in range(bi.shape[0]):
        dx, dy, dz = separation(x, bi[b], bj[b], box, per)
        out[b] = np.sqrt(dx * dx + dy * dy + dz * dz)
