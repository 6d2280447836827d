"""Bond loop: eq. (1) of Abe, Place & Mora (2004), F = k (r - r0) e, broken beyond r_break.

Sign convention: d = x_j - x_i, r = |d|. For an intact bond with r <= r_break the force
on i is ``+k (r - r0) d / r`` (pulled towards j when stretched) and on j the opposite;
energy ``k/2 (r - r0)^2``; virial (ASE stress numerator, tension positive)
``k (r - r0) / r * d (x) d``.

A bond with r > r_break exerts no force at this evaluation and is counted as broken,
its index written to ``broken`` while that buffer has room (the caller finds the
others from ``r_now``, see ``BondRuntime.evaluate``); the caller decides whether that
is committed (see calculator.py). A bond of length 0 is reported through ``status``
instead of producing NaN.

``n_local`` (domain decomposition, LAMMPS ``nlocal``): rows ``>= n_local`` are ghost
copies of another rank's particles. A bond with one ghost end is also evaluated on the
ghost's rank, so its energy and virial are counted with weight 1/2 here (weight 1 when
both ends are local); forces are written for both ends and the caller discards ghost
rows. Serial callers pass ``n_local = len(x)``: every weight is exactly 1.0.
"""
import numpy as np
from numba import njit

from .geometry import separation_2d, separation_hoisted
from .quaternion import rotate_by, rotate_t


def _make_bond_loop(tally, breakable=True, extra=True):
    """The 3D bond loop. ``tally`` False: forces, lengths and breaks only.
    ``extra`` False (with ``tally``): the energy only, no per-particle energy or
    virial code (a plain force-and-energy evaluation, as every step of ASE's own
    dynamics: 2D bench lattice 0.88 against 1.08 ms, the loop alone; the energy
    summed in the same order, bit for bit).

    ``tally`` is a closure constant, so numba compiles the tallies away: the
    forces-only loop (LSMVerlet's steps nobody observes) carries no energy or virial
    code, and with fewer live values it runs ~11% faster (5.2 against 5.9 ns per
    bond, 3D FCC bench scene, the same forces bit for bit). ``breakable`` False (a
    constant too): a table none of whose bonds can break (every ``r_break`` inf or
    NaN): ``r_break`` is not read, no length is written to ``r_now`` (only breaks
    use it) and nothing is reported broken; the same forces bit for bit (6% less
    time for the 3D FCC bench table with cold caches: 8 B written per bond less)."""
    @njit(cache=True)
    def loop(x, bi, bj, r0, k, r_break, intact, box, per,
             f, e_atom, want_e_atom, vir, want_vir, broken, n_local, r_now,
             want_e=True):
        """Accumulate bond forces into ``f`` (N, 3).

        Returns (energy, n_broken, bad_bond): ``broken[:n_broken]`` are the bond indices
        found beyond r_break, in table order (only the first ``len(broken)`` are
        written: with more, the caller finds them as ``intact & (r_now > r_break)``);
        ``bad_bond`` is the index of a zero-length bond or -1.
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
        n_room = broken.shape[0]
        bad = -1
        # rows as unsigned ints: numba then omits its negative-index wraparound on
        # every array access (~10% of the bond loop, measured)
        nloc = np.uint64(n_local)
        serial = n_local >= x.shape[0]     # no ghost rows: every weight is 1
        # (tally False: constants, so every tally below is compiled away)
        want_e = tally and (want_e or want_e_atom)
        want_e_atom = tally and extra and want_e_atom
        want_vir = tally and extra and want_vir
        # the force on i is carried in registers while consecutive bonds share their
        # first particle (the table is sorted by it): the same additions in the same
        # order as through memory, without a store-to-load dependency per bond
        cur = np.uint64(0)
        held = False
        fix = fiy = fiz = 0.0
        for b in range(bi.shape[0]):
            if not intact[b]:
                continue
            i = np.uint64(bi[b])
            j = np.uint64(bj[b])
            if not held or i != cur:
                if held:
                    f[cur, 0] = fix
                    f[cur, 1] = fiy
                    f[cur, 2] = fiz
                cur = i
                held = True
                fix = f[i, 0]
                fiy = f[i, 1]
                fiz = f[i, 2]
            dx, dy, dz = separation_hoisted(x, i, j, px, py, pz, lx, ly, lz)
            r = np.sqrt(dx * dx + dy * dy + dz * dz)
            if breakable:
                r_now[b] = r
                if r > r_break[b]:
                    if nb < n_room:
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
            fix += fx
            fiy += fy
            fiz += fz
            f[j, 0] -= fx
            f[j, 1] -= fy
            f[j, 2] -= fz
            w = 1.0 if (serial or (i < nloc and j < nloc)) else 0.5
            if want_e:
                e = 0.5 * k[b] * s * s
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
        if held:
            f[cur, 0] = fix
            f[cur, 1] = fiy
            f[cur, 2] = fiz
        if want_vir:
            add_virial(vir, v0, v1, v2, v3, v4, v5)
        return e_tot, nb, bad
    return loop


@njit(cache=True, inline="always")
def add_virial(vir, v0, v1, v2, v3, v4, v5):
    """vir += (v0, ..., v5): a loop's virial sums, kept in scalars, added once."""
    vir[0] += v0
    vir[1] += v1
    vir[2] += v2
    vir[3] += v3
    vir[4] += v4
    vir[5] += v5


