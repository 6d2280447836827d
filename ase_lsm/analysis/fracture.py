"""Broken bonds over time and space: the fracture pattern of a run."""
import numpy as np
from MDAnalysis.analysis.base import AnalysisBase

from ._common import intact_at, lsm_of, minimum_image, plane_of


class BrokenBonds(AnalysisBase):
    """Count broken bonds per frame and locate each break (first frame seen broken).

    Parameters
    ----------
    universe : MDAnalysis.Universe from :func:`ase_lsm.analysis.universe`

    Results
    -------
    times : (F,) float
    n_broken : (F,) int64
        Bonds broken at each analysed frame.
    break_frame : (B,) int64
        Index (into the analysed frames) of the first frame at which each bond is
        broken, -1 if it stays intact.
    break_time : (B,) float
        Time of that frame (NaN if intact).
    midpoint : (B, 3) float64 [length]
        Bond midpoint (minimum image) at that frame (NaN if intact).

    Notes
    -----
    Resolution in time is the frame interval; exact break steps, positions and
    released energies come from :class:`ase_lsm.io.BreakEventLog` (``u.lsm.events``).
    """

    def __init__(self, universe, **kwargs):
        super().__init__(universe.trajectory, **kwargs)
        self.u = universe
        self.lsm = lsm_of(universe)

    def _prepare(self):
        B = len(self.lsm.bonds)
        self.results.times = np.zeros(self.n_frames)
        self.results.n_broken = np.zeros(self.n_frames, dtype=np.int64)
        self.results.break_frame = np.full(B, -1, dtype=np.int64)
        self.results.break_time = np.full(B, np.nan)
        self.results.midpoint = np.full((B, 3), np.nan)

    def _single_frame(self):
        r = self.results
        ok = intact_at(self.u, self._ts)
        r.times[self._frame_index] = self._ts.time
        r.n_broken[self._frame_index] = np.count_nonzero(~ok)
        new = np.flatnonzero(~ok & (r.break_frame < 0))
        if len(new):
            x = self._ts.positions.astype(np.float64)
            i, j = self.lsm.bonds[new, 0], self.lsm.bonds[new, 1]
            d = minimum_image(x[j] - x[i], self._ts, self.lsm.pbc)
            r.midpoint[new] = x[i] + 0.5 * d
            r.break_frame[new] = self._frame_index
            r.break_time[new] = self._ts.time

    def plot(self, ax=None, s=4, cmap="viridis", extent="sample", plane=None):
        """Map of break midpoints coloured by break time, projected on a plane.

        ``plane``: ``"xy"``, ``"xz"``, ``"yz"`` (or an axis pair); default xy in 2D
        and, in 3D, the plane holding the loading axis (vertical: the normal of the
        wall that moved most, else the axis of largest displacement) and the widest
        other axis. ``extent="sample"`` frames the particles of the first frame;
        None the breaks.
        """
        from .plots import plot_fracture
        h, v = plane_of(self.u, plane)
        if isinstance(extent, str) and extent == "sample":
            x = self.u.trajectory[0].positions
            extent = (x[:, h].min(), x[:, h].max(), x[:, v].min(), x[:, v].max())
        return plot_fracture(self.results, ax=ax, s=s, cmap=cmap, extent=extent,
                             axes=(h, v))
