"""Contact loops that take the force law as an argument (numba specialises one loop
per law: the HOOMD "template evaluator", sarracen's ``weight_function``).

Built-in frictional laws (:func:`frictional_loop`) are chosen by an id (LINEAR,
HERTZ_MINDLIN): numba caches that loop across processes. A *normal law* passed as a
function (user laws, :func:`pair_law_loop`) is an ``@njit`` function ``law(r, ri, rj, p) -> (fn, e, kt)`` of the
centre distance ``r`` of two touching particles (``r < ri + rj``), their radii and a
float64 parameter array ``p``: the repulsive normal force ``fn`` [force], the normal
elastic energy ``e`` [energy] and the tangential stiffness ``kt`` [force / length] the
shear spring has at this overlap (ignored by :func:`pair_law_loop`). Examples:
Hertz-Mindlin (``effects/hertz_mindlin.py``), and user laws (docs/extending.md).

:func:`pair_law_loop` runs a law without history; :func:`frictional_loop` adds
the incremental shear spring with the Coulomb cap of ``contact_loop.py`` (static
``mu_s``, dynamic ``mu_d``, history per pair row, staged into ``new_*``, optional
particle rotation at the contact point), with the spring stiffness ``kt`` of the
current overlap. Conventions (``n_local`` weights, ``pb``/``intact`` exclusion of
bonded pairs, ``law`` row masks, virial) are those of the other pair loops.
"""
import numpy as np
from numba import njit

from .geometry import separation_2d, separation_hoisted
from .quaternion import turned_levers, turned_levers_z


@njit(cache=True)
def pair_law_loop(normal, p, x, radius, pi, pj, pb, sel, npairs, intact, box, per,
                  f, e_atom, want_e_atom, vir, want_vir, n_local):
    """Forces of a history-free contact law. Returns (energy, bad_pair)."""
    e_tot = 0.0
    bad = -1
    px, py, pz = per[0], per[1], per[2]
    lx, ly, lz = box[0], box[1], box[2]
    # rows as unsigned ints: numba then omits its negative-index wraparound on
    # every array access (~10% of the bond loop, measured)
    nloc = np.uint64(n_local)
    serial = n_local >= x.shape[0]     # no ghost rows: every weight is 1
    bonded = intact.shape[0] > 0       # no bond table: pb is all -1, not read
    for k in range(npairs):
        if bonded:
            b = pb[k]
            if b >= 0 and intact[b]:
                continue
        if not sel[k]:
            continue
        i = np.uint64(pi[k])
        j = np.uint64(pj[k])
        dx, dy, dz = separation_hoisted(x, i, j, px, py, pz, lx, ly, lz)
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
        w = 1.0 if (serial or (i < nloc and j < nloc)) else 0.5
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


#: built-in normal laws of the frictional loop (a law id, not a function argument:
#: numba caches this loop across processes only without first-class functions)
LINEAR = 0
HERTZ_MINDLIN = 1


@njit(cache=True, inline="always")
def linear_law(r, ri, rj, p):
    """Linear normal spring and constant shear stiffness: p = (k_n, k_s)."""
    rs = ri + rj
    return p[0] * (rs - r), 0.5 * p[0] * (rs - r) ** 2, p[1]


@njit(cache=True, inline="always")
def hertz_mindlin_law(r, ri, rj, p):
    """(F_n, E_n, k_t) of two touching spheres at distance r; p = (E*, G*):
    F_n = 4/3 E* sqrt(R*) d^(3/2), E_n = 8/15 E* sqrt(R*) d^(5/2),
    k_t = 8 G* sqrt(R* d) (effects/hertz_mindlin.py)."""
    d = ri + rj - r
    a = np.sqrt(ri * rj / (ri + rj) * d)        # sqrt(R* d), the contact radius
    fn = 4.0 / 3.0 * p[0] * a * d
    e = 8.0 / 15.0 * p[0] * a * d * d
    return fn, e, 8.0 * p[1] * a


@njit(cache=True, inline="always")
def builtin_law(law, r, ri, rj, p):
    if law == HERTZ_MINDLIN:
        return hertz_mindlin_law(r, ri, rj, p)
    return linear_law(r, ri, rj, p)