def _make_bond_loop_2d(tally, breakable=True, extra=True):
    """The loop of :func:`bond_loop_2d`; ``tally``, ``breakable`` and ``extra`` as
    in :func:`_make_bond_loop`."""
    @njit(cache=True)
    def loop(x, bi, bj, r0, k, r_break, intact, box, per,
             f, e_atom, want_e_atom, vir, want_vir, broken, n_local, r_now,
             want_e=True):
        """:func:`bond_loop` for a planar model (every particle at the same z, z not
        periodic): z is neither read nor written (f[:, 2] untouched; the zz, yz, xz
        virial terms are 0). Bit for bit the same forces, energy, lengths and breaks as
        :func:`bond_loop` on such a model, since there dz = 0 adds exactly 0.
        """
        px, py = per[0], per[1]
        lx, ly = box[0], box[1]
        e_tot = 0.0
        v0 = v1 = v5 = 0.0
        nb = 0
        n_room = broken.shape[0]
        bad = -1
        # rows as unsigned ints: numba then omits its negative-index wraparound on
        # every array access (~10% of the bond loop, measured)
        nloc = np.uint64(n_local)
        serial = n_local >= x.shape[0]     # no ghost rows: every weight is 1
        # (tally False: constants, so every tally below is compiled away)
        want_e = tally and (want_e or want_e_atom)
        want_e_atom = tally and extra and want_e_atom
        want_vir = tally and extra and want_vir
        # the force on i is carried in registers while consecutive bonds share their
        # first particle (the table is sorted by it): the same additions in the same
        # order as through memory, without a store-to-load dependency per bond
        cur = np.uint64(0)
        held = False
        fix = fiy = 0.0
        for b in range(bi.shape[0]):
            if not intact[b]:
                continue
            i = np.uint64(bi[b])
            j = np.uint64(bj[b])
            if not held or i != cur:
                if held:
                    f[cur, 0] = fix
                    f[cur, 1] = fiy
                cur = i
                held = True
                fix = f[i, 0]
                fiy = f[i, 1]
            dx, dy, _ = separation_2d(x, i, j, px, py, lx, ly)
            r = np.sqrt(dx * dx + dy * dy)
            if breakable:
                r_now[b] = r
                if r > r_break[b]:
                    if nb < n_room:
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
            fix += fx
            fiy += fy
            f[j, 0] -= fx
            f[j, 1] -= fy
            w = 1.0 if (serial or (i < nloc and j < nloc)) else 0.5
            if want_e:
                e = 0.5 * k[b] * s * s
                e_tot += w * e
                if want_e_atom:
                    e_atom[i] += 0.5 * e
                    e_atom[j] += 0.5 * e
            if want_vir:
                fw = w * fr
                v0 += fw * dx * dx
                v1 += fw * dy * dy
                v5 += fw * dx * dy
        if held:
            f[cur, 0] = fix
            f[cur, 1] = fiy
        if want_vir:
            vir[0] += v0
            vir[1] += v1
            vir[5] += v5
        return e_tot, nb, bad
    return loop


#: every loop, by (planar, tally, breakable, extra): forces only (tally False), the
#: energy only (extra False) or every tally, for tables that can break or not
_LOOPS = {(planar, tally, breakable, extra):
          (_make_bond_loop_2d if planar else _make_bond_loop)(tally, breakable, extra)
          for planar in (False, True) for breakable in (True, False)
          for tally, extra in ((True, True), (False, True), (True, False))}
