"""Dynamics: ASE-compatible integrators that commit the calculator's state once per step."""
from .verlet import LSMVerlet, RotationalVerlet

__all__ = ["LSMVerlet", "RotationalVerlet"]
