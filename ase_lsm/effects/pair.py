"""What every contact law (a ``pair`` effect) shares: its rows of the pair list.

Pair laws run over the one Verlet pair list of the scene (rows ``ctx.nlist.pi/pj``,
``[:npairs]``; ``ctx.pb`` the bond joining a row or -1). A law governs the rows whose
two particles are both selected by its ``tags`` (``mask``, recomputed by
:meth:`PairRuntime.relink` whenever the list or the bond table changed); two laws never
share a tag (``Scene`` refuses it), so each row has at most one law.
"""
import numpy as np

from .base import Runtime, Springs
from .selection import mask_of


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