#: accumulate bond forces (energy, per-particle energy and virial when asked)
bond_loop = _LOOPS[(False, True, True, True)]
#: :data:`bond_loop` for a planar model
bond_loop_2d = _LOOPS[(True, True, True, True)]
#: forces, lengths and breaks only: the same arguments (the tally ones ignored, the
#: energy returned is 0) and bit for bit the same forces as :data:`bond_loop`
bond_forces = _LOOPS[(False, False, True, True)]
bond_forces_2d = _LOOPS[(True, False, True, True)]


def bond_kernel(planar, tally, breakable, extra=True):
    """The bond loop for a planar model or not, with tallies (energy, per-particle
    energy, virial) or not, for a table that can break or not (a table none of whose
    bonds can break: ``r_now`` and ``r_break`` are not accessed, no break is
    reported); ``extra`` False with ``tally``: the energy only (see
    :func:`_make_bond_loop`)."""
    tally = bool(tally)
    return _LOOPS[(bool(planar), tally, bool(breakable), bool(extra) or not tally)]


@njit(cache=True)
def longest_unbreakable(x, bi, bj, intact, r_break, box, per):
    """Length of the longest intact bond whose breaking length is not finite (0 if
    there is none; NaN if such a length is NaN), in one pass without temporaries."""
    px, py, pz = per[0], per[1], per[2]
    lx, ly, lz = box[0], box[1], box[2]
    longest = 0.0
    for b in range(bi.shape[0]):
        if intact[b] and not np.isfinite(r_break[b]):
            dx, dy, dz = separation_hoisted(x, bi[b], bj[b], px, py, pz, lx, ly, lz)
            r = np.sqrt(dx * dx + dy * dy + dz * dz)
            if r != r:
                return np.nan
            if r > longest:
                longest = r
    return longest


@njit(cache=True)
def bond_lengths(x, bi, bj, box, per, out):
    """Current length of every bond (intact or not) into ``out``."""
    px, py, pz = per[0], per[1], per[2]
    lx, ly, lz = box[0], box[1], box[2]
    for b in range(bi.shape[0]):
        dx, dy, dz = separation_hoisted(x, bi[b], bj[b], px, py, pz, lx, ly, lz)
        out[b] = np.sqrt(dx * dx + dy * dy + dz * dz)


@njit(cache=True)
def broken_since(intact, break_step, step):
    """Rows of the bonds broken at committed step ``step`` or later, in row order
    (one pass over the table; ``BreakEventLog`` calls it every step)."""
    n = 0
    for b in range(intact.shape[0]):
        if not intact[b] and break_step[b] >= step:
            n += 1
    out = np.empty(n, dtype=np.int64)
    n = 0
    for b in range(intact.shape[0]):
        if not intact[b] and break_step[b] >= step:
            out[n] = b
            n += 1
    return out


#: bonds per block of :func:`rot_bond_loop` (a constant: the column offsets are then
#: known to the compiler, which can prove the columns apart and vectorize)
ROT_BOND_BLOCK = 64
# rows of the block buffer (each ROT_BOND_BLOCK long): inputs d (3), q_i, q_j (4 each),
# frame (12), r0, kn; outputs force on i (3), torque taken from i, from j (3 each),
# energy, length, loads (4), break criterion
_D, _QI, _QJ, _FR, _R0, _KN = 0, 3, 7, 11, 23, 24
_F, _TI, _TJ, _E, _R, _LOAD, _CRIT = 25, 28, 31, 34, 35, 36, 40
_ROWS = 41


