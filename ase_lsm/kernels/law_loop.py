"""Contact loops that take the force law as an argument (numba specialises one loop
per law: the HOOMD "template evaluator", sarracen's ``weight_function``).

A *normal law* is an ``@njit`` function ``law(r, ri, rj, p) -> (fn, e, kt)`` of the
centre distance ``r`` of two touching particles (``r < ri + rj``), their radii and a
float64 parameter array ``p``: the repulsive normal force ``fn`` [force], the normal
elastic energy ``e`` [energy] and the tangential stiffness ``kt`` [force / length] the
shear spring has at this overlap (ignored by :func:`pair_law_loop`). Examples:
Hertz-Mindlin (``effects/hertz_mindlin.py``), and user laws (docs/extending.md).

:func:`pair_law_loop` runs a law without history; :func:`frictional_law_loop` adds
the incremental shear spring with the Coulomb cap of ``contact_loop.py`` (static
``mu_s``, dynamic ``mu_d``, history per pair row, staged into ``new_*``, optional
particle rotation at the contact point), with the spring stiffness ``kt`` of the
current overlap. Conventions (``n_local`` weights, ``pb``/``intact`` exclusion of
bonded pairs, ``law`` row masks, virial) are those of the other pair loops.
"""
import numpy as np
from numba import njit

from .geometry import separation
from .quaternion import turned_minus_identity


@njit(cache=True)
def pair_law_loop(normal, p, x, radius, pi, pj, pb, sel, npairs, intact, box, per,
                  f, e_atom, want_e_atom, vir, want_vir, n_local):
    """Forces of a history-free contact law. Returns (energy, bad_pair)."""
    e_tot = 0.0
    bad = -1
    for k in range(npairs):
        b = pb[k]
        if b >= 0 and intact[b]:
            continue
        if not sel[k]:
            continue
        i = pi[k]
        j = pj[k]
        dx, dy, dz = separation(x, i, j, box, per)
        r2 = dx * dx + dy * dy + dz * dz
        rs = radius[i] + radius[j]
        if r2 >= rs * rs:
            continue
        if r2 == 0.0:
            bad = k
            continue
        r = np.sqrt(r2)
        fn, e, _ = normal(r, radius[i], radius[j], p)
        fr = fn / r
        fx = -fr * dx
        fy = -fr * dy
        fz = -fr * dz
        f[i, 0] += fx
        f[i, 1] += fy
        f[i, 2] += fz
        f[j, 0] -= fx
        f[j, 1] -= fy
        f[j, 2] -= fz
        w = 1.0 if (i < n_local and j < n_local) else 0.5
        e_tot += w * e
        if want_e_atom:
            e_atom[i] += 0.5 * e
            e_atom[j] += 0.5 * e
        if want_vir:
            vir[0] += w * dx * fx
            vir[1] += w * dy * fy
            vir[2] += w * dz * fz
            vir[3] += w * dy * fz
            vir[4] += w * dx * fz
            vir[5] += w * dx * fy
    return e_tot, bad


