"""Kinetic energy and slip events; wave arrival picks on a known travelling pulse."""
import numpy as np
import pytest
from ase import Atoms

from ase_lsm.analysis import (KineticEnergy, WaveArrivals, slip_events, to_universe,
                              universe)
from ase_lsm.io import H5MDWriter


def test_kinetic_energy_matches_the_run(lattice_run, tmp_path):
    atoms, dyn = lattice_run()
    ref = []
    w = H5MDWriter(tmp_path / "r.h5md", atoms, dyn=dyn)
    dyn.attach(w, interval=5)
    dyn.attach(lambda: ref.append(atoms.get_kinetic_energy()), interval=5)
    dyn.run(30)
    w.close()
    ke = KineticEnergy(universe(tmp_path / "r.h5md").atoms).run()
    # from float32 velocities: relative error ~ 1e-7
    assert np.allclose(ke.results.kinetic_energy, ref, rtol=1e-6, atol=0)
    assert ke.results.times[-1] == pytest.approx(3.0)


def test_slip_events_of_a_known_signal():
    # Given a quiet signal (0.1) with two bursts: frames 20-24 (peak 5 at 22)
    # and 60-61 (peak 3), and a one-frame dip inside the first burst
    t = np.arange(100) * 0.5
    s = np.full(100, 0.1)
    s[20:25] = [2, 4, 5, 4, 2]
    s[60:62] = [3, 1]
    ev = slip_events(t, s, threshold=0.5)
    assert ev["start"].tolist() == [20, 60]
    assert ev["end"].tolist() == [24, 61]
    assert ev["t_peak"].tolist() == [11.0, 30.0]
    assert ev["peak"].tolist() == [5.0, 3.0]
    # size: trapezoid of (s - 0.5) over frames 20..24 with dt 0.5
    y = np.array([2, 4, 5, 4, 2]) - 0.5
    assert ev["size"][0] == pytest.approx(0.5 * (y.sum() - 0.5 * (y[0] + y[-1])))
    # default threshold: median 0.1 + 5 MAD (0) = 0.1
    assert slip_events(t, s)["threshold"] == pytest.approx(0.1)
    s2 = s.copy()
    s2[22] = 0.2                 # dip below 0.5 inside the first event
    assert len(slip_events(t, s2, threshold=0.5)["start"]) == 3
    assert len(slip_events(t, s2, threshold=0.5, min_gap=2)["start"]) == 2


def test_wave_picks_recover_the_speed_of_a_travelling_pulse():
    # Given receivers at x = 5, 10, 15, 20 on which a Gaussian pulse
    # u_x = a exp(-(t - t0 - x / c)^2 / b) passes with c = 1.25
    c, a, b, t0 = 1.25, 0.01, 3.0, 4.0
    x = np.array([5.0, 10.0, 15.0, 20.0])
    X = np.zeros((4, 3))
    X[:, 0] = x
    times = np.arange(0, 30, 0.05)
    frames = []
    for t in times:
        at = Atoms("H4", positions=X.copy())
        at.positions[:, 0] += a * np.exp(-(t - t0 - x / c) ** 2 / b)
        at.info["time"] = t
        frames.append(at)
    # the reference frame 0 has a small displacement for the nearest receiver: use
    # a reference of undisplaced positions prepended
    ref = Atoms("H4", positions=X.copy())
    ref.info["time"] = -0.05
    u = to_universe([ref] + frames)
    wa = WaveArrivals(u, [0, 1, 2, 3], component=0, threshold=0.1).run()
    # Then the peak is at t0 + x/c and the onset at that minus sqrt(b ln 10)
    arrive = t0 + x / c
    assert np.allclose(wa.results.peak, arrive, atol=2e-3)
    assert np.allclose(wa.results.onset, arrive - np.sqrt(b * np.log(10)), atol=5e-3)
    assert wa.speed(x) == pytest.approx(c, rel=1e-3)
    assert wa.speed(x, pick="onset") == pytest.approx(c, rel=1e-3)