@njit(cache=True)
def rot_bond_loop(x, q, bi, bj, r0, kn, ks, kb, kt, inv_strength, frame, intact,
                  box, per, f, tq, e_atom, want_e_atom, vir, want_vir, broken,
                  n_local, e_now, load, r_now):
    """Rotational bonds (see ``effects/rotational_bond.py`` for the model).

    ``frame[b]`` (12,): body-frame unit vectors stored when the bond was made: the bond
    direction seen from i (``n_i``, 0:3) and from j (``n_j``, 3:6), and one common
    world direction perpendicular to the bond (``c_i`` 6:9, ``c_j`` 9:12). With the
    world images ``a_i = R_i n_i``, ``a_j = R_j n_j``, ``c_i = R_i c_i``, ...,
    ``e = d / r``, ``m = (a_i - a_j) / 2``, ``g = m - (m.e) e``, ``h = a_i + a_j``,
    ``tau = m . (c_i x c_j)``:

    E = kn/2 (r - r0)^2 + ks/2 r0^2 |g|^2 + kb/2 |h|^2 + kt/2 tau^2.

    Forces are -dE/dx, torques -sum_v v x dE/dv over each particle's body vectors v
    (exact gradients: E is invariant under a rigid rotation, so the pair's forces and
    torques conserve angular momentum exactly). Loads ``load[b] = (Fn, Fs, Mt, Mb)``
    = (kn (r - r0), ks r0 |g|, kt |tau|, kb |h|); ``inv_strength`` (4,) = 1 / strengths
    (0: unlimited); a bond whose criterion max(Fn, 0)/Fn0 + Fs/Fs0 + Mt/Mt0 + Mb/Mb0
    exceeds 1 exerts nothing and is written to ``broken``. ``e_now[b]``, ``r_now[b]``:
    its energy and length (the energy accounting of breaks).
    Returns (energy, n_broken, bad_bond).

    By blocks of :data:`ROT_BOND_BLOCK` intact bonds: their inputs are gathered into
    columns, the arithmetic runs on the columns (:func:`_rot_bond_block`, a loop the
    compiler vectorizes), and the results are written and the forces and torques
    summed in bond order: the same operations in the same order as one pass over
    the bonds, bit for bit (checked against the row-by-row loop it replaced; a test
    compares the whole table with each bond evaluated alone). A RotationalVerlet
    step of a 32,000-particle FCC block takes 0.81x the time of the row-by-row loop.
    """
    px, py, pz = per[0], per[1], per[2]
    lx, ly, lz = box[0], box[1], box[2]
    s0, s1, s2, s3 = inv_strength[0], inv_strength[1], inv_strength[2], inv_strength[3]
    e_tot = 0.0
    nb = 0
    bad = -1
    v0 = v1 = v2 = v3 = v4 = v5 = 0.0
    # rows as unsigned ints: numba then omits its negative-index wraparound on
    # every array access (~10% of the bond loop, measured)
    nloc = np.uint64(n_local)
    serial = n_local >= x.shape[0]     # no ghost rows: every weight is 1
    B = ROT_BOND_BLOCK
    # (a full block is always computed: lanes past the last bond hold finite values
    # of an earlier block, or ones, and are not read)
    buf = np.ones(_ROWS * B)
    rows = np.empty(B, dtype=np.int64)
    n = bi.shape[0]
    b = 0
    while b < n:
        m = 0          # gather the next block of intact bonds
        while b < n and m < B:
            if intact[b]:
                i = np.uint64(bi[b])
                j = np.uint64(bj[b])
                dx, dy, dz = separation_hoisted(x, i, j, px, py, pz, lx, ly, lz)
                buf[_D * B + m] = dx
                buf[(_D + 1) * B + m] = dy
                buf[(_D + 2) * B + m] = dz
                for c in range(4):
                    buf[(_QI + c) * B + m] = q[i, c]
                    buf[(_QJ + c) * B + m] = q[j, c]
                for c in range(12):
                    buf[(_FR + c) * B + m] = frame[b, c]
                buf[_R0 * B + m] = r0[b]
                buf[_KN * B + m] = kn[b]
                rows[m] = b
                m += 1
            b += 1
        _rot_bond_block(buf, ks, kb, kt, s0, s1, s2, s3)
        for t in range(m):     # results in bond order
            c = rows[t]
            r = buf[_R * B + t]
            r_now[c] = r
            if r == 0.0:
                bad = c
                continue
            for d in range(4):
                load[c, d] = buf[(_LOAD + d) * B + t]
            e = buf[_E * B + t]
            e_now[c] = e
            if buf[_CRIT * B + t] > 1.0:
                broken[nb] = c
                nb += 1
                continue
            i = np.uint64(bi[c])
            j = np.uint64(bj[c])
            for d in range(3):      # (each element once: the order is immaterial)
                fd = buf[(_F + d) * B + t]
                f[i, d] += fd
                f[j, d] -= fd
                tq[i, d] -= buf[(_TI + d) * B + t]
                tq[j, d] -= buf[(_TJ + d) * B + t]
            w = 1.0 if (serial or (i < nloc and j < nloc)) else 0.5
            e_tot += w * e
            if want_e_atom:
                e_atom[i] += 0.5 * e
                e_atom[j] += 0.5 * e
            if want_vir:
                dx = buf[_D * B + t]
                dy = buf[(_D + 1) * B + t]
                dz = buf[(_D + 2) * B + t]
                fx = buf[_F * B + t]
                fy = buf[(_F + 1) * B + t]
                fz = buf[(_F + 2) * B + t]
                v0 += w * dx * fx
                v1 += w * dy * fy
                v2 += w * dz * fz
                v3 += w * dy * fz
                v4 += w * dx * fz
                v5 += w * dx * fy
    if want_vir:
        add_virial(vir, v0, v1, v2, v3, v4, v5)
    return e_tot, nb, bad


