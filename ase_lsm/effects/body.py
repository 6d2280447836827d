"""Body forces: gravity and a constant external force on a group of particles.

``Gravity``: ``F_i = m_i g``, potential energy ``-m_i g . x_i`` (ESyS GravityPrms).
``ExternalForce``: ``F_i = F`` on every selected particle, potential ``-F . x_i``
(e.g. a tangential load on a block in a friction test).
"""
from dataclasses import dataclass
from typing import ClassVar, Optional

import numpy as np

from .base import Effect
from .selection import as_tags


def _vector(v, name):
    try:
        a = tuple(float(c) for c in v)
    except TypeError:
        raise TypeError(f"{name} must be a 3-vector, got {v!r}") from None
    if len(a) != 3 or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite 3-vector, got {v!r}")
    return a


@dataclass(frozen=True)
class Gravity(Effect):
    """Uniform acceleration ``g`` [length / time^2] on the selected particles."""
    g: tuple = (0.0, -9.81, 0.0)
    tags: Optional[tuple] = None
    kind: ClassVar[str] = "particle"

    def __post_init__(self):
        object.__setattr__(self, "g", _vector(self.g, "Gravity.g"))
        object.__setattr__(self, "tags", as_tags(self.tags, "Gravity.tags"))


@dataclass(frozen=True)
class ExternalForce(Effect):
    """Constant force ``force`` [force] on each selected particle."""
    force: tuple = (0.0, 0.0, 0.0)
    tags: Optional[tuple] = None
    kind: ClassVar[str] = "particle"

    def __post_init__(self):
        object.__setattr__(self, "force", _vector(self.force, "ExternalForce.force"))
        object.__setattr__(self, "tags", as_tags(self.tags, "ExternalForce.tags"))
