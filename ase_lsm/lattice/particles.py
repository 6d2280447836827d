"""Turn arrays of centres, radii and masses into an ``ase.Atoms`` the calculator reads.

Per-particle data the lattice solid model needs beyond ASE's standard arrays lives in
``atoms.arrays`` so that it travels with the particles (copies, slicing, MPI migration):

``radius``  float64 (N,)  particle radius [length]
``lsm_id``  int64 (N,)    stable global particle id, 0..N-1 at creation
``lsm_quat``  float64 (N, 4)  orientation, unit quaternion (w, x, y, z) mapping body to
                             world frame (rotational particles only, :func:`add_rotation`)
``lsm_omega`` float64 (N, 3)  angular velocity in the world frame [1 / time]
                             (rotational particles only; in 2D only the z component)

``atoms.info["lsm_dim"]`` is 2 for a planar (xy) model and 3 otherwise; in 2D the
calculator zeroes z forces so motion stays exactly in the plane.
"""
import numpy as np
from ase import Atoms
from ase.data import atomic_numbers

ID = "lsm_id"
RADIUS = "radius"
DIM = "lsm_dim"
QUAT = "lsm_quat"
OMEGA = "lsm_omega"

#: moment of inertia factor c in I = c m R^2: solid sphere in 3D; in 2D a disc
#: (cylinder about its axis), as ESyS-Particle's RotSphere in 2D (lsm-physics.md 2.3), so
#: that 2D results compare with ESyS (rolling: t = v0 / (3 mu g), v = 2 v0 / 3)
INERTIA_FACTOR = {3: 0.4, 2: 0.5}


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
    if symbol not in atomic_numbers:
        raise ValueError(f"symbol must be a chemical symbol (a label ASE needs), "
                         f"got {symbol!r}")
    # numbers, not a symbol string: ASE parses an N-character formula in Python,
    # which dominated the build of large lattices (issue 12)
    atoms = Atoms(numbers=np.full(n, atomic_numbers[symbol], dtype=np.int64),
                  positions=positions, cell=cell, pbc=pbc)
    atoms.set_masses(masses)
    # set_array copies its argument: hand over the arrays instead (no extra copy)
    atoms.arrays[RADIUS] = radii
    atoms.arrays[ID] = np.arange(n, dtype=np.int64)
    atoms.info[DIM] = dim
    return atoms


def add_rotation(atoms, omega=None, quat=None):
    """Make the particles of ``atoms`` rotational (in place) and return ``atoms``.

    Sets ``atoms.arrays["lsm_quat"]`` (identity, or ``quat`` normalised) and
    ``atoms.arrays["lsm_omega"]`` (zero, or ``omega``) [1 / time, world frame]. The
    moment of inertia is not stored: it follows from mass and radius
    (:func:`moment_of_inertia`). In 2D (``atoms.info["lsm_dim"] == 2``) only the z
    component of omega is kept.
    """
    n = len(atoms)
    q = np.zeros((n, 4))
    q[:, 0] = 1.0
    if quat is not None:
        q[:] = np.broadcast_to(np.asarray(quat, dtype=float), (n, 4))
        norm = np.linalg.norm(q, axis=1)
        if not np.all(norm > 0) or not np.all(np.isfinite(norm)):
            raise ValueError("quat must hold non-zero finite quaternions (w, x, y, z)")
        q /= norm[:, None]
    w = np.zeros((n, 3))
    if omega is not None:
        w[:] = np.broadcast_to(np.asarray(omega, dtype=float), (n, 3))
        if not np.all(np.isfinite(w)):
            raise ValueError("omega contains NaN or inf")
    if int(atoms.info.get(DIM, 3)) == 2:
        w[:, :2] = 0.0
        if np.any(q[:, 1:3] != 0.0):
            raise ValueError("a 2D model rotates about z only: quat must be "
                             "(cos a/2, 0, 0, sin a/2)")
    atoms.set_array(QUAT, q)
    atoms.set_array(OMEGA, w)
    return atoms


def moment_of_inertia(atoms):
    """I = c m R^2 per particle [mass length^2], c = 2/5 (3D sphere) or 1/2 (2D disc)."""
    c = INERTIA_FACTOR[int(atoms.info.get(DIM, 3))]
    return c * atoms.get_masses() * atoms.arrays[RADIUS] ** 2
