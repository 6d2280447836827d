"""Velocity Verlet pieces, in place, with exactly ASE VelocityVerlet's arithmetic.

ASE: ``p += 0.5 * dt * f``; ``x_new = x + dt * p / m``; forces; ``p += 0.5 * dt * f``.
Doing the same operations in the same order keeps LSMVerlet bit-for-bit equal to ASE's.
"""
import numpy as np
from numba import njit

from .geometry import displacement2
from .quaternion import relative_rotations, relative_rotations_z

#: ``x_ref`` of :func:`kick_drift` / :func:`drift` when there is nothing to compare
NO_REFERENCE = np.zeros((0, 3))
#: ``q_ref`` / ``dq`` of :func:`rot_kick_drift` when no rotation is measured
NO_QUAT = np.zeros((0, 4))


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
def same_values(a, b):
    """True if two 1D arrays are elementwise equal (no temporaries, early exit).

    By blocks of 256 elements counted without a branch (LLVM vectorizes them),
    exiting after the first block with a difference: 2.5x faster than a branch per
    element when they are equal (10.4 against 26.7 us for 65,536 doubles), which
    is what ASE's cache check finds twice per plain VelocityVerlet step."""
    if a.shape != b.shape:
        return False
    n = a.shape[0]
    full = n - n % 256
    for lo in range(0, full, 256):
        d = 0
        for k in range(lo, lo + 256):
            d += a[k] != b[k]
        if d:
            return False
    for k in range(full, n):
        if a[k] != b[k]:
            return False
    return True


@njit(cache=True)
def any_nonzero(a):
    """True if an element of ``a`` is not 0 (NaN counts, as numpy's ``any``): early
    exit, no temporaries."""
    for v in a.reshape(-1):
        if v != 0.0:
            return True
    return False


@njit(cache=True)
def any_nonzero_xy(a):
    """True if a row of ``a`` (rows, >= 2) has a non-zero x or y (NaN counts):
    early exit, no temporaries (a 2D model's angular velocities)."""
    for k in range(a.shape[0]):
        if a[k, 0] != 0.0 or a[k, 1] != 0.0:
            return True
    return False


@njit(cache=True)
def kick_drift(x, p, f, m, dt, dim, x_ref):
    """p += dt/2 f; x += dt p / m. Returns (max |p|/m, for the fast-particle guard;
    NaN if a velocity is NaN) and max |x - x_ref|^2 after the drift (the half-skin
    test, -1.0 when ``x_ref`` has not the rows of ``x``: pass ``NO_REFERENCE``).

    The displacement is :func:`~ase_lsm.kernels.geometry.displacement2`, as in
    :func:`~ase_lsm.kernels.neighbors.max_displacement2`, in the same pass: the
    calculator's rebuild decision is the one it would take itself, without its own
    pass over memory."""
    hdt = 0.5 * dt
    vmax2 = 0.0
    nan = False
    nd = 3 if dim == 3 else 2
    track = x_ref.shape[0] == x.shape[0]
    dmax2 = 0.0 if track else -1.0
    # the fastest particle by |p|^2 > vmax^2 m^2: no division per component
    # (the speed is for the guard; positions keep ASE's x + dt p / m)
    for a in range(x.shape[0]):
        ma = m[a]
        p2 = 0.0
        for d in range(nd):
            p[a, d] += hdt * f[a, d]
            x[a, d] = x[a, d] + dt * p[a, d] / ma
            p2 += p[a, d] * p[a, d]
        if p2 > vmax2 * (ma * ma):
            vmax2 = p2 / (ma * ma)
        elif p2 != p2:
            nan = True          # a NaN velocity (input) must not hide as "slow"
        if track:
            d2 = displacement2(x, x_ref, a)
            if d2 > dmax2:
                dmax2 = d2
    return (np.nan if nan else np.sqrt(vmax2)), dmax2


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


#: the ``viscous`` mask of :func:`damped_kick_viscous` for no viscous damping
NO_VISCOUS = np.zeros(0, dtype=np.bool_)


@njit(cache=True)
def damped_kick(p, f, m, h, alpha, damped, fixed, dim):
    """p += h (f - alpha |f| sign(p)) on damped particles (local, non-viscous
    damping), p += h f elsewhere, p = 0 on fixed particles.

    Returns (kinetic energy removed by the damping relative to the plain kick,
    True if every force is finite).
    """
    removed, ok, _ = damped_kick_viscous(p, f, m, h, alpha, damped, fixed, dim,
                                         NO_VISCOUS, 1.0)
    return removed, ok


