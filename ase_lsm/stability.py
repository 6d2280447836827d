"""Stable time steps: the provable Gershgorin bound and the exact linear limit.

Velocity Verlet is stable for linear springs iff ``omega_max dt < 2`` where
``omega_max^2`` is the largest eigenvalue of ``M^-1/2 K M^-1/2`` (K: the Hessian of the
elastic energy). ``LatticeSolid.critical_timestep`` returns the Gershgorin bound
(provable, 1.4-2x conservative); :func:`exact_critical_timestep` computes
``omega_max`` of the current configuration with a sparse Lanczos solver (exact for the
current bonds and contacts; a new contact can only add stiffness, lowering the limit).
Reference values (lsm-physics.md 2.4): 0.8165 sqrt(m/k) for the periodic 2D triangular
lattice, 0.7071 sqrt(m/k) for FCC.
"""
import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import eigsh

from .calculator import touching_pairs
from .lattice.particles import RADIUS, DIM
from .state import geometry_of


def _pair_blocks(x, i, j, k, rest, box, per):
    """3x3 Hessian blocks k n n^T + (f / r)(I - n n^T) of central springs."""
    d = x[j] - x[i]
    for ax in range(3):
        if per[ax]:
            d[:, ax] -= box[ax] * np.rint(d[:, ax] / box[ax])
    r = np.linalg.norm(d, axis=1)
    n = d / r[:, None]
    f_over_r = k * (r - rest) / r
    nn = n[:, :, None] * n[:, None, :]
    eye = np.eye(3)[None]
    return k[:, None, None] * nn + f_over_r[:, None, None] * (eye - nn)


def hessian(atoms):
    """Sparse (3N, 3N) Hessian of the current bonds and touching contacts."""
    calc = atoms.calc
    calc.get_forces(atoms)
    x = atoms.get_positions()
    n = len(x)
    box, per = geometry_of(atoms)
    ii, jj, blocks = [], [], []
    bonded = set()
    if calc.bonds is not None:
        t = calc.bonds
        ok = t.intact
        ii.append(t.i[ok]); jj.append(t.j[ok])
        blocks.append(_pair_blocks(x, t.i[ok], t.j[ok], t.k[ok], t.r0[ok], box, per))
        bonded = set(zip(np.minimum(t.i[ok], t.j[ok]).tolist(),
                         np.maximum(t.i[ok], t.j[ok]).tolist()))
    if calc.scene.repulsion is not None:
        r = atoms.arrays[RADIUS]
        pairs = touching_pairs(x, r, box, per, 0.0)
        keep = np.array([(a, b) not in bonded for a, b in pairs.tolist()], dtype=bool)
        pairs = pairs[keep] if len(pairs) else pairs
        if len(pairs):
            pi, pj = pairs[:, 0], pairs[:, 1]
            d = np.linalg.norm(x[pj] - x[pi], axis=1)
            touching = d < r[pi] + r[pj]
            pi, pj = pi[touching], pj[touching]
            krep = np.full(len(pi), calc.scene.repulsion.k)
            ii.append(pi); jj.append(pj)
            blocks.append(_pair_blocks(x, pi, pj, krep, r[pi] + r[pj], box, per))
    if not ii:
        return sp.csr_matrix((3 * n, 3 * n))
    i = np.concatenate(ii); j = np.concatenate(jj); B = np.concatenate(blocks)
    a3 = np.arange(3)
    rows, cols, vals = [], [], []
    for (p, q, s) in ((i, i, 1.0), (j, j, 1.0), (i, j, -1.0), (j, i, -1.0)):
        rows.append((3 * p[:, None, None] + a3[None, :, None]).repeat(3, 2).ravel())
        cols.append((3 * q[:, None, None] + a3[None, None, :]).repeat(3, 1).ravel())
        vals.append((s * B).ravel())
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows),
                                                 np.concatenate(cols))),
                         shape=(3 * n, 3 * n))


def exact_critical_timestep(atoms):
    """2 / omega_max of the current configuration (sparse Lanczos, ARPACK)."""
    H = hessian(atoms)
    m = np.repeat(atoms.get_masses(), 3)
    if atoms.info.get(DIM, 3) == 2:
        keep = np.ones(len(m), dtype=bool)
        keep[2::3] = False
        H = H[keep][:, keep]
        m = m[keep]
    if H.nnz == 0:
        return np.inf
    s = sp.diags(1.0 / np.sqrt(m))
    A = s @ H @ s
    if A.shape[0] <= 200:
        w = np.linalg.eigvalsh(A.toarray()).max()
    else:
        w = eigsh(A, k=1, which="LA", return_eigenvectors=False, tol=1e-10)[0]
    return 2.0 / np.sqrt(w) if w > 0 else np.inf
