"""Regular lattices: the paper's 2D triangular lattice and the 3D FCC lattice.

Both are returned with nearest-neighbour distance ``spacing`` and touching particles
(radius = spacing / 2), so the default bond search bonds exactly the nearest neighbours.
"""
import numpy as np

from ..state.memory import refuse_huge
from .particles import make_particles

#: bytes per particle a lattice build peaks at (measured with tracemalloc: positions
#: built here plus the ase.Atoms arrays; docs/benchmarks.md), used to refuse sizes the
#: machine cannot hold before allocating anything
BUILD_BYTES_PER_PARTICLE = 120


def _refuse_huge(n, what, shape):
    refuse_huge(n * BUILD_BYTES_PER_PARTICLE,
                f"a {what} lattice of {n:,} particles ({shape})",
                "build fewer particles (or on a machine with more memory)")


def triangular(nx, ny, spacing=1.0, mass=1.0, pbc=False):
    """2D triangular (hexagonal close packed) lattice in the xy plane, z = 0.

    Rows along x with spacing ``spacing``; every other row is shifted by half a spacing;
    rows are ``spacing * sqrt(3)/2`` apart. Each interior particle has 6 neighbours.

    Parameters
    ----------
    nx, ny : int
        Particles per row and number of rows. For ``pbc=True`` ny must be even.
    spacing : float [length]
        Nearest-neighbour distance (the paper's r0 in the wave-speed formula).
    mass : float [mass]
    pbc : bool
        Periodic in x and y (the cell is then exactly the lattice period).

    Returns
    -------
    ase.Atoms with arrays ``radius`` (= spacing/2) and ``lsm_id``; info["lsm_dim"] = 2.
    """
    nx, ny = int(nx), int(ny)
    if nx < 1 or ny < 1:
        raise ValueError(f"nx and ny must be >= 1, got {nx}, {ny}")
    if pbc and ny % 2:
        raise ValueError("a periodic triangular lattice needs an even ny")
    h = spacing * np.sqrt(3.0) / 2.0
    _refuse_huge(nx * ny, "triangular", f"nx x ny = {nx} x {ny}")
    # written row by row into one (N, 3) array (no meshgrid temporaries: 1e7
    # particles stay below ~100 B each); the same float operations as
    # x = (ix + 0.5 (iy % 2)) spacing, y = iy h, so the positions are unchanged
    pos = np.zeros((nx * ny, 3))
    ix = np.arange(nx)
    x_even = ix * spacing
    x_odd = (ix + 0.5) * spacing
    xy = pos.reshape(ny, nx, 3)         # a view: rows of the lattice
    xy[0::2, :, 0] = x_even
    xy[1::2, :, 0] = x_odd
    xy[:, :, 1] = (np.arange(ny) * h)[:, None]
    cell = [nx * spacing, ny * h, spacing]
    if pbc:
        pos[:, :2] += [0.25 * spacing, 0.5 * h]   # keep centres off the cell faces
    return make_particles(pos, spacing / 2.0, mass, cell=cell,
                          pbc=(pbc, pbc, False), dim=2)


def fcc(nx, ny, nz, spacing=1.0, mass=1.0, pbc=False):
    """3D face-centred cubic lattice of ``nx * ny * nz`` cubic unit cells (4 sites each).

    ``spacing`` is the nearest-neighbour distance; the cubic lattice constant is
    ``sqrt(2) * spacing``. Each interior particle has 12 neighbours.
    """
    nx, ny, nz = int(nx), int(ny), int(nz)
    if min(nx, ny, nz) < 1:
        raise ValueError(f"nx, ny, nz must be >= 1, got {nx}, {ny}, {nz}")
    a = np.sqrt(2.0) * spacing
    _refuse_huge(4 * nx * ny * nz, "fcc", f"4 x {nx} x {ny} x {nz}")
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    # pos[((ix ny + iy) nz + iz) 4 + s] = ((ix, iy, iz) + basis[s]) a + a / 4, filled
    # axis by axis in place (no (N, 3) integer grid; same float operations)
    pos = np.empty((nx, ny, nz, 4, 3))
    for d, m in enumerate((nx, ny, nz)):
        g = np.arange(m, dtype=float)
        shape = [1, 1, 1, 4]
        shape[d] = m
        pos[..., d] = ((g[:, None] + basis[None, :, d]) * a).reshape(shape)
    pos = pos.reshape(-1, 3)
    pos += 0.25 * a     # centres off the cell faces
    return make_particles(pos, spacing / 2.0, mass, cell=[nx * a, ny * a, nz * a],
                          pbc=pbc, dim=3)
