"""Frictional contact (Place & Mora 1999; ESyS-Particle NRotFriction / FrictionPrms).

Normal: linear repulsion ``F_n = k_n (R_i + R_j - r)`` while touching. Tangential: a
shear spring ``k_s`` accumulated from the relative tangential displacement while the
contact sticks, capped by the static limit ``|F_t| <= mu_s F_n``; once it slips the
force is the dynamic ``F_t = -mu_d F_n e_T`` (eq. 3 of Abe, Place & Mora 2004) along the
relative tangential motion, until the spring force falls below ``mu_d F_n`` again.
History (the spring) is created on contact, kept while touching, dropped on separation,
and keyed by global particle ids. See ``kernels/contact_loop.py`` for the algorithm.
"""
from dataclasses import dataclass
from typing import ClassVar, Optional

from .base import Effect, positive
from .selection import as_tags


@dataclass(frozen=True)
class Friction(Effect):
    """Coulomb friction with a shear spring between unbonded touching particles.

    Parameters
    ----------
    k_n : float [force / length]   normal contact stiffness
    k_s : float [force / length]   shear spring stiffness
    mu_s : float [1]               static friction coefficient (>= mu_d)
    mu_d : float [1]               dynamic (sliding) friction coefficient
    tags : None or tuple of int    particles this law applies to (both of a pair)
    """
    k_n: float
    k_s: float
    mu_s: float
    mu_d: float
    tags: Optional[tuple] = None
    kind: ClassVar[str] = "pair"
    history: ClassVar[bool] = True

    def __post_init__(self):
        object.__setattr__(self, "k_n", positive("Friction.k_n", self.k_n))
        object.__setattr__(self, "k_s", positive("Friction.k_s", self.k_s))
        for name in ("mu_s", "mu_d"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v >= 0):
                raise ValueError(f"Friction.{name} must be a number >= 0, got {v!r}")
            object.__setattr__(self, name, float(v))
        if self.mu_d > self.mu_s:
            raise ValueError(f"Friction.mu_d = {self.mu_d} exceeds mu_s = {self.mu_s}: the "
                             "dynamic coefficient cannot be above the static one")
        object.__setattr__(self, "tags", as_tags(self.tags, "Friction.tags"))


@dataclass(frozen=True)
class RotationalFriction(Friction):
    """:class:`Friction` between rotational particles (ESyS RotFriction, lsm-physics.md
    1.5): the shear spring follows the relative motion of the two material points at the
    contact point ``x_c = x_i + R_i/(R_i + R_j) d``, i.e. translation plus the rotation of
    each particle (``phi x lever``, from the change of its quaternion since the last
    committed step), and the tangential force exerts the torques ``l_i x F_t`` and
    ``l_j x (-F_t)``. Sliding moves the contact points apart (spring, Coulomb limit,
    dissipation); pure rolling moves them together and exerts nothing (no rolling
    resistance). Needs rotational particles (``lattice.add_rotation``) and
    ``ase_lsm.md.RotationalVerlet``. Parameters as :class:`Friction`.
    """
    rotational: ClassVar[bool] = True
