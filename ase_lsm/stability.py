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

from .kernels.stiffness import pair_load
from .lattice.particles import DIM
from .state import geometry_of


def gershgorin_load(springs, m, inertia=None, pairs=None, radius=None):
    """Gershgorin row sums of the mass-weighted stiffness matrix, per row of ``m``.

    ``springs``: the effects' :class:`~ase_lsm.effects.base.Springs`; ``m`` masses
    of the rows they index (MPI: local + ghost rows); ``inertia`` moments of inertia
    (rotational scenes: translational and rotational rows, the larger per particle),
    ``pairs`` the pair list (dict ``pi, pj, npairs, pb, radius``; ``pb``: pair row ->
    bond row, -1 unbonded) the contact springs refer to; ``radius`` the rows' radii
    (lever arms of springs that give none). A bonded pair counts as its bond or the
    contact it becomes on breaking, whichever is stiffer; every other pair-list row
    as a potential contact.

    Translational: omega_max^2 <= max_i sum_j k_ij (1/m_i + 1/sqrt(m_i m_j)).
    Rotational (lsm-physics.md 2.4): each spring couples (u_i, u_j, theta_i,
    theta_j) through a normal spring kn (c = [1, -1, 0, 0]), a shear spring ks on the
    contact-point displacement (c = [1, -1, l_i, l_j], lever arms l) and bending /
    twist springs kbt (c = [0, 0, 1, -1]); a rank-one term k c c^T adds
    k |c_a| sum_b |c_b| to row a of M^-1/2 K M^-1/2.
    """
    n = len(m)
    contact = [s for s in springs if s.kind == "contact"]
    pairwise = [s for s in springs if s.kind == "pairwise"]
    sites = [s for s in springs if s.kind == "particle"]
    if pairs is None:
        contact = []
    if inertia is None:
        return _translational(n, m, contact, pairwise, sites, pairs)
    return _rotational(n, m, inertia, contact, pairwise, sites, pairs, radius)


def _contact_rows(contact, p, normal_only):
    """Per pair row: summed stiffness of the laws governing it."""
    kn = np.zeros(p)
    ks = np.zeros(p)
    for s in contact:
        mask = s.i[:p]
        if normal_only:
            kn += np.maximum(s.kn, s.ks) * mask
        else:
            kn += s.kn * mask
            ks += s.ks * mask
    return kn, ks


def _translational(n, m, contact, pairwise, sites, pairs):
    load = np.zeros(n)
    ii, jj, kk = [], [], []
    k_contact = max([float(np.max(np.maximum(s.kn, s.ks), initial=0.0)) for s in contact],
                    default=0.0)
    no_rows = np.zeros(0, dtype=np.bool_)
    for s in sites:
        np.add.at(load, s.i, s.kn / m[s.i])
    for s in pairwise:
        # the bond, or its contact, whichever is stiffer (in place: no temporaries
        # of the size of the bond table; a stiffness held as one value stays one)
        kn = np.broadcast_to(np.asarray(s.kn, dtype=float), np.shape(s.i))
        pair_load(s.i, s.j, kn, k_contact,
                  no_rows if s.rows is None else s.rows, m, load)
    if contact:
        p = pairs["npairs"]
        kp, _ = _contact_rows(contact, p, True)
        unb = (pairs["pb"][:p] < 0) & (kp > 0)      # a bonded pair is counted above
        ii.append(pairs["pi"][:p][unb]); jj.append(pairs["pj"][:p][unb])
        kk.append(kp[unb])
    if not ii:
        return load
    i = np.concatenate(ii); j = np.concatenate(jj); k = np.concatenate(kk)
    cross = 1.0 / np.sqrt(m[i] * m[j])
    np.add.at(load, i, k * (1.0 / m[i] + cross))
    np.add.at(load, j, k * (1.0 / m[j] + cross))
    return load


