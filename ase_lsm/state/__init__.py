"""Containers without physics: the bond table and the neighbour list."""
from .bonds import BondTable
from .neighbors import NeighborList, geometry_of

__all__ = ["BondTable", "NeighborList", "geometry_of"]