# the planar loop's z (``planar``: a closure constant of the loop, so each branch
# is folded away): not read, 0.0; ``_norm2`` / ``_dot`` add the z term in 3D only.
# On a planar model (z differences exactly 0, rotations about z: quaternions
# (w, 0, 0, z)) every dropped term is a zero added to the others, so the values
# are the 3D loop's (a zero's sign aside: x + 0.0 is +0.0 where x is -0.0). Module
# functions, not closures of the loop: a closure's dispatchers would give its
# numba cache key a new hash in every process.
@njit(cache=True, inline="always")
def _z(planar, a, k):
    return 0.0 if planar else a[k, 2]


@njit(cache=True, inline="always")
def _norm2(planar, ax, ay, az):
    if planar:
        return ax * ax + ay * ay
    return ax * ax + ay * ay + az * az


@njit(cache=True, inline="always")
def _dot(planar, ax, ay, az, bx, by, bz):
    if planar:
        return ax * bx + ay * by
    return ax * bx + ay * by + az * bz


@njit(cache=True, inline="always")
def _separation(planar, x, i, j, px, py, pz, lx, ly, lz):
    if planar:
        return separation_2d(x, i, j, px, py, lx, ly)
    return separation_hoisted(x, i, j, px, py, pz, lx, ly, lz)


