"""Per-particle loops: body forces, walls, damping. In place, no allocation."""
import numpy as np
from numba import njit


@njit(cache=True)
def body_force(x, m, sel, acc, use_mass, f, e_atom, want_e_atom):
    """F = m a (use_mass) or F = a on selected particles; returns potential -F . x."""
    e = 0.0
    for a in range(x.shape[0]):
        if not sel[a]:
            continue
        s = m[a] if use_mass else 1.0
        fx = s * acc[0]
        fy = s * acc[1]
        fz = s * acc[2]
        f[a, 0] += fx
        f[a, 1] += fy
        f[a, 2] += fz
        ea = -(fx * x[a, 0] + fy * x[a, 1] + fz * x[a, 2])
        e += ea
        if want_e_atom:
            e_atom[a] += ea
    return e


#: the ``rows`` of :func:`elastic_wall` for "every selected particle"
ALL_ROWS = np.full(1, -1, dtype=np.int64)


@njit(cache=True)
def elastic_wall(x, radius, sel, rows, origin, normal, k, f, e_atom, want_e_atom,
                 fw):
    """Repulsive plane; adds the force the particles exert on the wall into fw (3,).

    ``rows``: the particles to test, increasing (:func:`wall_candidates`: the
    others cannot touch, so the same operations in the same order on every one that
    touches as the full scan, bit for bit), or :data:`ALL_ROWS`: every selected
    one (``sel``)."""
    e = 0.0
    every = rows.shape[0] == 1 and rows[0] < 0
    m = x.shape[0] if every else rows.shape[0]
    for t in range(m):
        a = t if every else rows[t]
        if every and not sel[a]:
            continue
        s = ((x[a, 0] - origin[0]) * normal[0] + (x[a, 1] - origin[1]) * normal[1]
             + (x[a, 2] - origin[2]) * normal[2])
        pen = radius[a] - s
        if pen <= 0.0:
            continue
        fm = k * pen
        for d in range(3):
            f[a, d] += fm * normal[d]
            fw[d] -= fm * normal[d]
        ea = 0.5 * k * pen * pen
        e += ea
        if want_e_atom:
            e_atom[a] += ea
    return e


@njit(cache=True)
def wall_candidates(x, radius, sel, origin, normal, margin):
    """Rows (increasing) of the selected particles less than ``margin`` beyond
    touching the plane: ``(x - origin) . n - R < margin``, and those whose distance
    is not a number (as in the full scan, their NaN forces then stop the run)."""
    n = 0
    out = np.empty(x.shape[0], dtype=np.int64)
    for a in range(x.shape[0]):
        if not sel[a]:
            continue
        s = ((x[a, 0] - origin[0]) * normal[0] + (x[a, 1] - origin[1]) * normal[1]
             + (x[a, 2] - origin[2]) * normal[2])
        if not s - radius[a] >= margin:
            out[n] = a
            n += 1
    return out[:n].copy()


@njit(cache=True)
def bonded_wall(x, idx, x0, shift, normal, kn, ks, f, e_atom, want_e_atom, fw):
    """Springs on u = (x - x0) - shift: -kn (u.n) n - ks (u - (u.n) n)."""
    e = 0.0
    for t in range(idx.shape[0]):
        a = idx[t]
        ux = x[a, 0] - x0[t, 0] - shift[0]
        uy = x[a, 1] - x0[t, 1] - shift[1]
        uz = x[a, 2] - x0[t, 2] - shift[2]
        un = ux * normal[0] + uy * normal[1] + uz * normal[2]
        tx = ux - un * normal[0]
        ty = uy - un * normal[1]
        tz = uz - un * normal[2]
        fx = -kn * un * normal[0] - ks * tx
        fy = -kn * un * normal[1] - ks * ty
        fz = -kn * un * normal[2] - ks * tz
        f[a, 0] += fx
        f[a, 1] += fy
        f[a, 2] += fz
        fw[0] -= fx
        fw[1] -= fy
        fw[2] -= fz
        ea = 0.5 * kn * un * un + 0.5 * ks * (tx * tx + ty * ty + tz * tz)
        e += ea
        if want_e_atom:
            e_atom[a] += ea
    return e


@njit(cache=True)
def viscous_damping(p, m, sel, factor):
    """p <- p * factor on selected particles; returns the kinetic energy removed."""
    de = 0.0
    for a in range(p.shape[0]):
        if not sel[a]:
            continue
        for d in range(3):
            before = p[a, d]
            after = before * factor
            p[a, d] = after
            de += 0.5 * (before * before - after * after) / m[a]
    return de


@njit(cache=True)
def rot_viscous_damping(w, inv_inertia, sel, factor):
    """omega <- omega * factor on selected particles (viscous damping of the spin);
    returns the rotational kinetic energy removed, sum 1/2 I (|w|^2 before - after),
    I = 1 / inv_inertia: one pass, no temporaries (numpy's masked copies of w took
    ~1 ms per step at 3e4 particles, measured)."""
    de = 0.0
    for a in range(w.shape[0]):
        if not sel[a]:
            continue
        s = 0.0
        for d in range(3):
            before = w[a, d]
            after = before * factor
            w[a, d] = after
            s += before * before - after * after
        de += 0.5 * s / inv_inertia[a]
    return de


@njit(cache=True)
def local_damping_force(f, p, sel, alpha, out):
    """out = f - alpha |f| sign(v) per component on selected particles, else f."""
    for a in range(f.shape[0]):
        for d in range(3):
            fd = f[a, d]
            if sel[a] and p[a, d] != 0.0:
                fd -= alpha * abs(fd) * np.sign(p[a, d])
            out[a, d] = fd
