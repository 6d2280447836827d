"""Hertz-Mindlin contact: nonlinear elastic spheres with Coulomb friction.

Normal (Hertz 1882), for an overlap ``d = R_i + R_j - r > 0`` of two spheres of one
material (Young's modulus ``E``, Poisson ratio ``nu``):

.. math::  F_n = \\tfrac43 E^* \\sqrt{R^*}\\, d^{3/2}, \\qquad
           E_n = \\tfrac{8}{15} E^* \\sqrt{R^*}\\, d^{5/2},

with ``E* = E / (2 (1 - nu^2))`` and ``R* = R_i R_j / (R_i + R_j)``. Tangential
(Mindlin 1949, no-slip stiffness): an incremental shear spring of stiffness
``k_t = 8 G* sqrt(R* d)``, ``G* = E / (4 (2 - nu)(1 + nu))`` (the effective shear
modulus of two equal spheres, G = E / 2 (1 + nu)), capped by Coulomb friction exactly
as :class:`~ase_lsm.effects.Friction` caps its spring (static ``mu_s`` while sticking,
dynamic ``mu_d`` once sliding; history per contact, keyed by global ids, dropped on
separation). The spring energy is ``|F_t|^2 / 2 k_t``; since k_t changes with the
overlap, the incremental spring is not a potential (as in every DEM code), so the
energy budget of a sliding, loading-unloading contact closes only to the order of the
stiffness change per step. :class:`RotationalHertzMindlin` adds particle rotation at
the contact point as :class:`~ase_lsm.effects.RotationalFriction` does.

Verification (tests/effects/test_hertz_mindlin.py): a head-on collision of two spheres
at approach speed v lasts ``2.868 (m*^2 / (R* E*^2 v))^(1/5)``, reaches the overlap
``(15 m* v^2 / (16 E* sqrt(R*)))^(2/5)`` and rebounds with restitution 1 (Hertz
impact theory; Johnson, Contact Mechanics, 1985, sec. 11.4), m* = m_i m_j/(m_i + m_j).

Time step: the tangent normal stiffness ``2 E* sqrt(R* d)`` grows with the overlap.
The Gershgorin bound evaluates it (and k_t) at the larger of the current overlap and
``REFERENCE_OVERLAP`` x R*, so it is never zero; a harder impact than that overlap
needs a smaller time step (the stability guard stops a run that outgrows it).
"""
from dataclasses import dataclass
from typing import ClassVar, Optional

import numpy as np

from .base import Effect, Springs, number, positive
from .friction import FrictionRuntime
from .selection import as_tags, mask_of
from ..kernels.contact_loop import NO_ROTATION
from ..kernels.law_loop import HERTZ_MINDLIN, frictional_kernel

#: overlap (as a fraction of R*) at which the stability bound takes the stiffness
REFERENCE_OVERLAP = 0.05


class HertzMindlinRuntime(FrictionRuntime):
    """Contact history as :class:`~ase_lsm.effects.friction.FrictionRuntime`; the
    kernel is the frictional loop with the Hertz-Mindlin law
    (``kernels.law_loop.hertz_mindlin_law``)."""

    touch_ns = 42.0          # (bench balance --costs: 43 ns; rotating: Friction's)

    def __init__(self, effect):
        super().__init__(effect)
        self.p = np.array([effect.e_star, effect.g_star])

    def evaluate(self, ctx):
        nl = ctx.nlist
        c = self.table
        e = self.effect
        dq = self.rotations(ctx) if e.rotational else NO_ROTATION
        tq = ctx.tq if e.rotational else ctx.f
        loop = frictional_kernel(ctx.want_energy, ctx.want_e_atom, ctx.want_vir,
                                 self.planar(ctx))

        def call(*hist):
            return loop(
                HERTZ_MINDLIN, self.p, e.mu_s, e.mu_d, ctx.x, dq, ctx.radius,
                nl.pi, nl.pj, ctx.pb, self.mask, nl.npairs, ctx.intact, ctx.box,
                ctx.per, *hist, ctx.f, tq, ctx.e_atom, ctx.want_e_atom, ctx.vir,
                ctx.want_vir, ctx.n_local, e.rotational,
                self.scratch(nl.npairs, len(hist[6])), ctx.want_energy,
                ctx.at_committed)
        en, e_diss, bad = self.run_loop(call)
        c.stage(e_diss)
        self.check_bad(ctx, bad)
        return en

    def _overlaps(self, ctx, i, j, r=None):
        """(d, R*) of rows i, j; d at least REFERENCE_OVERLAP R* (for stiffness)."""
        ri, rj = ctx.radius[i], ctx.radius[j]
        rstar = ri * rj / (ri + rj)
        if r is None:
            dvec = ctx.x[j] - ctx.x[i]
            for ax in range(3):
                if ctx.per[ax]:
                    dvec[:, ax] -= ctx.box[ax] * np.rint(dvec[:, ax] / ctx.box[ax])
            r = np.sqrt((dvec * dvec).sum(axis=1))
        return ri + rj - r, rstar

    def springs(self, ctx):
        nl = ctx.nlist
        p = nl.npairs
        d, rstar = self._overlaps(ctx, nl.pi[:p], nl.pj[:p])
        a = np.sqrt(rstar * np.maximum(d, REFERENCE_OVERLAP * rstar))
        e = self.effect
        return [Springs("contact", self.mask, kn=2.0 * e.e_star * a,
                        ks=8.0 * e.g_star * a)]

    def contact_energy(self, ctx, i, j, r):
        sel = mask_of(self.effect.tags, ctx.tags)
        d, rstar = self._overlaps(ctx, i, j, r)
        d = np.maximum(d, 0.0)
        en = 8.0 / 15.0 * self.effect.e_star * np.sqrt(rstar * d) * d * d
        return np.where(sel[i] & sel[j], en, 0.0)



