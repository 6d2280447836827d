"""Sample builders: regular lattices and polydisperse random packings."""
from .particles import make_particles, ID, RADIUS, DIM
from .regular import triangular, fcc

__all__ = ["make_particles", "triangular", "fcc", "ID", "RADIUS", "DIM"]
