"""Elastic repulsion of unbonded touching particles: eq. (2) of Abe, Place & Mora (2004).

.. math::  \\mathbf F_i = k\\,(r_{ij} - R_i - R_j)\\,\\mathbf e_{ij}, \\qquad
           E = \\tfrac12 k (r_{ij} - R_i - R_j)^2 \\quad (r_{ij} < R_i + R_j)

and zero otherwise (ESyS-Particle ``NRotElastic``). Pairs joined by an intact bond are
excluded; a pair whose bond broke becomes a contact candidate at the same evaluation.
"""
from dataclasses import dataclass
from typing import ClassVar, Optional

from .base import Effect, positive
from .selection import as_tags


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

    def __post_init__(self):
        object.__setattr__(self, "k", positive("Repulsion.k", self.k))
        object.__setattr__(self, "tags", as_tags(self.tags, "Repulsion.tags"))