def _make_frictional_loop(tally, planar=False):
    """:func:`frictional_loop`; ``tally`` False: without the energy and virial
    tallies (a closure constant: compiled away, as ``bond_loop._make_bond_loop``).
    ``planar``: the loop of a 2D model (every particle at one z, z not periodic,
    rotations about z only): z is not read (the history's z columns are written 0);
    the same values as the 3D loop on such a model (see :data:`frictional_loop_2d`)."""
    @njit(cache=True)
    def loop(law, p, mu_s, mu_d, x, dq, radius, pi, pj, pb, sel,
             npairs, intact, box, per, slot, new_slot, count, ft, d0, slip, new_ft,
             new_d0, new_slip, f, tq, e_atom, want_e_atom, vir, want_vir, n_local,
             rotational, todo, want_e=True, committed=False):
        """A contact law with a Coulomb-capped incremental shear spring.

        The history algorithm, the objectivity of the turned spring and the slip work
        are described in ``contact_loop.py``; ``fn`` and the spring stiffness ``kt`` come
        from the built-in law ``law`` (LINEAR: Friction, HERTZ_MINDLIN) at the current
        overlap. A lost contact dissipates its spring's energy at the committed step,
        ``|ft|^2 / 2 kt(d0)``. ``rotational`` adds the contact-point rotation to the
        tangential displacement, and the torques ``l x Ft``; ``dq`` (rows, 4): each
        particle's rotation since the committed step
        (``quaternion.relative_rotations``; unused if not ``rotational``). ``todo``:
        integer scratch of at least ``min(npairs, len(new_ft))`` rows (the caller
        keeps it between steps; int32 suffices below 2^31 rows): the rows with work
        are listed there, and when they are more than the staged columns hold the
        loop returns -2 before reading them, so the list needs no more room than
        the columns have (in a bonded rock: the few touching contacts, not every
        pair row). ``committed``: the positions and
        orientations are those of the evaluation whose proposals were committed last
        (a moved wall or a restart evaluates them again): a contact touching then
        has its committed shear force and slip state as they are, untouched by the
        turning of the spring into the tangent plane and by the Coulomb cap (which,
        applied again, move it at round-off), and dissipates nothing. Such an
        evaluation gives the forces of the committed one bit for bit.

        History in slots (``state/contacts.py``): row k's committed contact is slot
        ``slot[k]`` of ``ft, d0, slip``, 0 if the row was not touching (slot 0 is
        never read as history). The loop stages every touching row's proposal into
        the next slot of ``new_ft, new_d0, new_slip`` (1, 2, ... in row order:
        ``new_slot[k]``, 0 for a row not touching now), so the staged columns, which
        a commit makes the committed ones, hold the contacts densely and in row order.
        ``count[0]``: the slots staged + 1. If the staged columns are shorter than
        the rows that may touch + 1, the loop returns ``bad_pair = -2`` before it
        writes anything it would not write the same again, with that number in
        ``count[1]``: the caller grows them (``ContactTable.grow``) and calls again.
        Returns (elastic energy, energy dissipated, bad_pair).
        """
        e_tot = 0.0
        e_diss = 0.0
        bad = -1
        px, py, pz = per[0], per[1], per[2]
        lx, ly, lz = box[0], box[1], box[2]
        # Pass 1, without data-dependent branches: withdraw every row's staged
        # proposal (``new_slot`` 0: what an earlier evaluation staged is superseded;
        # pass 2 stages the rows that touch now) and list the rows with work
        # (touching, or touching at the committed step). About half the rows
        # of a skin list do not touch; deciding that with a branch per row costs a
        # misprediction each time (measured: the branch-free test takes half the time).
        nw = 0
        # rows as unsigned ints: numba then omits its negative-index wraparound on
        # every array access (~10% of the bond loop, measured)
        nloc = np.uint64(n_local)
        serial = n_local >= x.shape[0]     # no ghost rows: every weight is 1
        # (tally False: constants, so the energy and virial tallies are compiled away;
        # the dissipation is always summed: the energy budget books it every step)
        want_e = tally and (want_e or want_e_atom)
        want_e_atom = tally and want_e_atom
        want_vir = tally and want_vir
        bonded = intact.shape[0] > 0    # no bond table: pb is all -1, not read
        n_todo = todo.shape[0]
        for k in range(npairs):
            new_slot[k] = 0
            # a row joined by an intact bond, or of another law, has no contact: a
            # branch, but a predictable one (in a bonded sample nearly every row is
            # bonded, in a granular one none), and it spares those rows the
            # positions' gathers (written out in each loop: as an inline helper
            # taking the arrays it made the contact loop 2.5-3x slower, measured)
            if bonded:
                b = pb[k]
                if b >= 0 and intact[b]:
                    continue
            if not sel[k]:
                continue
            i = np.uint64(pi[k])
            j = np.uint64(pj[k])
            dx, dy, dz = _separation(planar, x, i, j, px, py, pz, lx, ly, lz)
            rs = radius[i] + radius[j]
            # not (r2 >= rs^2), so that a NaN separation reaches pass 2 and its forces
            near = not (_norm2(planar, dx, dy, dz) >= rs * rs)
            if nw < n_todo:     # (a predictable branch: the list's room, see -2)
                todo[nw] = k
            nw += near | (slot[k] != 0)
        if nw + 1 > new_ft.shape[0] or nw > n_todo:
            count[1] = nw + 1       # (pass 1 wrote only what it writes again)
            return 0.0, 0.0, -2
        # Pass 2: the contact law on those rows, in row order (the same operations in
        # the same order as one loop over every row)
        c = np.uint64(1)            # the next staged slot
        for t in range(nw):
            k = todo[t]
            hs = np.uint64(slot[k])
            active = hs != 0
            i = np.uint64(pi[k])
            j = np.uint64(pj[k])
            w = 1.0 if (serial or (i < nloc and j < nloc)) else 0.5
            dx, dy, dz = _separation(planar, x, i, j, px, py, pz, lx, ly, lz)
            r2 = _norm2(planar, dx, dy, dz)
            rs = radius[i] + radius[j]
            if r2 >= rs * rs:
                if active:
                    # contact lost: the spring's energy at the committed step is lost
                    r_c = np.sqrt(_norm2(planar, d0[hs, 0], d0[hs, 1],
                                         _z(planar, d0, hs)))
                    if r_c < rs:
                        _, _, kt_c = builtin_law(law, r_c, radius[i], radius[j], p)
                        if kt_c > 0.0:
                            e_diss += w * 0.5 * _norm2(
                                planar, ft[hs, 0], ft[hs, 1], _z(planar, ft, hs)) / kt_c
                continue
            if r2 == 0.0:
                bad = k
                continue
            r = np.sqrt(r2)
            inv_r = 1.0 / r         # (one division, not three: off the critical path)
            nx = dx * inv_r
            ny = dy * inv_r
            nz = 0.0 if planar else dz * inv_r
            ri = radius[i]
            rj = radius[j]
            fn, e_n, kt = builtin_law(law, r, ri, rj, p)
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
            kept = committed and active
            if kept:
                tx = ft[hs, 0]
                ty = ft[hs, 1]
                tz = _z(planar, ft, hs)
            elif active:
                ox = ft[hs, 0]
                oy = ft[hs, 1]
                oz = _z(planar, ft, hs)
                # (squared magnitudes and one square root of their ratio: a shorter
                # chain of dependent square roots and divisions per contact)
                mag0_sq = _norm2(planar, ox, oy, oz)
                on = _dot(planar, ox, oy, oz, nx, ny, nz)
                ox -= on * nx
                oy -= on * ny
                if not planar:
                    oz -= on * nz
                mag1_sq = _norm2(planar, ox, oy, oz)
                if mag1_sq > 0.0:
                    s = np.sqrt(mag0_sq / mag1_sq)
                    tx = ox * s
                    ty = oy * s
                    if not planar:
                        tz = oz * s
                ox_r = tx
                oy_r = ty
                oz_r = tz
                ux = dx - d0[hs, 0]
                uy = dy - d0[hs, 1]
                uz = 0.0 if planar else dz - d0[hs, 2]
                if rotational:
                    # rotation of the material points at the contact since the committed
                    # step, about the mean lever: ((Q - I) l0 - (Q^T - I) l) / 2 per
                    # particle (exact for a rigid rotation of the pair; to first order
                    # phi x (l0 + l)/2, matching velocity Verlet's trapezoidal kicks)
                    # with l0 = c d0, l = c d (c = R_i / (R_i + R_j) for i,
                    # -R_j / (R_i + R_j) for j): c x turned_levers(d0 + d, d0 - d)
                    sx = d0[hs, 0] + dx
                    sy = d0[hs, 1] + dy
                    ex = -ux
                    ey = -uy
                    if planar:
                        ax_, ay_ = turned_levers_z(dq[i, 0], dq[i, 3], sx, sy, ex, ey)
                        bx_, by_ = turned_levers_z(dq[j, 0], dq[j, 3], sx, sy, ex, ey)
                        az_ = bz_ = 0.0
                    else:
                        sz = d0[hs, 2] + dz
                        ez = -uz
                        ax_, ay_, az_ = turned_levers(dq[i, 0], dq[i, 1], dq[i, 2],
                                                      dq[i, 3], sx, sy, sz, ex, ey, ez)
                        bx_, by_, bz_ = turned_levers(dq[j, 0], dq[j, 1], dq[j, 2],
                                                      dq[j, 3], sx, sy, sz, ex, ey, ez)
                    ci = ri / rs
                    cj = rj / rs
                    # u += s_j - s_i
                    ux -= cj * bx_ + ci * ax_
                    uy -= cj * by_ + ci * ay_
                    if not planar:
                        uz -= cj * bz_ + ci * az_
                un = _dot(planar, ux, uy, uz, nx, ny, nz)
                uxt = ux - un * nx
                uyt = uy - un * ny
                tx += kt * uxt
                ty += kt * uyt
                if not planar:
                    uzt = uz - un * nz
                    tz += kt * uzt
            # the Coulomb test on squares (fn >= 0 while touching): the magnitude's
            # square root only for a slipping contact
            mag_sq = _norm2(planar, tx, ty, tz)
            limit = (mu_d if active and slip[hs] else mu_s) * fn
            slipping = kept and slip[hs]
            if not kept and mag_sq > limit * limit and mag_sq > 0.0:
                slipping = True
                scale = mu_d * fn / np.sqrt(mag_sq)
                # the slip dissipates the trapezoidal work of the contact force over u_t
                # minus the change of spring energy: what velocity Verlet's kicks
                # transfer, so the energy budget closes to second order in dt
                tx_s = tx * scale
                ty_s = ty * scale
                tz_s = 0.0 if planar else tz * scale
                work = 0.5 * _dot(planar, ox_r + tx_s, oy_r + ty_s, oz_r + tz_s,
                                  uxt, uyt, uzt)
                e_diss += w * (work - 0.5 * ((mu_d * fn) ** 2 - mag0_sq) / kt)
                tx = tx_s
                ty = ty_s
                tz = tz_s
            new_slot[k] = c
            new_slip[c] = slipping
            new_ft[c, 0] = tx
            new_ft[c, 1] = ty
            new_ft[c, 2] = tz
            new_d0[c, 0] = dx
            new_d0[c, 1] = dy
            new_d0[c, 2] = dz
            c += np.uint64(1)
            fx = -fn * nx + tx
            fy = -fn * ny + ty
            fz = -fn * nz + tz
            f[i, 0] += fx
            f[i, 1] += fy
            if not planar:
                f[i, 2] += fz
            f[j, 0] -= fx
            f[j, 1] -= fy
            if not planar:
                f[j, 2] -= fz
            if rotational:
                si = ri / rs
                sj = rj / rs
                if planar:
                    tzd = dx * ty - dy * tx
                    tq[i, 2] += si * tzd
                    tq[j, 2] += sj * tzd
                else:
                    txd = dy * tz - dz * ty
                    tyd = dz * tx - dx * tz
                    tzd = dx * ty - dy * tx
                    tq[i, 0] += si * txd
                    tq[i, 1] += si * tyd
                    tq[i, 2] += si * tzd
                    tq[j, 0] += sj * txd
                    tq[j, 1] += sj * tyd
                    tq[j, 2] += sj * tzd
            if want_e:
                e = e_n
                if kt > 0.0:
                    e += 0.5 * _norm2(planar, tx, ty, tz) / kt
                e_tot += w * e
                if want_e_atom:
                    e_atom[i] += 0.5 * e
                    e_atom[j] += 0.5 * e
            if want_vir:
                vir[0] += w * dx * fx
                vir[1] += w * dy * fy
                if not planar:
                    vir[2] += w * dz * fz
                    vir[3] += w * dy * fz
                    vir[4] += w * dx * fz
                vir[5] += w * dx * fy
        count[0] = c
        return e_tot, e_diss, bad

    return loop