@dataclass(frozen=True)
class HertzMindlin(Effect):
    """Hertz normal force and Mindlin tangential spring with Coulomb friction.

    Parameters
    ----------
    E : float [force / length^2 (3D: pressure)]   Young's modulus of the grains
    nu : float [1]                                Poisson ratio, -1 < nu < 0.5
    mu_s, mu_d : float [1]                        static and dynamic friction
                                                  coefficients, mu_s >= mu_d >= 0
    tags : None or tuple of int                   particles it applies to
    """
    E: float
    nu: float
    mu_s: float
    mu_d: float
    tags: Optional[tuple] = None
    kind: ClassVar[str] = "pair"
    history: ClassVar[bool] = True
    Runtime: ClassVar[type] = HertzMindlinRuntime

    def __post_init__(self):
        name = self.name
        object.__setattr__(self, "E", positive(f"{name}.E", self.E))
        nu = number(f"{name}.nu", self.nu)
        if not (-1.0 < nu < 0.5):
            raise ValueError(f"{name}.nu = {self.nu!r} is not a Poisson ratio of an "
                             "isotropic solid: it must lie in (-1, 0.5)")
        object.__setattr__(self, "nu", nu)
        for k in ("mu_s", "mu_d"):
            v = number(f"{name}.{k}", getattr(self, k))
            if not (v >= 0 and np.isfinite(v)):
                raise ValueError(f"{name}.{k} must be a finite number >= 0, got {v!r}")
            object.__setattr__(self, k, v)
        if self.mu_d > self.mu_s:
            raise ValueError(f"{name}.mu_d = {self.mu_d} exceeds mu_s = {self.mu_s}: "
                             "the dynamic coefficient cannot be above the static one")
        object.__setattr__(self, "tags", as_tags(self.tags, f"{name}.tags"))

    @property
    def e_star(self):
        """E* = E / (2 (1 - nu^2)) (two spheres of one material)."""
        return self.E / (2.0 * (1.0 - self.nu ** 2))

    @property
    def g_star(self):
        """G* = E / (4 (2 - nu) (1 + nu))."""
        return self.E / (4.0 * (2.0 - self.nu) * (1.0 + self.nu))

    @classmethod
    def example(cls):
        """A block of slightly overlapping polydisperse spheres."""
        from .examples import example_block
        return (example_block(rotational=cls.rotational),
                [cls(E=20.0, nu=0.25, mu_s=0.6, mu_d=0.4)])


@dataclass(frozen=True)
class RotationalHertzMindlin(HertzMindlin):
    """:class:`HertzMindlin` between rotational particles: the shear spring follows
    the relative motion of the material points at the contact point (translation and
    rotation), and the tangential force exerts torques, as in
    :class:`~ase_lsm.effects.RotationalFriction`. Needs ``lattice.add_rotation`` and
    ``ase_lsm.md.RotationalVerlet``."""
    rotational: ClassVar[bool] = True