@njit(cache=True)
def damped_kick_viscous(p, f, m, h, alpha, damped, fixed, dim, viscous, factor):
    """:func:`damped_kick`, then ``p <- p * factor`` on the ``viscous`` particles
    (``particle_loop.viscous_damping``; an empty mask, :data:`NO_VISCOUS`: none),
    in one pass: the same operations on each particle in the same order, so bit for
    bit the two loops one after the other. Returns (removed by the kick's damping,
    every force finite, removed by the viscous factor). (The kick is written out in
    the loop: through an inline helper per particle it took 7x as long, 10.1
    against 1.4 ms for 2e5 particles, measured.)"""
    removed = 0.0
    visc = 0.0
    ok = True
    nd = 3 if dim == 3 else 2
    any_viscous = viscous.shape[0] > 0
    for a in range(p.shape[0]):
        if fixed[a]:
            for d in range(3):
                p[a, d] = 0.0
        else:
            for d in range(nd):
                fd = f[a, d]
                if not np.isfinite(fd):
                    ok = False
                if not damped[a]:
                    # plain kick: nothing removed (the sum would add exact zeros)
                    p[a, d] += h * fd
                    continue
                plain = p[a, d] + h * fd
                if p[a, d] != 0.0:
                    fd -= alpha * abs(fd) * np.sign(p[a, d])
                new = p[a, d] + h * fd
                removed += 0.5 * (plain * plain - new * new) / m[a]
                p[a, d] = new
        if any_viscous and viscous[a]:
            for d in range(3):
                before = p[a, d]
                after = before * factor
                p[a, d] = after
                visc += 0.5 * (before * before - after * after) / m[a]
    return removed, ok, visc


@njit(cache=True)
def drift(x, p, m, dt, fixed, dim, x_ref):
    """x += dt p / m on free particles. Returns (max |p|/m, NaN if one is NaN;
    max |x - x_ref|^2 over every particle, fixed ones included, -1.0 without a
    reference), as :func:`kick_drift`."""
    vmax2 = 0.0
    nan = False
    nd = 3 if dim == 3 else 2
    track = x_ref.shape[0] == x.shape[0]
    dmax2 = 0.0 if track else -1.0
    for a in range(x.shape[0]):
        if not fixed[a]:
            ma = m[a]
            p2 = 0.0
            for d in range(nd):
                x[a, d] = x[a, d] + dt * p[a, d] / ma
                p2 += p[a, d] * p[a, d]
            if p2 > vmax2 * (ma * ma):
                vmax2 = p2 / (ma * ma)
            elif p2 != p2:
                nan = True          # a NaN velocity (input) must not hide as "slow"
        if track:
            d2 = displacement2(x, x_ref, a)
            if d2 > dmax2:
                dmax2 = d2
    return (np.nan if nan else np.sqrt(vmax2)), dmax2


@njit(cache=True)
def rot_kick(w, tq, inv_inertia, h, alpha, damped, fixed, dim):
    """omega += h tq / I (spheres: no gyroscopic term); on damped particles the torque
    is reduced by local damping, tq - alpha |tq| sign(omega) per component; omega = 0
    on fixed particles. In 2D only the z component. Returns (rotational kinetic energy
    removed by the damping relative to the plain kick, True if every torque is finite).
    """
    removed = 0.0
    ok = True
    d0 = 2 if dim == 2 else 0
    for a in range(w.shape[0]):
        if fixed[a]:
            for d in range(3):
                w[a, d] = 0.0
            continue
        c = h * inv_inertia[a]
        for d in range(d0, 3):
            td = tq[a, d]
            if not np.isfinite(td):
                ok = False
            if damped[a] and w[a, d] != 0.0:
                plain = w[a, d] + c * td
                td -= alpha * abs(td) * np.sign(w[a, d])
                new = w[a, d] + c * td
                removed += 0.5 * (plain * plain - new * new) / inv_inertia[a]
                w[a, d] = new
            else:
                w[a, d] += c * td
    return removed, ok


@njit(cache=True)
def rot_kick_drift(w, tq, m, radius, c_inertia, h, q, dt, dim, q_ref, dq):
    """The plain rotational half kick and the free rotation in one call:
    omega += h tq / I (I = c_inertia m R^2, as :func:`inverse_inertia`), then
    q <- exp(omega dt) q (:func:`rotate_drift`); the same arithmetic as those two
    kernels. With a reference ``q_ref`` of q's rows (else ``NO_QUAT``), also each
    particle's rotation since it, ``dq`` = :func:`~.quaternion.relative_rotations`
    of the new q (what a rotational contact law reads). Returns True if every torque
    is finite."""
    # three loops, not one: the kick's and the rotations' loops vectorize apart
    # from the turn's branches (measured: 0.95 against 1.5 ms for 5e4 particles)
    # In 2D (omega and the orientations about z only: validated) the turns and
    # rotations of the planar kernels, the same values without the x, y terms.
    ok = True
    d0 = 2 if dim == 2 else 0
    for a in range(w.shape[0]):
        ok &= _rot_kick_one(w, tq, m, radius, c_inertia, h, d0, a)
    if dim == 2:
        turn_all_z(q, w, dt)
    else:
        turn_all(q, w, dt)
    if q_ref.shape[0] == q.shape[0]:
        if dim == 2:
            relative_rotations_z(q, q_ref, dq)
        else:
            relative_rotations(q, q_ref, dq)
    return ok


