"""Frictional contact loop: Place & Mora (1999) friction, eq. (3) of Abe, Place & Mora.

For an unbonded touching pair (gap g = r - R_i - R_j < 0), with n = d / r the unit
normal from i to j:

* normal force on i: ``-k_n (-g) n`` (repulsive), energy ``k_n g^2 / 2``;
* shear spring: ``Ft`` accumulates ``k_s`` times the tangential part of the relative
  displacement of j with respect to i since the last committed step,
  ``delta = d - d_committed`` (positions only: the force needs neither velocities nor
  dt, so ASE's position cache and finite differences stay valid). The committed
  ``Ft`` is first turned into the current tangent plane (its normal component removed,
  its magnitude kept) so a rigidly rotating pair keeps a tangential spring (objectivity,
  lsm-physics.md 5.19);
* Coulomb limit: static ``|Ft| <= mu_s F_n`` while the contact sticks, and once it
  slips the dynamic coefficient applies: ``Ft <- mu_d F_n Ft / |Ft|`` (sliding force
  ``mu_d F_n`` along the relative tangential motion, eq. 3), until the spring force
  falls back below ``mu_d F_n``;
* a slip dissipates the trapezoidal work of the contact force over the tangential
  displacement minus the change of spring energy (the energy velocity Verlet's kicks
  actually transfer), so E_kin + E_elastic + E_dissipated closes to O(dt^2);
* forces: ``+Ft`` on i, ``-Ft`` on j, energy ``|Ft|^2 / 2 k_s``.

History per pair row (committed, read only): ``ft`` (3,), ``d0`` (3,), ``slip``,
``active``. The kernel writes the proposals of this evaluation into the ``new_*``
arrays; the calculator commits them once per step.
"""
import numpy as np
from numba import njit

from .geometry import separation
from .quaternion import turned_minus_identity


