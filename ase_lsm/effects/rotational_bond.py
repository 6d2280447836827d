"""Rotational bond: normal, shear, bending and torsion stiffness between rotational
particles (Wang, Abe, Latham & Mora 2006, "Implementation of particle-scale rotation in
the 3-D lattice solid model", Pure Appl. Geophys. 163, 1769-1785; ESyS-Particle
RotBond / BrittleBeam, lsm-physics.md 1.6).

Model (total, finite-rotation form). When the bond is made, the bond direction is
stored in the *body frame* of each particle (``n_i``, ``n_j``) together with one common
direction perpendicular to the bond (``c``, also per body frame), so particles that
are already rotated start stress-free (ESyS stores the world-frame direction and so
assumes identity orientations: lsm-physics.md 5.18). With their current world images
``a_i = R(q_i) n_i``, ``a_j = R(q_j) n_j``, ``c_i``, ``c_j``, the unit bond vector
``e = d / r`` (``d = x_j - x_i``) and ``m = (a_i - a_j) / 2``:

.. math::

    E = \\tfrac12 k_n (r - r_0)^2 + \\tfrac12 k_s r_0^2 |m - (m\\cdot e) e|^2
        + \\tfrac12 k_b |a_i + a_j|^2 + \\tfrac12 k_t (m \\cdot (c_i \\times c_j))^2

* normal: ``F_n = k_n (r - r0)`` (tension positive); r0 = length at creation;
* shear: ``g = m - (m.e) e`` is, to first order, the rotation of the chord relative to
  the mean rotation of the two particles, ``(theta_i + theta_j)/2 - psi``; the shear
  displacement at the contact is ``r0 |g|`` and ``F_s = k_s r0 |g|`` (Wang et al.'s
  ``F_st + F_sr``: ``k_s (R1 + R2)`` times the chord angle minus half the bending);
* bending: ``h = a_i + a_j`` is the relative rotation about axes perpendicular to the
  bond, ``|h| = 2 sin(theta / 2)``; ``M_b = k_b |h|``;
* torsion: ``m . (c_i x c_j) = sin(psi)`` for a relative twist psi about the bond;
  ``M_t = k_t |sin psi|``.

Forces and torques are the exact gradients of E (``kernels/bond_loop.py``): the energy
is conserved by the integrator, and since E is invariant under rigid rotations each
bond's forces and torques conserve angular momentum exactly. For small deformations
this is a two-node beam element: with ``k_b = E I / L`` and ``k_s = 12 k_b / L^2`` it is
the exact (cubic Hermite) Euler-Bernoulli element, otherwise a Timoshenko-like element
with shear compliance (tests/effects/test_rotation.py, cantilever). Differences from
ESyS (deliberate): the rest length is the length at creation (ESyS: R1 + R2); the
bending moment per radian is ``k_b`` (ESyS applies ``k_b theta / 2`` to each
particle, i.e. ESyS's ``kb`` is twice this one); energies are consistent with the
forces (ESyS's ``M_b^2 / 2 k_b`` is not).

Breaking (Wang et al. 2006, eq. 20; the criterion ESyS keeps in
``RotBondedInteraction.cpp`` and returns from ``getCriterion``)::

    max(F_n, 0) / fn_max + F_s / fs_max + M_t / mt_max + M_b / mb_max > 1

evaluated from the loads of one evaluation; ``None`` strengths do not contribute. A bond
found beyond it exerts nothing at that evaluation and is staged; ``commit()`` makes the
break permanent (as for ElasticBond).

2D (``lsm_dim = 2``): particles rotate about z only and ``c = z`` for every bond, so
the twist term vanishes identically; ``F_n``, ``F_s`` (in-plane) and ``M_b`` (about z)
remain: the 2D beam of Wang et al. The moment of inertia is ``m R^2 / 2`` in 2D (disc,
as ESyS) and ``2/5 m R^2`` in 3D (``lattice.moment_of_inertia``).
"""
import math
from dataclasses import dataclass
from typing import ClassVar, Optional

import numpy as np

from .base import Effect, Springs, positive
from .bond import BondRuntime, _groups
from ..kernels.bond_loop import rot_bond_loop, rot_bond_frames


