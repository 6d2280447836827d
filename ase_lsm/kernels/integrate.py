"""Velocity Verlet pieces, in place, with exactly ASE VelocityVerlet's arithmetic.

ASE: ``p += 0.5 * dt * f``; ``x_new = x + dt * p / m``; forces; ``p += 0.5 * dt * f``.
Doing the same operations in the same order keeps LSMVerlet bit-for-bit equal to ASE's.
"""
import numpy as np
from numba import njit


@njit(cache=True)
def same_positions(x, x_ref):
    """True if x == x_ref elementwise (the calculator's cached forces are valid)."""
    if x.shape != x_ref.shape:
        return False
    for a in range(x.shape[0]):
        for d in range(3):
            if x[a, d] != x_ref[a, d]:
                return False
    return True


@njit(cache=True)
def kick_drift(x, p, f, m, dt, dim):
    """p += dt/2 f; x += dt p / m. Returns max |p|/m (for the fast-particle guard)."""
    hdt = 0.5 * dt
    vmax2 = 0.0
    nd = 3 if dim == 3 else 2
    for a in range(x.shape[0]):
        inv = m[a]
        v2 = 0.0
        for d in range(nd):
            p[a, d] += hdt * f[a, d]
            x[a, d] = x[a, d] + dt * p[a, d] / inv
            v = p[a, d] / inv
            v2 += v * v
        if v2 > vmax2:
            vmax2 = v2
    return np.sqrt(vmax2)


@njit(cache=True)
def kick(p, f, dt, dim):
    """p += dt/2 f. Returns True if every force component is finite."""
    hdt = 0.5 * dt
    ok = True
    nd = 3 if dim == 3 else 2
    for a in range(p.shape[0]):
        for d in range(nd):
            fd = f[a, d]
            if not np.isfinite(fd):
                ok = False
            p[a, d] += hdt * fd
    return ok


@njit(cache=True)
def damped_kick(p, f, m, h, alpha, damped, fixed, dim):
    """p += h (f - alpha |f| sign(p)) on damped particles (local, non-viscous
    damping), p += h f elsewhere, p = 0 on fixed particles.

    Returns (kinetic energy removed by the damping relative to the plain kick,
    True if every force is finite).
    """
    removed = 0.0
    ok = True
    nd = 3 if dim == 3 else 2
    for a in range(p.shape[0]):
        if fixed[a]:
            for d in range(3):
                p[a, d] = 0.0
            continue
        for d in range(nd):
            fd = f[a, d]
            if not np.isfinite(fd):
                ok = False
            plain = p[a, d] + h * fd
            if damped[a] and p[a, d] != 0.0:
                fd -= alpha * abs(fd) * np.sign(p[a, d])
            new = p[a, d] + h * fd
            removed += 0.5 * (plain * plain - new * new) / m[a]
            p[a, d] = new
    return removed, ok


@njit(cache=True)
def drift(x, p, m, dt, fixed, dim):
    """x += dt p / m on free particles. Returns max |p|/m."""
    vmax2 = 0.0
    nd = 3 if dim == 3 else 2
    for a in range(x.shape[0]):
        if fixed[a]:
            continue
        v2 = 0.0
        for d in range(nd):
            x[a, d] = x[a, d] + dt * p[a, d] / m[a]
            v = p[a, d] / m[a]
            v2 += v * v
        if v2 > vmax2:
            vmax2 = v2
    return np.sqrt(vmax2)
