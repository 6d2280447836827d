"""Regular lattices: the paper's 2D triangular lattice and the 3D FCC lattice.

Both are returned with nearest-neighbour distance ``spacing`` and touching particles
(radius = spacing / 2), so the default bond search bonds exactly the nearest neighbours.
"""
import numpy as np

from .particles import make_particles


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
    iy, ix = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
    x = (ix + 0.5 * (iy % 2)) * spacing
    y = iy * h
    pos = np.zeros((nx * ny, 3))
    pos[:, 0] = x.ravel()
    pos[:, 1] = y.ravel()
    if pbc:
        cell = [nx * spacing, ny * h, spacing]
        pos[:, :2] += [0.25 * spacing, 0.5 * h]   # keep centres off the cell faces
    else:
        cell = [nx * spacing, ny * h, spacing]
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
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz),
                             indexing="ij"), axis=-1).reshape(-1, 1, 3)
    pos = ((g + basis[None]) * a).reshape(-1, 3)
    pos += 0.25 * a     # centres off the cell faces
    return make_particles(pos, spacing / 2.0, mass, cell=[nx * a, ny * a, nz * a],
                          pbc=pbc, dim=3)
