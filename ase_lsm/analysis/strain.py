"""Displacement and strain fields relative to a reference frame.

The strain of particle i is the Green-Lagrange strain of the deformation gradient that
best maps its bond vectors at the reference onto the current ones (least squares over
its bonded neighbours; Falk & Langer 1998, Zimmerman et al. 2009):

.. math::  F_i = \\Big(\\sum_j \\mathbf d_{ij} \\mathbf D_{ij}^T\\Big)
                 \\Big(\\sum_j \\mathbf D_{ij} \\mathbf D_{ij}^T\\Big)^{-1},
           \\qquad E_i = \\tfrac12 (F_i^T F_i - I)

with :math:`\\mathbf D_{ij}` the reference and :math:`\\mathbf d_{ij}` the current
bond vector (minimum image). All bonds of the reference topology are used, broken or not
(they span the neighbourhood); in 2D only the xy block is solved and E_zz = 0.

Particles with fewer than ``dim`` non-collinear bonded neighbours (surface or isolated
grains of a random packing, a chain) have no defined deformation gradient: their
strain is NaN, never a number made up. :class:`Displacement` marks the others in
``results.valid``, reports how many are undefined (``results.n_undefined``, and a
``RuntimeWarning`` naming the count), and its means (``mean_volumetric``,
``mean_shear``) are over the valid particles only.
"""
import warnings

import numpy as np
from MDAnalysis.analysis.base import AnalysisBase

from ._common import lsm_of, minimum_image, plane_of


def deformation_gradient(X, x, bonds, dim=3):
    """Per-particle least-squares deformation gradient.

    Parameters
    ----------
    X, x : (N, 3) float
        Reference and current positions [length].
    bonds : (B, 2) int
        Atom index pairs.
    dim : 2 or 3

    Returns
    -------
    (N, 3, 3) float64 F (identity z row/column in 2D); NaN where singular.
    """
    return _gradient(x[bonds[:, 1]] - x[bonds[:, 0]], X[bonds[:, 1]] - X[bonds[:, 0]],
                     bonds, len(X), dim)


def _gradient(d, D, bonds, n, dim):
    A = np.zeros((n, 3, 3))
    Bm = np.zeros((n, 3, 3))
    outer_a = d[:, :, None] * D[:, None, :]
    outer_b = D[:, :, None] * D[:, None, :]
    for col in (0, 1):
        np.add.at(A, bonds[:, col], outer_a)
        np.add.at(Bm, bonds[:, col], outer_b)
    F = np.full((n, 3, 3), np.nan)
    s = slice(0, dim)
    Bs = Bm[:, s, s]
    det = np.linalg.det(Bs)
    scale = np.einsum("nii->n", Bs) ** dim
    ok = np.abs(det) > 1e-10 * np.maximum(scale, 1e-300)
    F[ok] = np.eye(3)
    F[ok, s, s] = A[ok, s, s] @ np.linalg.inv(Bs[ok])
    return F


def green_strain(F):
    """Green-Lagrange strain E = (F^T F - I) / 2, shape (..., 3, 3)."""
    return 0.5 * (np.swapaxes(F, -1, -2) @ F - np.eye(3))


