"""Elastic repulsion of unbonded touching particles: eq. (2) of Abe, Place & Mora (2004).

.. math::  \\mathbf F_i = k\\,(r_{ij} - R_i - R_j)\\,\\mathbf e_{ij}, \\qquad
           E = \\tfrac12 k (r_{ij} - R_i - R_j)^2 \\quad (r_{ij} < R_i + R_j)

and zero otherwise (ESyS-Particle ``NRotElastic``). Pairs joined by an intact bond are
excluded; a pair whose bond broke becomes a contact candidate at the same evaluation.
"""
import warnings
from dataclasses import dataclass
from typing import ClassVar, Optional


from .base import Effect, positive
from .pair import PairRuntime
from .selection import as_tags
from ..kernels.pair_loop import repulsion_loop


class RepulsionRuntime(PairRuntime):
    """No state beyond the row mask; warns once about large overlaps."""

    def __init__(self, effect):
        super().__init__(effect)
        self.warned = False

    @property
    def kn(self):
        return self.effect.k

    def evaluate(self, ctx):
        nl = ctx.nlist
        e, worst, bad = repulsion_loop(
            ctx.x, ctx.radius, nl.pi, nl.pj, ctx.pb, self.mask, nl.npairs, ctx.intact,
            self.effect.k, ctx.box, ctx.per, ctx.f, ctx.e_atom, ctx.want_e_atom,
            ctx.vir, ctx.want_vir, ctx.n_local, ctx.want_energy)
        self.check_bad(ctx, bad)
        if worst > ctx.calc.overlap_warning and not self.warned:
            self.warned = True
            warnings.warn(f"an overlap of {worst:.3g} x (R_i + R_j) between unbonded "
                          "particles: linear repulsion saturates and fast particles "
                          "can pass through each other; use a smaller time step, "
                          "damping, or a less overlapping start", RuntimeWarning)
        return e


@dataclass(frozen=True)
class Repulsion(Effect):
    """Linear repulsion while two unbonded particles overlap.

    Parameters
    ----------
    k : float [force / length]
        Contact stiffness.
    tags : None or tuple of int
        Particles this law applies to (both particles of a pair); None = all.
    """
    k: float
    tags: Optional[tuple] = None
    kind: ClassVar[str] = "pair"
    Runtime: ClassVar[type] = RepulsionRuntime

    def __post_init__(self):
        object.__setattr__(self, "k", positive("Repulsion.k", self.k))
        object.__setattr__(self, "tags", as_tags(self.tags, "Repulsion.tags"))

    @classmethod
    def example(cls):
        """A block of slightly overlapping polydisperse spheres."""
        from .examples import example_block
        return example_block(), [cls(k=2.0)]