#: a contact law with a Coulomb-capped incremental shear spring
frictional_loop = _make_frictional_loop(True)
#: :data:`frictional_loop` without energy or virial tallies (the same arguments;
#: the elastic energy returned is 0, the forces, torques, proposals and the
#: dissipation are bit for bit those of :data:`frictional_loop`)
frictional_forces = _make_frictional_loop(False)
#: :data:`frictional_loop` for a planar model (2D: every particle at one z, z not
#: periodic, quaternions (w, 0, 0, z)): z is not read (the force z column and the
#: torques' x, y are left as they are, the history's z columns are written 0, the
#: zz, yz, xz virial terms are not added); for finite forces every other output
#: has the 3D loop's value on such a model (tests/kernels/test_planar_contacts.py),
#: where a zero's sign may differ
frictional_loop_2d = _make_frictional_loop(True, planar=True)
#: :data:`frictional_forces` for a planar model
frictional_forces_2d = _make_frictional_loop(False, planar=True)


def frictional_kernel(want_e, want_e_atom, want_vir, planar=False):
    """The frictional loop for these flags: without tallies when nothing is
    tallied; the planar one for a 2D model (``planar``)."""
    tally = want_e or want_e_atom or want_vir
    if planar:
        return frictional_loop_2d if tally else frictional_forces_2d
    return frictional_loop if tally else frictional_forces


