"""Body forces: gravity and a constant external force on a group of particles.

``Gravity``: ``F_i = m_i g``, potential energy ``-m_i g . x_i`` (ESyS GravityPrms).
``ExternalForce``: ``F_i = F`` on every selected particle, potential ``-F . x_i``
(e.g. a tangential load on a block in a friction test).
"""
from dataclasses import dataclass
from typing import ClassVar, Optional

import numpy as np

from .base import Effect, Runtime
from .selection import as_tags, mask_of
from ..kernels.particle_loop import body_force


class BodyForceRuntime(Runtime):
    """No state: the mask of selected local particles (rebuilt when rows change)."""

    def rows_changed(self, ctx):
        self.sel = mask_of(self.effect.tags, ctx.tags[:ctx.n_local])

    def evaluate(self, ctx):
        n = ctx.n_local
        acc, use_mass = self.effect.acceleration()
        return body_force(ctx.x[:n], ctx.masses, self.sel, acc, use_mass, ctx.f[:n],
                          ctx.e_atom, ctx.want_e_atom)


def _example(effect):
    from .examples import example_block
    return example_block(), [effect]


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
    Runtime: ClassVar[type] = BodyForceRuntime

    def __post_init__(self):
        object.__setattr__(self, "g", _vector(self.g, "Gravity.g"))
        object.__setattr__(self, "tags", as_tags(self.tags, "Gravity.tags"))

    def acceleration(self):
        return np.asarray(self.g), True

    @classmethod
    def example(cls):
        return _example(cls(g=(0.1, -1.0, 0.3), tags=(1,)))


@dataclass(frozen=True)
class ExternalForce(Effect):
    """Constant force ``force`` [force] on each selected particle."""
    force: tuple = (0.0, 0.0, 0.0)
    tags: Optional[tuple] = None
    kind: ClassVar[str] = "particle"
    Runtime: ClassVar[type] = BodyForceRuntime

    def __post_init__(self):
        object.__setattr__(self, "force", _vector(self.force, "ExternalForce.force"))
        object.__setattr__(self, "tags", as_tags(self.tags, "ExternalForce.tags"))

    def acceleration(self):
        return np.asarray(self.force), False

    @classmethod
    def example(cls):
        return _example(cls(force=(0.5, 0.0, -0.2)))
