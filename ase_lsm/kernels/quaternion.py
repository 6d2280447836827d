"""Unit quaternions q = (w, x, y, z) = (cos a/2, sin a/2 axis): body -> world rotation.

Inline helpers shared by the rotational kernels (bond_loop, contact_loop).
``rotate(q, v)`` is R(q) v; ``rotate_t`` is R(q)^T v (world -> body).
"""
from numba import njit


@njit(cache=True, inline="always")
def rotate(q, a, vx, vy, vz):
    """R(q[a]) (vx, vy, vz): a body-frame vector of particle a in the world frame."""
    return rotate_by(q[a, 0], q[a, 1], q[a, 2], q[a, 3], vx, vy, vz)


@njit(cache=True, inline="always")
def rotate_by(w, x, y, z, vx, vy, vz):
    """R(q) (vx, vy, vz) for the unit quaternion q = (w, x, y, z)."""
    # v + 2 w (u x v) + 2 u x (u x v), u = (x, y, z)
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (vx + w * tx + (y * tz - z * ty),
            vy + w * ty + (z * tx - x * tz),
            vz + w * tz + (x * ty - y * tx))


@njit(cache=True, inline="always")
def rotate_t(q, a, vx, vy, vz):
    """R(q[a])^T (vx, vy, vz): a world vector in the body frame of particle a."""
    return rotate_by(q[a, 0], -q[a, 1], -q[a, 2], -q[a, 3], vx, vy, vz)


@njit(cache=True, inline="always")
def relative_rotation(q, q_ref, a):
    """The unit quaternion of R(q[a]) R(q_ref[a])^T, the rotation of particle a since
    q_ref (world frame), as a tuple (w, x, y, z)."""
    w1, x1, y1, z1 = q[a, 0], q[a, 1], q[a, 2], q[a, 3]
    w2, x2, y2, z2 = q_ref[a, 0], -q_ref[a, 1], -q_ref[a, 2], -q_ref[a, 3]
    w = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    x = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
    y = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
    z = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
    return w, x, y, z


@njit(cache=True)
def relative_rotations(q, q_ref, out):
    """out[a] = :func:`relative_rotation` of every row a: each particle's rotation since
    ``q_ref``, computed once per evaluation for the contact loops (which read it at
    both ends of every touching pair). Returns ``out``."""
    for a in range(q.shape[0]):
        store_relative_rotation(q, q_ref, a, out)
    return out


@njit(cache=True)
def relative_rotations_z(q, q_ref, out):
    """:func:`relative_rotations` of rotations about z (q, q_ref (w, 0, 0, z): a
    planar model): the same values (the x, y terms are zeros added to the others);
    out's x, y are written 0 (NaN for a NaN orientation, as there). Returns ``out``."""
    for a in range(q.shape[0]):
        w1, z1 = q[a, 0], q[a, 3]
        w2, z2 = q_ref[a, 0], -q_ref[a, 3]
        wo = w1 * w2 - z1 * z2
        out[a, 0] = wo
        out[a, 1] = 0.0 * wo        # (0, or NaN as there for a NaN orientation)
        out[a, 2] = 0.0 * wo
        out[a, 3] = w1 * z2 + z1 * w2
    return out


@njit(cache=True, inline="always")
def store_relative_rotation(q, q_ref, a, out):
    """out[a] = :func:`relative_rotation` of row a."""
    w, x, y, z = relative_rotation(q, q_ref, a)
    out[a, 0] = w
    out[a, 1] = x
    out[a, 2] = y
    out[a, 3] = z


@njit(cache=True, inline="always")
def turned_levers(w, x, y, z, sx, sy, sz, ex, ey, ez):
    """((Q - I) a - (Q^T - I) b) / 2 for the rotation Q of the unit quaternion
    (w, x, y, z), given s = a + b and e = a - b: ``w u x s + u x (u x e)``, u = (x, y, z)
    (from (Q - I) v = 2 w u x v + 2 u x (u x v), and u -> -u for Q^T)."""
    cx = y * ez - z * ey
    cy = z * ex - x * ez
    cz = x * ey - y * ex
    return (w * (y * sz - z * sy) + (y * cz - z * cy),
            w * (z * sx - x * sz) + (z * cx - x * cz),
            w * (x * sy - y * sx) + (x * cy - y * cx))


@njit(cache=True, inline="always")
def turned_levers_z(w, z, sx, sy, ex, ey):
    """The x, y components of :func:`turned_levers` for a rotation about z (the
    quaternion (w, 0, 0, z)) and in-plane s, e: the same operations on the terms
    that are not zero (a zero's sign aside, the same values)."""
    return (-(w * (z * sy)) - z * (z * ex),
            w * (z * sx) - z * (z * ey))