@njit(cache=True, error_model="numpy")
def _rot_bond_block(buf, ks, kb, kt, s0, s1, s2, s3):
    """The arithmetic of :func:`rot_bond_loop` on one block's columns (rows ``_D`` to
    ``_KN`` in, ``_F`` to ``_CRIT`` out). Without branches (|tau| by a select equal
    to abs, signed zeros included) and, with numba's numpy error model, without
    division checks: the loop vectorizes (a zero length gives non-finite lanes,
    which the caller reports as a bad bond and does not read)."""
    B = ROT_BOND_BLOCK
    for t in range(B):
        dx = buf[_D * B + t]
        dy = buf[(_D + 1) * B + t]
        dz = buf[(_D + 2) * B + t]
        r = np.sqrt(dx * dx + dy * dy + dz * dz)
        ex = dx / r
        ey = dy / r
        ez = dz / r
        wi = buf[_QI * B + t]
        xi = buf[(_QI + 1) * B + t]
        yi = buf[(_QI + 2) * B + t]
        zi = buf[(_QI + 3) * B + t]
        wj = buf[_QJ * B + t]
        xj = buf[(_QJ + 1) * B + t]
        yj = buf[(_QJ + 2) * B + t]
        zj = buf[(_QJ + 3) * B + t]
        aix, aiy, aiz = rotate_by(wi, xi, yi, zi, buf[_FR * B + t],
                                  buf[(_FR + 1) * B + t], buf[(_FR + 2) * B + t])
        ajx, ajy, ajz = rotate_by(wj, xj, yj, zj, buf[(_FR + 3) * B + t],
                                  buf[(_FR + 4) * B + t], buf[(_FR + 5) * B + t])
        cix, ciy, ciz = rotate_by(wi, xi, yi, zi, buf[(_FR + 6) * B + t],
                                  buf[(_FR + 7) * B + t], buf[(_FR + 8) * B + t])
        cjx, cjy, cjz = rotate_by(wj, xj, yj, zj, buf[(_FR + 9) * B + t],
                                  buf[(_FR + 10) * B + t], buf[(_FR + 11) * B + t])
        mx = 0.5 * (aix - ajx)
        my = 0.5 * (aiy - ajy)
        mz = 0.5 * (aiz - ajz)
        me = mx * ex + my * ey + mz * ez
        gx = mx - me * ex
        gy = my - me * ey
        gz = mz - me * ez
        hx = aix + ajx
        hy = aiy + ajy
        hz = aiz + ajz
        wx = ciy * cjz - ciz * cjy
        wy = ciz * cjx - cix * cjz
        wz = cix * cjy - ciy * cjx
        tau = mx * wx + my * wy + mz * wz
        r0 = buf[_R0 * B + t]
        kn = buf[_KN * B + t]
        s = r - r0
        g2 = gx * gx + gy * gy + gz * gz
        h2 = hx * hx + hy * hy + hz * hz
        ksr2 = ks * r0 * r0
        fn = kn * s
        fs = ks * r0 * np.sqrt(g2)
        mt = kt * (tau if tau > 0.0 else 0.0 - tau)
        mb = kb * np.sqrt(h2)
        buf[_LOAD * B + t] = fn
        buf[(_LOAD + 1) * B + t] = fs
        buf[(_LOAD + 2) * B + t] = mt
        buf[(_LOAD + 3) * B + t] = mb
        buf[_E * B + t] = (0.5 * kn * s * s + 0.5 * ksr2 * g2 + 0.5 * kb * h2
                           + 0.5 * kt * tau * tau)
        buf[_R * B + t] = r
        buf[_CRIT * B + t] = ((fn if fn > 0.0 else 0.0) * s0 + fs * s1 + mt * s2
                              + mb * s3)
        # dE/dm, dE/de, dE/dh
        kt_tau = kt * tau
        dmx = ksr2 * gx + kt_tau * wx
        dmy = ksr2 * gy + kt_tau * wy
        dmz = ksr2 * gz + kt_tau * wz
        dex = -ksr2 * me * mx
        dey = -ksr2 * me * my
        dez = -ksr2 * me * mz
        dhx = kb * hx
        dhy = kb * hy
        dhz = kb * hz
        # force on i = dE/dd = kn s e + (I - e e) dE/de / r
        dee = dex * ex + dey * ey + dez * ez
        buf[_F * B + t] = fn * ex + (dex - dee * ex) / r
        buf[(_F + 1) * B + t] = fn * ey + (dey - dee * ey) / r
        buf[(_F + 2) * B + t] = fn * ez + (dez - dee * ez) / r
        # dE/da_i = dE/dm / 2 + dE/dh, dE/da_j = -dE/dm / 2 + dE/dh
        pix = 0.5 * dmx + dhx
        piy = 0.5 * dmy + dhy
        piz = 0.5 * dmz + dhz
        pjx = -0.5 * dmx + dhx
        pjy = -0.5 * dmy + dhy
        pjz = -0.5 * dmz + dhz
        # dE/dc_i = kt tau (c_j x m), dE/dc_j = kt tau (m x c_i)
        uix = kt_tau * (cjy * mz - cjz * my)
        uiy = kt_tau * (cjz * mx - cjx * mz)
        uiz = kt_tau * (cjx * my - cjy * mx)
        ujx = kt_tau * (my * ciz - mz * ciy)
        ujy = kt_tau * (mz * cix - mx * ciz)
        ujz = kt_tau * (mx * ciy - my * cix)
        buf[_TI * B + t] = (aiy * piz - aiz * piy) + (ciy * uiz - ciz * uiy)
        buf[(_TI + 1) * B + t] = (aiz * pix - aix * piz) + (ciz * uix - cix * uiz)
        buf[(_TI + 2) * B + t] = (aix * piy - aiy * pix) + (cix * uiy - ciy * uix)
        buf[_TJ * B + t] = (ajy * pjz - ajz * pjy) + (cjy * ujz - cjz * ujy)
        buf[(_TJ + 1) * B + t] = (ajz * pjx - ajx * pjz) + (cjz * ujx - cjx * ujz)
        buf[(_TJ + 2) * B + t] = (ajx * pjy - ajy * pjx) + (cjx * ujy - cjy * ujx)


