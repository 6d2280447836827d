"""Damping, applied by the integrator (``ase_lsm.md.LSMVerlet``) once per step.

``ViscousDamping`` (ESyS LinDamping): ``dp/dt = -nu p``, integrated exactly,
``p <- p exp(-nu dt)`` after each step: unconditionally stable and independent of units
(ESyS switches to an explicit update below |v| = 1e-3 and is unstable for nu dt > 2
there; lsm-physics.md 1.7, 5.13). ``LocalDamping`` (Cundall non-viscous, ESyS
LocalDampingPrms): each kick uses ``F - alpha |F| sign(v)`` per component, for
quasi-static loading. The kinetic energy each removes is added to the dissipated
energy. A scene with damping must be run by LSMVerlet: plain ASE dynamics cannot
apply it (the calculator raises rather than silently ignore it).
"""
from dataclasses import dataclass
from typing import ClassVar, Optional


from .base import Effect, positive
from .selection import as_tags


@dataclass(frozen=True)
class ViscousDamping(Effect):
    """Viscous damping of particle velocities, rate ``nu`` [1 / time]."""
    nu: float
    tags: Optional[tuple] = None
    kind: ClassVar[str] = "integrator"
    #: how the integrator applies it: after the step, p <- p exp(-nu dt)
    mode: ClassVar[str] = "viscous"

    def __post_init__(self):
        object.__setattr__(self, "nu", positive("ViscousDamping.nu", self.nu))
        object.__setattr__(self, "tags", as_tags(self.tags, "ViscousDamping.tags"))

    @classmethod
    def example(cls):
        return _example(cls(nu=0.1))


@dataclass(frozen=True)
class LocalDamping(Effect):
    """Local non-viscous damping, ``0 < alpha < 1`` [1] (0.7 is the usual PFC value)."""
    alpha: float
    tags: Optional[tuple] = None
    kind: ClassVar[str] = "integrator"
    #: how the integrator applies it: inside both kicks, F - alpha |F| sign(v)
    mode: ClassVar[str] = "local"

    def __post_init__(self):
        a = positive("LocalDamping.alpha", self.alpha)
        if a >= 1.0:
            raise ValueError(f"LocalDamping.alpha must be below 1, got {a}")
        object.__setattr__(self, "alpha", a)
        object.__setattr__(self, "tags", as_tags(self.tags, "LocalDamping.tags"))

    @classmethod
    def example(cls):
        return _example(cls(alpha=0.7))


def _example(effect):
    from .examples import example_block
    return example_block(), [effect]

