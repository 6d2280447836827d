"""Sample builders: regular lattices and polydisperse random packings."""
from .particles import (make_particles, add_rotation, moment_of_inertia, ID,
                        RADIUS, DIM, QUAT, OMEGA)
from .regular import triangular, fcc
from .random_pack import random_packing
from .order import spatial_order, spatially_sorted

__all__ = ["make_particles", "add_rotation", "moment_of_inertia", "triangular", "fcc",
           "random_packing", "spatial_order", "spatially_sorted", "ID", "RADIUS",
           "DIM", "QUAT", "OMEGA"]
