"""Dynamics: ASE-compatible integrators that commit the calculator's state once per step."""
from .verlet import LSMVerlet

__all__ = ["LSMVerlet"]