@njit(cache=True)
def _friction(x, q, q_ref, radius, pi, pj, pb, law, npairs, intact, kn, ks, mu_s, mu_d,
              box, per, ft, d0, slip, active, new_ft, new_d0, new_slip, new_active, f,
              tq, e_atom, want_e_atom, vir, want_vir, n_local, rotational):
    """The one friction loop; ``rotational`` adds the contact-point rotation to the
    tangential displacement and the torques (see the two wrappers below)."""
    e_tot = 0.0
    e_diss = 0.0
    bad = -1
    for p in range(npairs):
        new_active[p] = False
        new_slip[p] = False
        new_ft[p, 0] = 0.0
        new_ft[p, 1] = 0.0
        new_ft[p, 2] = 0.0
        b = pb[p]
        if b >= 0 and intact[b]:
            continue
        if not law[p]:
            continue
        i = pi[p]
        j = pj[p]
        w = 1.0 if (i < n_local and j < n_local) else 0.5
        dx, dy, dz = separation(x, i, j, box, per)
        r2 = dx * dx + dy * dy + dz * dz
        rs = radius[i] + radius[j]
        if r2 >= rs * rs:
            if active[p]:
                # contact lost: the spring's remaining energy is dissipated
                e_diss += w * 0.5 * (ft[p, 0] ** 2 + ft[p, 1] ** 2 + ft[p, 2] ** 2) / ks
            continue
        if r2 == 0.0:
            bad = p
            continue
        r = np.sqrt(r2)
        nx = dx / r
        ny = dy / r
        nz = dz / r
        fn = kn * (rs - r)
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
        if active[p]:
            # committed spring turned into the current tangent plane, magnitude kept
            ox = ft[p, 0]
            oy = ft[p, 1]
            oz = ft[p, 2]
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
            # tangential relative displacement since the committed step
            ux = dx - d0[p, 0]
            uy = dy - d0[p, 1]
            uz = dz - d0[p, 2]
            if rotational:
                # rotation of the material points at the contact since the committed
                # step, about the mean lever: ((Q - I) l0 - (Q^T - I) l) / 2 per
                # particle, levers l_i = R_i/rs d, l_j = -R_j/rs d (now) and l0 (from
                # d0). Exact for a rigid rotation of the pair (l = Q l0: both contact
                # points move alike, u = 0), and to first order phi x (l0 + l)/2, so
                # the work of the torques matches velocity Verlet's trapezoidal kicks
                ci = radius[i] / rs
                cj = radius[j] / rs
                ax_, ay_, az_ = turned_minus_identity(q, q_ref, i, ci * d0[p, 0],
                                                      ci * d0[p, 1], ci * d0[p, 2], False)
                bx_, by_, bz_ = turned_minus_identity(q, q_ref, i, ci * dx, ci * dy,
                                                      ci * dz, True)
                rix = 0.5 * (ax_ - bx_)
                riy = 0.5 * (ay_ - by_)
                riz = 0.5 * (az_ - bz_)
                ax_, ay_, az_ = turned_minus_identity(q, q_ref, j, -cj * d0[p, 0],
                                                      -cj * d0[p, 1], -cj * d0[p, 2],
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
            tx += ks * uxt
            ty += ks * uyt
            tz += ks * uzt
        mag = np.sqrt(tx * tx + ty * ty + tz * tz)
        limit = (mu_d if slip[p] else mu_s) * fn
        slipping = False
        if mag > limit and mag > 0.0:
            slipping = True
            scale = mu_d * fn / mag
            # before the cap the increment ks u_t was elastic; the spring then gives
            # up (|Ft_trial|^2 - |Ft|^2) / 2 ks. Counted as the trapezoidal work of
            # the contact force over u_t minus the change of spring energy, which is
            # what velocity Verlet's kicks transfer, so the energy budget closes to
            # second order in dt (see docs/physics.md)
            tx_s = tx * scale
            ty_s = ty * scale
            tz_s = tz * scale
            work = 0.5 * ((ox_r + tx_s) * uxt + (oy_r + ty_s) * uyt
                          + (oz_r + tz_s) * uzt)
            e_diss += w * (work - 0.5 * ((mu_d * fn) ** 2 - mag0_sq) / ks)
            tx = tx_s
            ty = ty_s
            tz = tz_s
        new_active[p] = True
        new_slip[p] = slipping
        new_ft[p, 0] = tx
        new_ft[p, 1] = ty
        new_ft[p, 2] = tz
        new_d0[p, 0] = dx
        new_d0[p, 1] = dy
        new_d0[p, 2] = dz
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
            # torques of the tangential force at the contact point: l_i x t on i,
            # l_j x (-t) on j; l_i = R_i/rs d and l_j = -R_j/rs d, so both are
            # (R/rs) d x t and they sum to d x t (angular momentum conserved)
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
        e = 0.5 * kn * (rs - r) ** 2 + 0.5 * (tx * tx + ty * ty + tz * tz) / ks
        e_tot += w * e
        if want_e_atom:
            e_atom[i] += 0.5 * e
            e_atom[j] += 0.5 * e
        if want_vir:
            # virial sum over the pair: -d (x) F_j = d (x) F_i
            vir[0] += w * dx * fx
            vir[1] += w * dy * fy
            vir[2] += w * dz * fz
            vir[3] += w * dy * fz
            vir[4] += w * dx * fz
            vir[5] += w * dx * fy
    return e_tot, e_diss, bad


@njit(cache=True)
def friction_loop(x, radius, pi, pj, pb, law, npairs, intact, kn, ks, mu_s, mu_d,
                  box, per, ft, d0, slip, active, new_ft, new_d0, new_slip,
                  new_active, f, e_atom, want_e_atom, vir, want_vir, n_local):
    """Returns (elastic energy, energy dissipated by slip, bad_pair).

    ``law[p]`` selects the pairs this law governs (tag selections of the scene).
    ``n_local``: a pair with a ghost end (index >= n_local) counts its energies and
    virial with weight 1/2, as in ``bond_loop``; serial callers pass len(x).
    """
    none = np.zeros((0, 4))
    return _friction(x, none, none, radius, pi, pj, pb, law, npairs, intact, kn, ks,
                     mu_s, mu_d, box, per, ft, d0, slip, active, new_ft, new_d0,
                     new_slip, new_active, f, f, e_atom, want_e_atom, vir, want_vir,
                     n_local, False)


@njit(cache=True)
def rot_friction_loop(x, q, q_ref, radius, pi, pj, pb, law, npairs, intact, kn, ks,
                      mu_s, mu_d, box, per, ft, d0, slip, active, new_ft, new_d0,
                      new_slip, new_active, f, tq, e_atom, want_e_atom, vir,
                      want_vir, n_local):
    """:func:`friction_loop` with particle rotation (ESyS RotFriction).

    The tangential relative displacement is that of the two material points at the
    contact point ``x_c = x_i + l_i``, ``l_i = R_i / (R_i + R_j) d``,
    ``l_j = -R_j / (R_i + R_j) d`` (lsm-physics.md 1.5): ``u = (d - d0) + s_j - s_i``,
    ``s = ((Q - I) l0 - (Q^T - I) l) / 2``, with ``Q = R(q) R(q_ref)^T`` the rotation of
    each particle since the last committed step and ``l0`` its lever then: to first
    order ``phi x (l0 + l) / 2``, exactly 0 for a rigidly rotating pair (orientations
    only, no omega or dt, like the positions). Torques ``l_i x Ft``
    on i and ``l_j x (-Ft)`` on j are added to ``tq``.
    Pure rolling moves the two material points together: no tangential force.
    Returns (elastic energy, energy dissipated by slip, bad_pair).
    """
    return _friction(x, q, q_ref, radius, pi, pj, pb, law, npairs, intact, kn, ks,
                     mu_s, mu_d, box, per, ft, d0, slip, active, new_ft, new_d0,
                     new_slip, new_active, f, tq, e_atom, want_e_atom, vir, want_vir,
                     n_local, True)
