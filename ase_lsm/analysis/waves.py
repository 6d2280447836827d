"""Wave arrival picks at receiver particles.

For each receiver the displacement from the reference frame is recorded (one
component, or the magnitude); two picks are made from that trace:

* ``onset``: first time |u| reaches ``threshold`` x its maximum, linearly interpolated
  between frames (first-break picking);
* ``peak``: time of max |u|, refined by a parabola through the three frames around it
  (the convention of :mod:`ase_lsm.verification` and Abe, Place & Mora 2004).

``speed(distance)`` is the least-squares slope of distance against pick time.
"""
import numpy as np
from MDAnalysis.analysis.base import AnalysisBase

from ._common import lsm_of, minimum_image


def peak_time(t, u):
    """Time of max |u|, refined by a parabola through the samples around it."""
    a = np.abs(np.asarray(u, dtype=float))
    i = int(np.argmax(a))
    if 0 < i < len(a) - 1:
        y0, y1, y2 = a[i - 1], a[i], a[i + 1]
        den = y0 - 2 * y1 + y2
        if den != 0:
            h = t[i + 1] - t[i]
            return t[i] + 0.5 * (y0 - y2) / den * h
    return t[i]


def onset_time(t, u, threshold):
    """First time |u| >= threshold * max|u| (linear interpolation); NaN if flat."""
    a = np.abs(np.asarray(u, dtype=float))
    amax = a.max() if len(a) else 0.0
    if not amax > 0:
        return np.nan
    lev = threshold * amax
    k = int(np.argmax(a >= lev))
    if k == 0:
        return t[0]
    return t[k - 1] + (lev - a[k - 1]) / (a[k] - a[k - 1]) * (t[k] - t[k - 1])


class WaveArrivals(AnalysisBase):
    """Traces and arrival picks at receiver particles.

    Parameters
    ----------
    universe : MDAnalysis.Universe
    receivers : array_like of int, or AtomGroup
        Atom indices of the receivers.
    component : 0, 1, 2 or None
        Displacement component to record (None: magnitude).
    threshold : float
        Fraction of the trace maximum for the onset pick.
    reference : int
        Frame of the undisturbed positions.

    Results
    -------
    times : (F,)
    traces : (R, F) float64 displacement [length]
    onset, peak : (R,) pick times [time]
    """

    def __init__(self, universe, receivers, component=0, threshold=0.1,
                 reference=0, **kwargs):
        super().__init__(universe.trajectory, **kwargs)
        self.u = universe
        self.lsm = lsm_of(universe)
        idx = getattr(receivers, "indices", receivers)
        self.receivers = np.asarray(idx, dtype=np.int64)
        self.component = component
        self.threshold = float(threshold)
        self.reference = int(reference)

    def _prepare(self):
        traj = self.u.trajectory
        here = traj.ts.frame
        self._X = traj[self.reference].positions[self.receivers].astype(np.float64)
        traj[here]
        self.results.times = np.zeros(self.n_frames)
        self.results.traces = np.zeros((len(self.receivers), self.n_frames))

    def _single_frame(self):
        x = self._ts.positions[self.receivers].astype(np.float64)
        d = minimum_image(x - self._X, self._ts, self.lsm.pbc)
        k = self._frame_index
        self.results.times[k] = self._ts.time
        self.results.traces[:, k] = (np.linalg.norm(d, axis=1) if self.component is None
                                     else d[:, self.component])

    def _conclude(self):
        t = self.results.times
        tr = self.results.traces
        self.results.onset = np.array([onset_time(t, u, self.threshold) for u in tr])
        self.results.peak = np.array([peak_time(t, u) for u in tr])

    def speed(self, distance, pick="peak"):
        """Least-squares slope of ``distance`` (R,) against the picks [length/time]."""
        tp = np.asarray(self.results[pick], dtype=float)
        return float(np.polyfit(tp, np.asarray(distance, dtype=float), 1)[0])

    def plot(self, ax=None, distance=None):
        from .plots import plot_traces
        return plot_traces(self, ax=ax, distance=distance)