def _rotational(n, m, inertia, contact, pairwise, sites, pairs, radius):
    sm = 1.0 / np.sqrt(m)
    si = 1.0 / np.sqrt(inertia)
    lt = np.zeros(n)
    lr = np.zeros(n)
    rows = []      # (i, j, kn, ks, kbt, l_i, l_j)
    k_n = max([float(np.max(s.kn, initial=0.0)) for s in contact], default=0.0)
    k_s = max([float(np.max(s.ks, initial=0.0)) for s in contact], default=0.0)
    for s in pairwise:
        i, j, kn = s.i, s.j, s.kn
        li, lj = s.li, s.lj
        if s.rows is not None:
            i, j = i[s.rows], j[s.rows]
            kn = kn[s.rows] if np.ndim(kn) else kn
            li = li[s.rows] if li is not None and np.ndim(li) else li
            lj = lj[s.rows] if lj is not None and np.ndim(lj) else lj
        rows.append((i, j, np.maximum(kn, k_n), max(s.ks, k_s), s.kbt,
                     radius[i] if li is None else li, radius[j] if lj is None else lj))
    if contact:
        p = pairs["npairs"]
        kn, ks = _contact_rows(contact, p, False)
        unb = (pairs["pb"][:p] < 0) & (kn > 0)
        i, j = pairs["pi"][:p][unb], pairs["pj"][:p][unb]
        r = pairs["radius"]
        rows.append((i, j, kn[unb], ks[unb], 0.0, r[i], r[j]))
    for i, j, kn, ks, kbt, li, lj in rows:
        tot = sm[i] + sm[j] + li * si[i] + lj * si[j]
        np.add.at(lt, i, kn * sm[i] * (sm[i] + sm[j]) + ks * sm[i] * tot)
        np.add.at(lt, j, kn * sm[j] * (sm[i] + sm[j]) + ks * sm[j] * tot)
        np.add.at(lr, i, ks * li * si[i] * tot + kbt * si[i] * (si[i] + si[j]))
        np.add.at(lr, j, ks * lj * si[j] * tot + kbt * si[j] * (si[i] + si[j]))
    for s in sites:
        np.add.at(lt, s.i, s.kn / m[s.i])
    return np.maximum(lt, lr)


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
        blocks.append(_pair_blocks(x, t.i[ok], t.j[ok], t.column("k")[ok], t.r0[ok], box,
                                   per))
        bonded = set(zip(np.minimum(t.i[ok], t.j[ok]).tolist(),
                         np.maximum(t.i[ok], t.j[ok]).tolist()))
    for pi, pj, kn, rest in calc.contact_springs(atoms):
        # touching unbonded pairs with a linear normal law (its normal stiffness)
        keep = np.array([(a, b) not in bonded for a, b in
                         zip(np.minimum(pi, pj).tolist(), np.maximum(pi, pj).tolist())],
                        dtype=bool)
        if keep.any():
            pi, pj, kn, rest = pi[keep], pj[keep], kn[keep], rest[keep]
            ii.append(pi); jj.append(pj)
            blocks.append(_pair_blocks(x, pi, pj, kn, rest, box, per))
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


def numerical_hessian(atoms, h=1e-6):
    """Dense (3N, 3N) Hessian by central differences of the forces (``calc.peek``:
    history frozen, nothing staged or committed); for small scenes and tests."""
    calc = atoms.calc
    x0 = atoms.positions.copy()
    n = len(atoms)
    H = np.zeros((3 * n, 3 * n))
    try:
        for a in range(n):
            for c in range(3):
                for sgn in (1.0, -1.0):
                    x = x0.copy()
                    x[a, c] += sgn * h
                    atoms.positions = x
                    f = calc.peek(atoms, ["forces"])["forces"]
                    H[3 * a + c] -= sgn * f.ravel() / (2 * h)
    finally:
        atoms.positions = x0
    return 0.5 * (H + H.T)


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
