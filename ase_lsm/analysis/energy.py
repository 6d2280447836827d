"""Kinetic energy over time and slip events (bursts of kinetic energy, stick-slip)."""
import numpy as np
from MDAnalysis.analysis.base import AnalysisBase

_trapz = getattr(np, "trapezoid", None) or np.trapz


class KineticEnergy(AnalysisBase):
    """Total kinetic energy per frame, 1/2 sum m v^2, optionally of a selection.

    Parameters
    ----------
    atomgroup : MDAnalysis.AtomGroup (``u.atoms`` or a selection)

    Results
    -------
    times : (F,) float
    kinetic_energy : (F,) float64 [energy] from the stored (float32) velocities
    """

    def __init__(self, atomgroup, **kwargs):
        super().__init__(atomgroup.universe.trajectory, **kwargs)
        self.ag = atomgroup

    def _prepare(self):
        self.results.times = np.zeros(self.n_frames)
        self.results.kinetic_energy = np.zeros(self.n_frames)
        self._m = self.ag.masses.astype(np.float64)

    def _single_frame(self):
        v = self.ag.velocities.astype(np.float64)
        self.results.times[self._frame_index] = self._ts.time
        self.results.kinetic_energy[self._frame_index] = 0.5 * np.sum(
            self._m[:, None] * v * v)

    def slip_events(self, threshold=None, min_gap=1):
        """:func:`slip_events` of this run's kinetic energy."""
        return slip_events(self.results.times, self.results.kinetic_energy,
                           threshold=threshold, min_gap=min_gap)

    def plot(self, ax=None, threshold=None):
        from .plots import plot_kinetic_energy
        return plot_kinetic_energy(self, ax=ax, threshold=threshold)


def slip_events(times, signal, threshold=None, min_gap=1):
    """Intervals where ``signal`` exceeds ``threshold``: the slip events of a run.

    Parameters
    ----------
    times : (F,) float
    signal : (F,) float
        Kinetic energy (or slip rate) per frame.
    threshold : float, optional
        Default: median + 5 x the median absolute deviation of ``signal`` (robust to the
        events themselves).
    min_gap : int
        Events separated by fewer than ``min_gap`` frames below threshold are merged.

    Returns
    -------
    dict of arrays, one entry per event: ``start``, ``end`` (frame indices, inclusive),
    ``t_start``, ``t_end``, ``t_peak``, ``peak`` (max of the signal), ``size`` (integral
    of signal - threshold over the event, trapezoidal), and ``threshold`` (float).
    """
    t = np.asarray(times, dtype=float)
    s = np.asarray(signal, dtype=float)
    if threshold is None:
        med = np.median(s)
        threshold = med + 5.0 * np.median(np.abs(s - med))
    above = s > threshold
    starts, ends = [], []
    k = 0
    n = len(s)
    while k < n:
        if above[k]:
            a = k
            while k < n and above[k]:
                k += 1
            b = k - 1
            if starts and a - ends[-1] - 1 < min_gap:
                ends[-1] = b
            else:
                starts.append(a)
                ends.append(b)
        else:
            k += 1
    out = {"start": np.array(starts, dtype=np.int64),
           "end": np.array(ends, dtype=np.int64), "threshold": float(threshold)}
    peak, t_peak, size = [], [], []
    for a, b in zip(starts, ends):
        seg = s[a:b + 1]
        m = a + int(np.argmax(seg))
        peak.append(s[m])
        t_peak.append(t[m])
        size.append(_trapz(seg - threshold, t[a:b + 1]) if b > a else 0.0)
    out["t_start"] = t[out["start"]] if starts else np.zeros(0)
    out["t_end"] = t[out["end"]] if starts else np.zeros(0)
    out["t_peak"] = np.array(t_peak)
    out["peak"] = np.array(peak)
    out["size"] = np.array(size)
    return out
