"""Elastic bond with brittle failure: eq. (1) of Abe, Place & Mora (2004).

.. math::  \\mathbf F_i = k\\,(r_{ij} - r_0)\\,\\mathbf e_{ij}, \\qquad
           E = \\tfrac12 k (r_{ij} - r_0)^2 \\quad (r_{ij} \\le r_\\mathrm{cut}\\, r_0)

with :math:`\\mathbf e_{ij}` the unit vector from i to j. The bond breaks, irreversibly,
the first time its length exceeds :math:`r_\\mathrm{cut} r_0`; afterwards the pair
interacts only through :class:`~ase_lsm.effects.Repulsion` (if listed).

Conventions (differences from ESyS-Particle's NRotBond are deliberate, see
docs/physics.md): the rest length r0 of each bond is its length when the bonds are made,
so a sample starts stress-free (ESyS uses R_i + R_j); ``k`` is used as given, with no
geometric "scaling"; ``r_cut`` is the breaking length as a multiple of r0 (ESyS's
``breakDistance`` is the strain r_cut - 1).
"""
from dataclasses import dataclass
from typing import ClassVar, Optional

from .base import Effect, positive
from .selection import as_tags


@dataclass(frozen=True)
class ElasticBond(Effect):
    """Linear elastic bond between bonded particle pairs.

    Parameters
    ----------
    k : float [force / length]
        Bond stiffness.
    r_cut : float or None [1]
        Breaking length as a multiple of the rest length, >= 1; None = unbreakable.
    within : None, tuple of int, or tuple of tuples of int
        Default bond search only: bond only pairs inside one group. ``(1, 2)`` bonds
        particles tagged 1 to each other and 2 to each other (two plates, each bonded
        internally, not to each other); ``((1, 4), (2, 5))`` makes tags 1 and 4 one
        group (a plate and its driven boundary layer) and 2 and 5 another.
    """
    k: float
    r_cut: Optional[float] = None
    within: Optional[tuple] = None
    kind: ClassVar[str] = "bond"

    def __post_init__(self):
        object.__setattr__(self, "k", positive("ElasticBond.k", self.k))
        if self.r_cut is not None:
            rc = positive("ElasticBond.r_cut", self.r_cut)
            if rc < 1.0:
                raise ValueError(
                    f"ElasticBond.r_cut = {self.r_cut!r} is below 1: r_cut is the breaking "
                    "length as a multiple of the rest length (e.g. 1.05 breaks at 5% "
                    "strain), so it must be >= 1")
            object.__setattr__(self, "r_cut", rc)
        object.__setattr__(self, "within", _groups(self.within))


def _groups(within):
    """Normalise ``within`` to a tuple of sorted tag tuples (one per group) or None."""
    if within is None:
        return None
    if not isinstance(within, (tuple, list)) or not within:
        raise TypeError(f"ElasticBond.within must be a tuple of tags or of tag tuples, "
                        f"got {within!r}")
    groups = []
    for g in within:
        groups.append(as_tags(g, "ElasticBond.within"))
    flat = [t for g in groups for t in g]
    if len(flat) != len(set(flat)):
        raise ValueError(f"ElasticBond.within: a tag is in two groups: {within!r}")
    return tuple(groups)
