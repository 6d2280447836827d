"""What every contact law (a ``pair`` effect) shares: its rows of the pair list.

Pair laws run over the one Verlet pair list of the scene (rows ``ctx.nlist.pi/pj``,
``[:npairs]``; ``ctx.pb`` the bond joining a row or -1). A law governs the rows whose
two particles are both selected by its ``tags`` (``mask``, recomputed by
:meth:`PairRuntime.relink` whenever the list or the bond table changed); two laws never
share a tag (``Scene`` refuses it), so each row has at most one law.
"""
import numpy as np

from .base import Runtime, Springs, unrolled
from .selection import mask_of
from ..kernels.law_loop import law_energy, law_stiffness, pair_law_loop
from ..state.neighbors import PAIR_INDEX, check_rows


class _Pairs:
    """The pair list of an unrolled context: pair k joins rows 2k and 2k+1."""

    def __init__(self, p):
        check_rows(2 * p, "rows of an unrolled pair list")
        self.pi = np.arange(0, 2 * p, 2, dtype=PAIR_INDEX)   # (as NeighborList's)
        self.pj = self.pi + 1
        self.npairs = p


class PairRuntime(Runtime):
    """Base runtime of a linear contact law with normal stiffness ``kn`` (and shear
    ``ks``): the row mask, the reach, the stiffness and the contact energy."""

    def __init__(self, effect):
        super().__init__(effect)
        self.mask = np.ones(1, dtype=np.bool_)

    @property
    def kn(self):
        return self.effect.k_n

    @property
    def ks(self):
        return getattr(self.effect, "k_s", 0.0)

    def relink(self, ctx):
        nl = ctx.nlist
        mk = np.ones(max(nl.npairs, 1), dtype=np.bool_)
        tags = self.effect.tags
        if tags is not None:
            sel = mask_of(tags, ctx.tags)
            mk[:nl.npairs] = sel[nl.pi[:nl.npairs]] & sel[nl.pj[:nl.npairs]]
        self.mask = mk

    def stash(self):
        return {"mask": self.mask}       # replaced, never written, at a relink

    def unstash(self, saved):
        self.mask = saved["mask"]

    def pair_forces(self, ctx):
        nl = ctx.nlist
        p = nl.npairs
        if p == 0:
            return None
        i, j = nl.pi[:p].copy(), nl.pj[:p].copy()
        c2 = unrolled(ctx, i, j)
        c2.nlist = _Pairs(p)
        saved = self.stash()
        try:
            self.evaluate(c2)
        finally:
            self.unstash(saved)
        return i, j, c2.f[0::2]

    def reach(self, ctx):
        """Contact range: two of the largest particles touching."""
        return 2.0 * ctx.r_max

    def springs(self, ctx):
        return [Springs("contact", self.mask, kn=self.kn, ks=self.ks)]

    def contact_energy(self, ctx, i, j, r):
        """Energy of a fresh contact (no shear history) between rows i, j at
        distance r (0 where the law does not apply or the pair does not touch)."""
        sel = mask_of(self.effect.tags, ctx.tags)
        k = np.where(sel[i] & sel[j], self.kn, 0.0)
        rs = ctx.radius[i] + ctx.radius[j]
        return 0.5 * k * np.maximum(rs - r, 0.0) ** 2

    def check_bad(self, ctx, bad):
        if bad >= 0:
            nl = ctx.nlist
            raise ctx.error(f"particles {ctx.ids[nl.pi[bad]]} and {ctx.ids[nl.pj[bad]]} "
                            "(global ids) are at the same position (r = 0): the "
                            "contact normal is undefined; move them apart")


class ContactLawRuntime(PairRuntime):
    """Runtime of a history-free contact law given as an ``@njit`` normal law.

    The effect provides ``law`` (``law(r, ri, rj, p) -> (fn, e, kt)``, see
    :mod:`ase_lsm.kernels.law_loop`) and ``law_params()`` (a float64 array); forces,
    the time-step stiffness (the law's tangent at the current overlap, at least
    ``REFERENCE_OVERLAP`` R*), the contact energy and, with it, everything the
    framework needs follow from them. docs/extending.md shows a user law.
    """
    #: overlap (fraction of R*) at which the stiffness of a non-touching row is taken
    REFERENCE_OVERLAP = 0.05

    def __init__(self, effect):
        super().__init__(effect)
        self.p = np.ascontiguousarray(effect.law_params(), dtype=np.float64)

    def evaluate(self, ctx):
        nl = ctx.nlist
        e, bad = pair_law_loop(type(self.effect).law, self.p, ctx.x, ctx.radius, nl.pi,
                               nl.pj, ctx.pb, self.mask, nl.npairs, ctx.intact,
                               ctx.box, ctx.per, ctx.f, ctx.e_atom, ctx.want_e_atom,
                               ctx.vir, ctx.want_vir, ctx.n_local)
        self.check_bad(ctx, bad)
        return e

    def springs(self, ctx):
        nl = ctx.nlist
        p = nl.npairs
        kn = np.zeros(p)
        kt = np.zeros(p)
        law_stiffness(type(self.effect).law, self.p, ctx.x, ctx.radius, nl.pi, nl.pj,
                      p, ctx.box, ctx.per, self.REFERENCE_OVERLAP, kn, kt)
        return [Springs("contact", self.mask, kn=kn, ks=0.0)]

    def contact_energy(self, ctx, i, j, r):
        sel = mask_of(self.effect.tags, ctx.tags)
        out = np.zeros(len(i))
        law_energy(type(self.effect).law, self.p, np.ascontiguousarray(r, dtype=float),
                   ctx.radius[i], ctx.radius[j], out)
        return np.where(sel[i] & sel[j], out, 0.0)
