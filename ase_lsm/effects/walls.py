"""Planar walls that load a sample (ESyS NRotElasticWall, NRotBondedWall).

``ElasticWall``: an infinite plane through ``origin`` with unit ``normal`` pointing
into the sample. A particle with signed distance ``s = (x - o) . n`` below its radius is
pushed out: ``F = k (R - s) n``, energy ``k/2 (R - s)^2``. Every selected particle is
tested at every evaluation (no candidate list), so a wall moved by any distance in one
step still meets the particles (lsm-physics.md 5.10).

``BondedWall``: the selected particles are tied to the wall by springs on the relative
displacement ``u = u_p - u_w`` since the wall was attached (ESyS NRotBondedWall,
NRotSoftBondedWall): ``F = -k (u . n) n - k_shear (u - (u . n) n)``, energy
``k/2 (u . n)^2 + k_shear/2 |u_t|^2``; ``k_shear = 0`` lets the held particles slide
along the wall (free lateral expansion in a compression test).

Walls are kinematic: their position lives in ``calc.walls[label]`` (a
:class:`~ase_lsm.loading.WallState`) and is moved by a loader (prescribed velocity or
servo, ``ase_lsm.loading``); the force the particles exert on each wall is recorded.
"""
from dataclasses import dataclass
from typing import ClassVar, Optional

import numpy as np

from .base import Effect, positive
from .body import _vector
from .selection import as_tags


def _unit(v, name):
    a = np.asarray(_vector(v, name))
    n = np.linalg.norm(a)
    if n == 0:
        raise ValueError(f"{name} must not be the zero vector")
    return tuple(a / n)


def _check_plane(wall):
    """Validate and normalise what every wall has: label, origin, unit normal, k."""
    if not isinstance(wall.label, str) or not wall.label:
        raise ValueError("a wall needs a non-empty string label")
    object.__setattr__(wall, "origin", _vector(wall.origin, "wall origin"))
    object.__setattr__(wall, "normal", _unit(wall.normal, "wall normal"))
    object.__setattr__(wall, "k", positive(f"{type(wall).__name__}.k", wall.k))


@dataclass(frozen=True)
class ElasticWall(Effect):
    """Repulsive plane. label: unique name; origin [length]; normal; k [force/length]."""
    label: str
    origin: tuple
    normal: tuple
    k: float
    tags: Optional[tuple] = None
    kind: ClassVar[str] = "wall"

    def __post_init__(self):
        _check_plane(self)
        object.__setattr__(self, "tags", as_tags(self.tags, "ElasticWall.tags"))


@dataclass(frozen=True)
class BondedWall(Effect):
    """Plane tied by springs to the particles with the given tags.

    k [force/length] along the normal; k_shear [force/length] along the wall
    (None: same as k; 0: free sliding).
    """
    label: str
    origin: tuple
    normal: tuple
    k: float
    tags: tuple = (0,)
    k_shear: Optional[float] = None
    kind: ClassVar[str] = "wall"

    def __post_init__(self):
        _check_plane(self)
        ks = self.k if self.k_shear is None else float(self.k_shear)
        if not (ks >= 0 and np.isfinite(ks)):
            raise ValueError(f"BondedWall.k_shear must be >= 0, got {self.k_shear!r}")
        object.__setattr__(self, "k_shear", ks)
        if self.tags is None:
            raise ValueError("BondedWall needs the tags of the particles it holds")
        object.__setattr__(self, "tags", as_tags(self.tags, "BondedWall.tags"))