@njit(cache=True)
def rot_kick_plain(w, tq, m, radius, c_inertia, h, dim):
    """:func:`rot_kick` without damping or fixed particles (the same arithmetic):
    omega += h tq / I, with 1 / I computed in the pass (as :func:`inverse_inertia`).
    Returns True if every torque is finite."""
    ok = True
    d0 = 2 if dim == 2 else 0
    for a in range(w.shape[0]):
        ok &= _rot_kick_one(w, tq, m, radius, c_inertia, h, d0, a)
    return ok


@njit(cache=True, inline="always")
def _rot_kick_one(w, tq, m, radius, c_inertia, h, d0, a):
    """omega[a] += h tq[a] / I[a] on axes d0..2; False if a torque is not finite."""
    c = h * (1.0 / ((c_inertia * m[a]) * (radius[a] * radius[a])))
    ok = True
    for d in range(d0, 3):
        td = tq[a, d]
        if not np.isfinite(td):
            ok = False
        w[a, d] += c * td
    return ok


@njit(cache=True)
def inverse_inertia(m, radius, c, out):
    """out = 1 / (c m R^2), as ``1.0 / lattice.moment_of_inertia(atoms)`` computes it
    (the same operations), without its temporaries."""
    for a in range(m.shape[0]):
        out[a] = 1.0 / ((c * m[a]) * (radius[a] * radius[a]))
    return out


#: the square of the half angle below which :func:`half_turn` takes its series
SERIES_X2 = 2.5e-3


@njit(cache=True, inline="always")
def half_turn(w2, dt):
    """(cos(x), sin(x) / |omega|) of the half angle x = |omega| dt / 2, |omega|^2 = w2.

    For x < 0.05 (a turn of less than 0.1 rad per step) by their Taylor series to
    x^8 (the first omitted terms are below 3e-20 relative: the result is within an
    ulp or two of libm's), without the calls to sin, cos and sqrt, which took half
    of the rotational drift; larger turns call libm."""
    h = 0.5 * dt
    x2 = w2 * (h * h)
    if x2 < SERIES_X2:
        return _half_turn_series(x2, h)
    wn = np.sqrt(w2)
    return np.cos(h * wn), np.sin(h * wn) / wn


@njit(cache=True, inline="always")
def _half_turn_series(x2, h):
    """(cos(x), sin(x) / |omega|) by their Taylor series to x^8, x^2 = ``x2``,
    h = dt / 2 (:func:`half_turn` below :data:`SERIES_X2`)."""
    c = 1.0 - x2 * (0.5 - x2 * (1.0 / 24.0 - x2 * (1.0 / 720.0 - x2 / 40320.0)))
    s = h * (1.0 - x2 * (1.0 / 6.0 - x2 * (1.0 / 120.0 - x2 * (1.0 / 5040.0
                                                            - x2 / 362880.0))))
    return c, s


@njit(cache=True, inline="always")
def _left_turn(c, ux, uy, uz, qw, qx, qy, qz):
    """(c, u) q, normalised: the turned unit quaternion (w, x, y, z)."""
    nw = c * qw - ux * qx - uy * qy - uz * qz
    nx = c * qx + ux * qw + uy * qz - uz * qy
    ny = c * qy - ux * qz + uy * qw + uz * qx
    nz = c * qz + ux * qy - uy * qx + uz * qw
    inv = 1.0 / np.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    return nw * inv, nx * inv, ny * inv, nz * inv


@njit(cache=True, inline="always")
def _turn(q, a, wx, wy, wz, dt):
    """q[a] <- exp(omega dt) q[a], normalised (:func:`rotate_drift`)."""
    w2 = wx * wx + wy * wy + wz * wz
    if w2 == 0.0:
        return
    c, s = half_turn(w2, dt)
    q[a, 0], q[a, 1], q[a, 2], q[a, 3] = _left_turn(
        c, s * wx, s * wy, s * wz, q[a, 0], q[a, 1], q[a, 2], q[a, 3])


#: particles per block of :func:`turn_all`
TURN_BLOCK = 64