@njit(cache=True)
def rot_bond_frames(x, q, bi, bj, box, per, planar, frame):
    """Body-frame reference vectors of each bond at its creation (see rot_bond_loop).

    The common perpendicular direction is z in 2D (``planar``: twist then vanishes
    identically), otherwise e x (the axis least aligned with e), normalised.
    """
    px, py, pz = per[0], per[1], per[2]
    lx, ly, lz = box[0], box[1], box[2]
    for b in range(bi.shape[0]):
        i = np.uint64(bi[b])
        j = np.uint64(bj[b])
        dx, dy, dz = separation_hoisted(x, i, j, px, py, pz, lx, ly, lz)
        r = np.sqrt(dx * dx + dy * dy + dz * dz)
        ex = dx / r
        ey = dy / r
        ez = dz / r
        if planar:
            cx, cy, cz = 0.0, 0.0, 1.0
        else:
            ax, ay, az = abs(ex), abs(ey), abs(ez)
            if ax <= ay and ax <= az:
                cx, cy, cz = 0.0, ez, -ey
            elif ay <= az:
                cx, cy, cz = -ez, 0.0, ex
            else:
                cx, cy, cz = ey, -ex, 0.0
            cn = np.sqrt(cx * cx + cy * cy + cz * cz)
            cx /= cn
            cy /= cn
            cz /= cn
        v = rotate_t(q, i, ex, ey, ez)
        frame[b, 0], frame[b, 1], frame[b, 2] = v[0], v[1], v[2]
        v = rotate_t(q, j, -ex, -ey, -ez)
        frame[b, 3], frame[b, 4], frame[b, 5] = v[0], v[1], v[2]
        v = rotate_t(q, i, cx, cy, cz)
        frame[b, 6], frame[b, 7], frame[b, 8] = v[0], v[1], v[2]
        v = rotate_t(q, j, cx, cy, cz)
        frame[b, 9], frame[b, 10], frame[b, 11] = v[0], v[1], v[2]


@njit(cache=True)
def intact_reach(intact, r_break):
    """(largest finite ``r_break`` of an intact bond, 0.0 if none; True if an intact
    bond has no finite ``r_break``): the bond reach of a rebuild in one pass."""
    reach = 0.0
    unbreakable = False
    for b in range(intact.shape[0]):
        if intact[b]:
            rb = r_break[b]
            if np.isfinite(rb):
                if rb > reach:
                    reach = rb
            else:
                unbreakable = True
    return reach, unbreakable