@njit(cache=True)
def law_stiffness(normal, p, x, radius, pi, pj, npairs, box, per, d_ref, kn, kt):
    """Tangent normal stiffness dF_n/dd and the law's shear stiffness per pair row, at
    the larger of the current overlap and ``d_ref`` R* (never zero for a law that
    stiffens with overlap), by a central difference of ``normal``."""
    px, py, pz = per[0], per[1], per[2]
    lx, ly, lz = box[0], box[1], box[2]
    for k in range(npairs):
        i = np.uint64(pi[k])
        j = np.uint64(pj[k])
        dx, dy, dz = separation_hoisted(x, i, j, px, py, pz, lx, ly, lz)
        ri = radius[i]
        rj = radius[j]
        rs = ri + rj
        d = max(rs - np.sqrt(dx * dx + dy * dy + dz * dz), d_ref * ri * rj / rs)
        h = 1e-6 * d
        fp, _, _ = normal(rs - d - h, ri, rj, p)
        fm, _, _ = normal(rs - d + h, ri, rj, p)
        _, _, t = normal(rs - d, ri, rj, p)
        kn[k] = max((fp - fm) / (2.0 * h), 0.0)
        kt[k] = t


@njit(cache=True)
def law_energy(normal, p, r, ri, rj, out):
    """Normal energy of the law at distances r (0 where the spheres do not touch)."""
    for k in range(r.shape[0]):
        if r[k] < ri[k] + rj[k]:
            _, e, _ = normal(r[k], ri[k], rj[k], p)
            out[k] = e
        else:
            out[k] = 0.0