@njit(cache=True)
def turn_all(q, w, dt):
    """q[a] <- exp(omega[a] dt) q[a] for every row, bit for bit :func:`_turn`.

    By blocks of :data:`TURN_BLOCK` particles: a block whose turns are all small
    (the Taylor branch of :func:`half_turn`, the usual case) is copied into columns
    and turned by :func:`_turn_small`, whose loop the compiler vectorizes (the
    (N, 4) and (N, 3) rows do not; 0.64 -> 0.39 ms for 5e4 particles measured);
    a block with a larger turn, or a NaN, takes :func:`_turn` row by row."""
    h = 0.5 * dt
    n = w.shape[0]
    buf = np.empty((7, TURN_BLOCK))
    for a0 in range(0, n, TURN_BLOCK):
        m = min(TURN_BLOCK, n - a0)
        small = True
        for k in range(m):
            a = a0 + k
            wx = w[a, 0]
            wy = w[a, 1]
            wz = w[a, 2]
            buf[0, k] = wx
            buf[1, k] = wy
            buf[2, k] = wz
            buf[3, k] = q[a, 0]
            buf[4, k] = q[a, 1]
            buf[5, k] = q[a, 2]
            buf[6, k] = q[a, 3]
            small &= (wx * wx + wy * wy + wz * wz) * (h * h) < SERIES_X2
        if not small:
            for k in range(m):
                a = a0 + k
                _turn(q, a, w[a, 0], w[a, 1], w[a, 2], dt)
            continue
        _turn_small(buf, m, dt)
        for k in range(m):
            a = a0 + k
            q[a, 0] = buf[3, k]
            q[a, 1] = buf[4, k]
            q[a, 2] = buf[5, k]
            q[a, 3] = buf[6, k]


@njit(cache=True)
def turn_all_z(q, w, dt):
    """:func:`turn_all` of a planar model: omega (0, 0, w_z) and q (w, 0, 0, z). The
    operations of :func:`_turn` on the terms that are not zero (the x, y terms are
    zeros added to them), so the same values; q's x, y are written 0 (NaN after a
    NaN omega, as there)."""
    for a in range(w.shape[0]):
        wz = w[a, 2]
        w2 = wz * wz
        if w2 == 0.0:           # (as _turn: also where wz^2 underflows)
            continue
        c, s = half_turn(w2, dt)
        uz = s * wz
        qw = q[a, 0]
        qz = q[a, 3]
        nw = c * qw - uz * qz
        nz = c * qz + uz * qw
        inv = 1.0 / np.sqrt(nw * nw + nz * nz)
        q[a, 0] = nw * inv
        q[a, 1] = 0.0 * inv         # (0, or NaN as the 3D turn gives for a NaN)
        q[a, 2] = 0.0 * inv
        q[a, 3] = nz * inv


@njit(cache=True, error_model="numpy")
def _turn_small(buf, m, dt):
    """:func:`_turn` on the columns of a block whose turns all take the Taylor branch
    of :func:`half_turn` (the same operations; omega = 0 leaves q as it is, by a
    select). No branch and, with numba's numpy error model, no division check: the
    loop vectorizes. Rows of ``buf``: omega x, y, z; q w, x, y, z (overwritten)."""
    h = 0.5 * dt
    for k in range(m):
        wx = buf[0, k]
        wy = buf[1, k]
        wz = buf[2, k]
        w2 = wx * wx + wy * wy + wz * wz
        c, s = _half_turn_series(w2 * (h * h), h)
        qw = buf[3, k]
        qx = buf[4, k]
        qy = buf[5, k]
        qz = buf[6, k]
        nw, nx, ny, nz = _left_turn(c, s * wx, s * wy, s * wz, qw, qx, qy, qz)
        still = w2 == 0.0
        buf[3, k] = qw if still else nw
        buf[4, k] = qx if still else nx
        buf[5, k] = qy if still else ny
        buf[6, k] = qz if still else nz


@njit(cache=True)
def rotate_drift(q, w, dt, fixed):
    """q <- exp(omega dt) q: exact rotation by the angle |omega| dt about omega (world
    frame, left multiplication), then q <- q / |q| (removes rounding drift).
    ``fixed``: clamped particles (a mask of the rows, or a length-0 array: none)."""
    clamps = fixed.shape[0] == q.shape[0]
    for a in range(q.shape[0]):
        if clamps and fixed[a]:
            continue
        _turn(q, a, w[a, 0], w[a, 1], w[a, 2], dt)


@njit(cache=True)
def rotational_kinetic(w, inertia):
    """sum 1/2 I |omega|^2."""
    e = 0.0
    for a in range(w.shape[0]):
        e += 0.5 * inertia[a] * (w[a, 0] ** 2 + w[a, 1] ** 2 + w[a, 2] ** 2)
    return e


@njit(cache=True)
def translational_kinetic(p, m):
    """sum |p|^2 / 2 m."""
    e = 0.0
    for a in range(p.shape[0]):
        e += 0.5 * (p[a, 0] ** 2 + p[a, 1] ** 2 + p[a, 2] ** 2) / m[a]
    return e
