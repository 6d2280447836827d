"""Sample builders: regular lattices and polydisperse random packings."""
from .particles import make_particles, ID, RADIUS, DIM
from .regular import triangular, fcc
from .random_pack import random_packing

__all__ = ["make_particles", "triangular", "fcc", "random_packing", "ID", "RADIUS", "DIM"]
