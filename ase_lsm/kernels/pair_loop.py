"""Pair loop over a Verlet list: eq. (2) of Abe, Place & Mora (2004).

Unbonded particles (pair not joined by an intact bond) repel only while they overlap:
gap g = r - (R_i + R_j) < 0, force on i ``+k g d / r`` (pushed away from j), energy
``k/2 g^2``. ``pb[p]`` is the bond index joining the pair, or -1; a pair whose bond is
intact is skipped, so a broken bond turns into a contact candidate immediately.

``n_local``: as in ``bond_loop``, a pair with one ghost end (index >= n_local) counts
its energy and virial with weight 1/2; serial callers pass ``n_local = len(x)``.
"""
import numpy as np
from numba import njit

from .geometry import separation_hoisted


@njit(cache=True)
def repulsion_loop(x, radius, pi, pj, pb, law, npairs, intact, k, box, per,
                   f, e_atom, want_e_atom, vir, want_vir, n_local, want_e=True):
    """Accumulate repulsion forces. Returns (energy, max_overlap_ratio, bad_pair).

    ``max_overlap_ratio`` is max(-g / (R_i + R_j)) over touching pairs (0 if none);
    ``bad_pair`` is the index of a coincident pair (r == 0) or -1. ``law[p]``
    selects the pairs this law governs (tag selections of the scene).
    """
    e_tot = 0.0
    worst = 0.0
    bad = -1
    px, py, pz = per[0], per[1], per[2]
    lx, ly, lz = box[0], box[1], box[2]
    # rows as unsigned ints: numba then omits its negative-index wraparound on
    # every array access (~10% of the bond loop, measured)
    nloc = np.uint64(n_local)
    serial = n_local >= x.shape[0]     # no ghost rows: every weight is 1
    want_e = want_e or want_e_atom
    bonded = intact.shape[0] > 0       # no bond table: pb is all -1, not read
    # (the bonded-row test is written out in each loop: as an inline helper taking
    # the arrays it made the contact loop 2.5-3x slower, measured)
    for p in range(npairs):
        if bonded:
            b = pb[p]
            if b >= 0 and intact[b]:
                continue
        if not law[p]:
            continue
        i = np.uint64(pi[p])
        j = np.uint64(pj[p])
        dx, dy, dz = separation_hoisted(x, i, j, px, py, pz, lx, ly, lz)
        r2 = dx * dx + dy * dy + dz * dz
        rs = radius[i] + radius[j]
        if r2 >= rs * rs:
            continue
        if r2 == 0.0:
            bad = p
            continue
        r = np.sqrt(r2)
        g = r - rs
        if -g > worst * rs:
            worst = -g / rs
        fr = k * g / r
        fx = fr * dx
        fy = fr * dy
        fz = fr * dz
        f[i, 0] += fx
        f[i, 1] += fy
        f[i, 2] += fz
        f[j, 0] -= fx
        f[j, 1] -= fy
        f[j, 2] -= fz
        w = 1.0 if (serial or (i < nloc and j < nloc)) else 0.5
        if want_e:
            e = 0.5 * k * g * g
            e_tot += w * e
            if want_e_atom:
                e_atom[i] += 0.5 * e
                e_atom[j] += 0.5 * e
        if want_vir:
            fw = w * fr
            vir[0] += fw * dx * dx
            vir[1] += fw * dy * dy
            vir[2] += fw * dz * dz
            vir[3] += fw * dy * dz
            vir[4] += fw * dx * dz
            vir[5] += fw * dx * dy
    return e_tot, worst, bad