class RotationalBondRuntime(BondRuntime):
    """BondRuntime with body-frame references: the table also carries ``frame`` (n, 12:
    n_i, n_j, c_i, c_j body-frame vectors at creation), ``load`` (n, 4: Fn, Fs, Mt, Mb
    at the last evaluation) and ``e_now``/``e_prev`` (bond energy at the last
    evaluation / committed step, for the energy accounting of breaks)."""
    extra_columns = ("frame", "load", "e_now", "e_prev")
    #: the frames are made with the table and never written again: a state (the
    #: guard's snapshots, checkpoints, MPI migration) shares them, no copy (96 B
    #: per bond, 560 B per particle of an FCC rock)
    static_columns = BondRuntime.static_columns + ("frame",)
    evaluated_columns = ("e_now", "load")
    bond_ns = 46.0           # (bench balance --costs: 46 and 68 ns in two runs)

    def made_table(self, ctx):
        t = self.table
        frame = np.zeros((len(t), 12))
        # (under MPI from local + ghost rows: both holders of a boundary bond compute
        # its frame from bit-identical positions and orientations)
        rot_bond_frames(ctx.x, ctx.q, t.i, t.j, ctx.box, ctx.per, ctx.dim == 2, frame)
        t.frame = frame
        t.load = np.zeros((len(t), 4))
        t.e_now = np.full(len(t), np.nan)
        t.e_prev = np.full(len(t), np.nan)

    def check_table(self):
        if not hasattr(self.table, "frame"):
            # remaking frames would silently make every deformed bond stress-free
            raise ValueError("this bond table has no RotationalBond reference frames; "
                             "RotationalBond tables must be made by the calculator")

    #: (its loop writes every intact bond's length at every evaluation)
    lengths_always = True

    def break_room(self, n):
        """Every bond: the rotational loop breaks by a strength criterion, which the
        recorded lengths cannot tell again (see :meth:`BondRuntime.break_room`)."""
        return n

    def _loop(self, ctx, t, broken):
        b = self.effect
        return rot_bond_loop(
            ctx.x, ctx.q, t.i, t.j, t.r0, t.column("k"), b.ks, b.kb, b.kt,
            np.asarray(b.inv_strengths), t.frame, t.intact, ctx.box, ctx.per, ctx.f,
            ctx.tq, ctx.e_atom, ctx.want_e_atom, ctx.vir, ctx.want_vir, broken,
            ctx.n_local, t.e_now, t.load, t.r_now)

    def can_break(self):
        """A rotational bond breaks by its strengths: unless every one is unlimited."""
        return any(v > 0.0 for v in self.effect.inv_strengths)

    def swap_buffers(self, t):
        t.e_prev, t.e_now = t.e_now, t.e_prev

    def break_energy(self, ctx, staged):
        """Energy a breaking RotationalBond hands over (per bond), to O(dt^2).

        Over the step from the last committed evaluation (p) to the breaking one (n)
        the kicks transfer the trapezoidal work of the bond's force at p and of the
        contact law that replaces it at n, so the budget closes with
        ``(E_b(p) + E_b(n))/2 - (E_c(p) + E_c(n))/2``: E_b the bond's energy, E_c
        the energy the pair's contact law has at the same lengths (a new contact has
        no shear spring). A bond breaking in compression thus keeps the normal energy
        the contact takes over (nothing is released when kn equals the contact
        stiffness).
        """
        t = self.table
        e, ep = t.e_now[staged], t.e_prev[staged]
        known = np.isfinite(ep)
        out = np.where(known, 0.5 * (e + ep), e)
        if not ctx.pair_runtimes or ctx.radius is None:
            return out
        i, j = t.i[staged], t.j[staged]
        ec_n = np.zeros(len(staged))
        ec_p = np.zeros(len(staged))
        for rt in ctx.pair_runtimes:
            ec_n = ec_n + rt.contact_energy(ctx, i, j, t.r_now[staged])
            ec_p = ec_p + rt.contact_energy(ctx, i, j, t.r_prev[staged])
        return out - np.where(known, 0.5 * (ec_n + ec_p), ec_n)

    def springs(self, ctx):
        t = self.table
        b = self.effect
        ok = t.intact
        return [Springs("pairwise", t.i[ok], t.j[ok], kn=t.column("k")[ok], ks=b.ks,
                        kbt=max(b.kb, b.kt), li=0.5 * t.r0[ok], lj=0.5 * t.r0[ok])]


def _strength(name, v):
    if v is None:
        return None
    return positive(name, v, allow_inf=True)


def _stiffness(name, v):
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number, got {v!r}") from None
    if not (x >= 0 and math.isfinite(x)):
        raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    return x


@dataclass(frozen=True)
class RotationalBond(Effect):
    """Bond with normal, shear, bending and torsion stiffness (Wang et al. 2006).

    Parameters
    ----------
    kn : float [force / length]    normal stiffness (> 0)
    ks : float [force / length]    shear stiffness (>= 0)
    kb : float [force length]      bending stiffness, moment per radian (>= 0)
    kt : float [force length]      torsion stiffness, moment per radian (>= 0)
    fn_max, fs_max : float or None [force]           tensile and shear strength
    mt_max, mb_max : float or None [force length]    torsional and bending strength
    within : as ``ElasticBond.within`` (default bond search only)
    """
    kn: float
    ks: float
    kb: float
    kt: float
    fn_max: Optional[float] = None
    fs_max: Optional[float] = None
    mt_max: Optional[float] = None
    mb_max: Optional[float] = None
    within: Optional[tuple] = None
    kind: ClassVar[str] = "bond"
    rotational: ClassVar[bool] = True
    Runtime: ClassVar[type] = RotationalBondRuntime

    def __post_init__(self):
        object.__setattr__(self, "kn", positive("RotationalBond.kn", self.kn))
        for name in ("ks", "kb", "kt"):
            object.__setattr__(self, name,
                               _stiffness(f"RotationalBond.{name}", getattr(self, name)))
        for name in ("fn_max", "fs_max", "mt_max", "mb_max"):
            object.__setattr__(self, name,
                               _strength(f"RotationalBond.{name}", getattr(self, name)))
        object.__setattr__(self, "within", _groups(self.within))

    @classmethod
    def example(cls):
        """A bonded block of rotational particles in random orientations."""
        from .examples import example_block
        return (example_block(rotational=True),
                [cls(kn=3.0, ks=1.0, kb=0.5, kt=0.3)])

    @property
    def k(self):
        """Normal stiffness (the bond table's ``k`` column)."""
        return self.kn

    @property
    def r_cut(self):
        """None: a rotational bond breaks by its force/moment criterion, not a length."""
        return None

    @property
    def inv_strengths(self):
        """(1/fn_max, 1/fs_max, 1/mt_max, 1/mb_max), 0 for an unlimited strength."""
        return tuple(0.0 if v is None or math.isinf(v) else 1.0 / v
                     for v in (self.fn_max, self.fs_max, self.mt_max, self.mb_max))
