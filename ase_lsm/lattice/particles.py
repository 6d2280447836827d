"""Turn arrays of centres, radii and masses into an ``ase.Atoms`` the calculator reads.

Per-particle data the lattice solid model needs beyond ASE's standard arrays lives in
``atoms.arrays`` so that it travels with the particles (copies, slicing, MPI migration):

``radius``  float64 (N,)  particle radius [length]
``lsm_id``  int64 (N,)    stable global particle id, 0..N-1 at creation

``atoms.info["lsm_dim"]`` is 2 for a planar (xy) model and 3 otherwise; in 2D the
calculator zeroes z forces so motion stays exactly in the plane.
"""
import numpy as np
from ase import Atoms

ID = "lsm_id"
RADIUS = "radius"
DIM = "lsm_dim"


def make_particles(positions, radii, masses, cell=None, pbc=False, dim=3,
                   symbol="H"):
    """Build an ``ase.Atoms`` of LSM particles.

    Parameters
    ----------
    positions : (N, 3) array_like [length]
    radii : float or (N,) array_like [length], > 0
    masses : float or (N,) array_like [mass], > 0
    cell : (3, 3) or (3,) array_like, optional
    pbc : bool or 3 bools
    dim : 2 or 3
    symbol : chemical symbol used only as a label (ASE needs one).
    """
    positions = np.asarray(positions, dtype=float)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {positions.shape}")
    n = len(positions)
    radii = np.broadcast_to(np.asarray(radii, dtype=float), (n,)).copy()
    masses = np.broadcast_to(np.asarray(masses, dtype=float), (n,)).copy()
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {dim!r}")
    if not np.all(np.isfinite(positions)):
        raise ValueError("positions contain NaN or inf")
    if np.any(~(radii > 0)):
        raise ValueError("every radius must be > 0 (got min %r)" % radii.min())
    if np.any(~(masses > 0)):
        raise ValueError("every mass must be > 0 (got min %r); fix particles with "
                         "a constraint instead of a zero mass" % masses.min())
    atoms = Atoms(symbol * n if n else "", positions=positions, cell=cell,
                  pbc=pbc)
    atoms.set_masses(masses)
    atoms.set_array(RADIUS, radii)
    atoms.set_array(ID, np.arange(n, dtype=np.int64))
    atoms.info[DIM] = dim
    return atoms
