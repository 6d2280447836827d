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

History per contact, in slots (``slot[k]``: row k's, 0 where it was not touching;
committed, read only): ``ft`` (3,), ``d0`` (3,), ``slip``. The kernel stages the
proposals of this evaluation into the ``new_*`` columns, densely in row order
(``new_slot``); the calculator commits them once per step.

The loop itself is ``law_loop.frictional_loop`` with its linear law (one frictional
loop for every contact law with a shear spring: HertzMindlin runs the same one).
"""
import numpy as np

from .law_loop import LINEAR, frictional_kernel

#: the ``dq`` argument of a contact loop without rotation (not read)
NO_ROTATION = np.zeros((0, 4))


def friction_loop(x, radius, pi, pj, pb, law, npairs, intact, kn, ks, mu_s, mu_d,
                  box, per, slot, new_slot, count, ft, d0, slip, new_ft, new_d0,
                  new_slip, f, e_atom, want_e_atom, vir, want_vir, n_local, todo,
                  want_e=True, committed=False, planar=False):
    """Returns (elastic energy, energy dissipated by slip, bad_pair; -2: the
    history columns are too short, see ``law_loop``).

    ``law[p]`` selects the pairs this law governs (tag selections of the scene).
    ``n_local``: a pair with a ghost end (index >= n_local) counts its energies and
    virial with weight 1/2, as in ``bond_loop``; serial callers pass len(x).
    """
    loop = frictional_kernel(want_e, want_e_atom, want_vir, planar)
    return loop(LINEAR, np.array([kn, ks]), mu_s, mu_d, x, NO_ROTATION, radius, pi, pj,
                pb, law, npairs, intact, box, per, slot, new_slot, count, ft, d0, slip,
                new_ft, new_d0, new_slip, f, f, e_atom, want_e_atom, vir,
                want_vir, n_local, False, todo, want_e, committed)


def rot_friction_loop(x, dq, radius, pi, pj, pb, law, npairs, intact, kn, ks,
                      mu_s, mu_d, box, per, slot, new_slot, count, ft, d0, slip,
                      new_ft, new_d0, new_slip, f, tq, e_atom, want_e_atom, vir,
                      want_vir, n_local, todo, want_e=True, committed=False,
                      planar=False):
    """:func:`friction_loop` with particle rotation (ESyS RotFriction).

    The tangential relative displacement is that of the two material points at the
    contact point ``x_c = x_i + l_i``, ``l_i = R_i / (R_i + R_j) d``,
    ``l_j = -R_j / (R_i + R_j) d`` (lsm-physics.md 1.5): ``u = (d - d0) + s_j - s_i``,
    ``s = ((Q - I) l0 - (Q^T - I) l) / 2``, with ``Q = R(q) R(q_ref)^T`` the rotation of
    each particle since the last committed step (``dq``, rows x 4:
    ``quaternion.relative_rotations``) and ``l0`` its lever then: to first
    order ``phi x (l0 + l) / 2``, exactly 0 for a rigidly rotating pair (orientations
    only, no omega or dt, like the positions). Torques ``l_i x Ft``
    on i and ``l_j x (-Ft)`` on j are added to ``tq``.
    Pure rolling moves the two material points together: no tangential force.
    Returns (elastic energy, energy dissipated by slip, bad_pair).
    """
    loop = frictional_kernel(want_e, want_e_atom, want_vir, planar)
    return loop(LINEAR, np.array([kn, ks]), mu_s, mu_d, x, dq, radius, pi, pj,
                pb, law, npairs, intact, box, per, slot, new_slot, count, ft, d0, slip,
                new_ft, new_d0, new_slip, f, tq, e_atom, want_e_atom, vir,
                want_vir, n_local, True, todo, want_e, committed)