@njit(cache=True)
def frictional_law_loop(normal, p, mu_s, mu_d, x, q, q_ref, radius, pi, pj, pb, sel,
                        npairs, intact, box, per, ft, d0, slip, active, new_ft,
                        new_d0, new_slip, new_active, f, tq, e_atom, want_e_atom, vir,
                        want_vir, n_local, rotational):
    """A contact law with a Coulomb-capped incremental shear spring.

    As ``contact_loop.friction_loop`` (see its docstring for the history algorithm,
    the objectivity of the turned spring and the slip work), with ``fn`` and the
    spring stiffness ``kt`` from ``normal`` at the current overlap. A lost contact
    dissipates its spring's energy at the committed step, ``|ft|^2 / 2 kt(d0)``.
    Returns (elastic energy, energy dissipated, bad_pair).
    """
    e_tot = 0.0
    e_diss = 0.0
    bad = -1
    for k in range(npairs):
        new_active[k] = False
        new_slip[k] = False
        new_ft[k, 0] = 0.0
        new_ft[k, 1] = 0.0
        new_ft[k, 2] = 0.0
        b = pb[k]
        if b >= 0 and intact[b]:
            continue
        if not sel[k]:
            continue
        i = pi[k]
        j = pj[k]
        w = 1.0 if (i < n_local and j < n_local) else 0.5
        dx, dy, dz = separation(x, i, j, box, per)
        r2 = dx * dx + dy * dy + dz * dz
        rs = radius[i] + radius[j]
        if r2 >= rs * rs:
            if active[k]:
                # contact lost: the spring's energy at the committed step is lost
                r_c = np.sqrt(d0[k, 0] ** 2 + d0[k, 1] ** 2 + d0[k, 2] ** 2)
                if r_c < rs:
                    _, _, kt_c = normal(r_c, radius[i], radius[j], p)
                    if kt_c > 0.0:
                        e_diss += w * 0.5 * (ft[k, 0] ** 2 + ft[k, 1] ** 2
                                             + ft[k, 2] ** 2) / kt_c
            continue
        if r2 == 0.0:
            bad = k
            continue
        r = np.sqrt(r2)
        nx = dx / r
        ny = dy / r
        nz = dz / r
        fn, e_n, kt = normal(r, radius[i], radius[j], p)
        tx = 0.0
        ty = 0.0
        tz = 0.0
        ox_r = 0.0
        oy_r = 0.0
        oz_r = 0.0
        uxt = 0.0
        uyt = 0.0
        uzt = 0.0
        mag0_sq = 0.0
        if active[k]:
            ox = ft[k, 0]
            oy = ft[k, 1]
            oz = ft[k, 2]
            mag0 = np.sqrt(ox * ox + oy * oy + oz * oz)
            on = ox * nx + oy * ny + oz * nz
            ox -= on * nx
            oy -= on * ny
            oz -= on * nz
            mag1 = np.sqrt(ox * ox + oy * oy + oz * oz)
            if mag1 > 0.0:
                s = mag0 / mag1
                tx = ox * s
                ty = oy * s
                tz = oz * s
            ox_r = tx
            oy_r = ty
            oz_r = tz
            mag0_sq = mag0 * mag0
            ux = dx - d0[k, 0]
            uy = dy - d0[k, 1]
            uz = dz - d0[k, 2]
            if rotational:
                ci = radius[i] / rs
                cj = radius[j] / rs
                ax_, ay_, az_ = turned_minus_identity(q, q_ref, i, ci * d0[k, 0],
                                                      ci * d0[k, 1], ci * d0[k, 2], False)
                bx_, by_, bz_ = turned_minus_identity(q, q_ref, i, ci * dx, ci * dy,
                                                      ci * dz, True)
                rix = 0.5 * (ax_ - bx_)
                riy = 0.5 * (ay_ - by_)
                riz = 0.5 * (az_ - bz_)
                ax_, ay_, az_ = turned_minus_identity(q, q_ref, j, -cj * d0[k, 0],
                                                      -cj * d0[k, 1], -cj * d0[k, 2],
                                                      False)
                bx_, by_, bz_ = turned_minus_identity(q, q_ref, j, -cj * dx, -cj * dy,
                                                      -cj * dz, True)
                ux += 0.5 * (ax_ - bx_) - rix
                uy += 0.5 * (ay_ - by_) - riy
                uz += 0.5 * (az_ - bz_) - riz
            un = ux * nx + uy * ny + uz * nz
            uxt = ux - un * nx
            uyt = uy - un * ny
            uzt = uz - un * nz
            tx += kt * uxt
            ty += kt * uyt
            tz += kt * uzt
        mag = np.sqrt(tx * tx + ty * ty + tz * tz)
        limit = (mu_d if slip[k] else mu_s) * fn
        slipping = False
        if mag > limit and mag > 0.0:
            slipping = True
            scale = mu_d * fn / mag
            tx_s = tx * scale
            ty_s = ty * scale
            tz_s = tz * scale
            work = 0.5 * ((ox_r + tx_s) * uxt + (oy_r + ty_s) * uyt
                          + (oz_r + tz_s) * uzt)
            e_diss += w * (work - 0.5 * ((mu_d * fn) ** 2 - mag0_sq) / kt)
            tx = tx_s
            ty = ty_s
            tz = tz_s
        new_active[k] = True
        new_slip[k] = slipping
        new_ft[k, 0] = tx
        new_ft[k, 1] = ty
        new_ft[k, 2] = tz
        new_d0[k, 0] = dx
        new_d0[k, 1] = dy
        new_d0[k, 2] = dz
        fx = -fn * nx + tx
        fy = -fn * ny + ty
        fz = -fn * nz + tz
        f[i, 0] += fx
        f[i, 1] += fy
        f[i, 2] += fz
        f[j, 0] -= fx
        f[j, 1] -= fy
        f[j, 2] -= fz
        if rotational:
            txd = dy * tz - dz * ty
            tyd = dz * tx - dx * tz
            tzd = dx * ty - dy * tx
            si = radius[i] / rs
            sj = radius[j] / rs
            tq[i, 0] += si * txd
            tq[i, 1] += si * tyd
            tq[i, 2] += si * tzd
            tq[j, 0] += sj * txd
            tq[j, 1] += sj * tyd
            tq[j, 2] += sj * tzd
        e = e_n
        if kt > 0.0:
            e += 0.5 * (tx * tx + ty * ty + tz * tz) / kt
        e_tot += w * e
        if want_e_atom:
            e_atom[i] += 0.5 * e
            e_atom[j] += 0.5 * e
        if want_vir:
            vir[0] += w * dx * fx
            vir[1] += w * dy * fy
            vir[2] += w * dz * fz
            vir[3] += w * dy * fz
            vir[4] += w * dx * fz
            vir[5] += w * dx * fy
    return e_tot, e_diss, bad