class Displacement(AnalysisBase):
    """Displacement and strain of every particle relative to a reference frame.

    Parameters
    ----------
    universe : MDAnalysis.Universe from :func:`ase_lsm.analysis.universe`
    reference : int
        Frame index of the reference configuration.
    strain : bool
        Also compute the per-particle Green-Lagrange strain invariants.
    tensor : bool
        Keep the full strain tensors (9 floats per particle and frame: 4.7 MB per
        frame of 65k particles), not only the invariants.

    Results
    -------
    times : (F,)
    displacement : (F, N, 3) float64 [length], minimum image on periodic axes
    volumetric : (F, N) trace of the strain (``strain=True``)
    shear : (F, N) von Mises equivalent strain of the deviatoric part,
        sqrt(2/3 e':e') with e' = E - tr(E)/dim I (in-plane in 2D)
    strain : (F, N, 3, 3) float64 [1] (``tensor=True``)
    valid : (N,) bool
        Particles whose strain is defined (at least ``dim`` non-collinear bonded
        neighbours in the reference topology; the same in every frame); the others
        hold NaN in ``volumetric``, ``shear`` and ``strain``.
    n_undefined : int
        Number of particles with NaN strain (a ``RuntimeWarning`` says so).
    mean_volumetric, mean_shear : (F,) means over the valid particles
    """

    def __init__(self, universe, reference=0, strain=True, tensor=False, **kwargs):
        super().__init__(universe.trajectory, **kwargs)
        self.u = universe
        self.lsm = lsm_of(universe)
        self.reference = int(reference)
        self.do_strain = bool(strain)
        self.tensor = bool(tensor)

    def _prepare(self):
        traj = self.u.trajectory
        here = traj.ts.frame
        self._X = traj[self.reference].positions.astype(np.float64)
        traj[here]
        n = len(self._X)
        self.results.times = np.zeros(self.n_frames)
        self.results.displacement = np.zeros((self.n_frames, n, 3))
        if self.do_strain:
            self.results.volumetric = np.zeros((self.n_frames, n))
            self.results.shear = np.zeros((self.n_frames, n))
            if self.tensor:
                self.results.strain = np.zeros((self.n_frames, n, 3, 3))
            b = self.lsm.bonds
            self._D = self._X[b[:, 1]] - self._X[b[:, 0]]
            D = minimum_image(self._D.copy(), traj.ts, self.lsm.pbc)
            F0 = _gradient(D, D, b, n, self.lsm.dim)
            self.results.valid = np.isfinite(F0[:, 0, 0])
            self.results.n_undefined = int(np.count_nonzero(~self.results.valid))

    def _single_frame(self):
        k = self._frame_index
        x = self._ts.positions.astype(np.float64)
        self.results.times[k] = self._ts.time
        self.results.displacement[k] = minimum_image(x - self._X, self._ts,
                                                     self.lsm.pbc)
        if self.do_strain:
            b = self.lsm.bonds
            d = minimum_image(x[b[:, 1]] - x[b[:, 0]], self._ts, self.lsm.pbc)
            D = minimum_image(self._D.copy(), self._ts, self.lsm.pbc)
            F = _gradient(d, D, b, len(x), self.lsm.dim)
            E = green_strain(F)
            vol, shear = strain_invariants(E, self.lsm.dim)
            self.results.volumetric[k] = vol
            self.results.shear[k] = shear
            if self.tensor:
                self.results.strain[k] = E


    def _conclude(self):
        if not self.do_strain:
            return
        r = self.results
        ok = r.valid
        r.mean_volumetric = (r.volumetric[:, ok].mean(axis=1) if ok.any()
                             else np.full(self.n_frames, np.nan))
        r.mean_shear = (r.shear[:, ok].mean(axis=1) if ok.any()
                        else np.full(self.n_frames, np.nan))
        if r.n_undefined:
            warnings.warn(f"Displacement: {r.n_undefined} of {len(ok)} particles have "
                          f"fewer than {self.lsm.dim} non-collinear bonded neighbours; "
                          "their strain is NaN (results.valid marks the others, "
                          "results.mean_shear / mean_volumetric average over them)",
                          RuntimeWarning, stacklevel=2)

    def plot(self, frame=-1, quantity="shear", plane=None, ax=None, s=4,
             cmap="magma"):
        """Map of a per-particle strain quantity at an analysed frame.

        ``quantity``: ``"shear"`` or ``"volumetric"``; ``plane`` as
        :meth:`BrokenBonds.plot` (default: xy in 2D, the loading plane in 3D).
        Particles with undefined strain are drawn grey. Returns the Axes.
        """
        from .plots import plot_strain_map
        if not self.do_strain:
            raise ValueError("Displacement.plot needs strain=True")
        if quantity not in ("shear", "volumetric"):
            raise ValueError(f"quantity must be 'shear' or 'volumetric', got "
                             f"{quantity!r}")
        axes = plane_of(self.u, plane)
        k = range(self.n_frames)[frame]
        x = self._X + self.results.displacement[k]
        label = ("von Mises shear strain" if quantity == "shear"
                 else "volumetric strain")
        return plot_strain_map(x, self.results[quantity][k], axes=axes, ax=ax, s=s,
                               cmap=cmap, label=label)


def strain_invariants(E, dim=3):
    """(trace, von Mises equivalent strain) of strain tensors (..., 3, 3).

    Only the leading ``dim`` x ``dim`` block is used (in-plane in 2D).
    """
    Es = E[..., :dim, :dim]
    tr = np.einsum("...ii->...", Es)
    dev = Es - tr[..., None, None] / dim * np.eye(dim)
    return tr, np.sqrt(2.0 / 3.0 * np.einsum("...ij,...ij->...", dev, dev))
