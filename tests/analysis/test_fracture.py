"""BrokenBonds: counts per frame and where/when each bond broke."""
import h5py
import numpy as np

from ase_lsm.analysis import BrokenBonds, universe
from ase_lsm.io import H5MDWriter


def test_broken_bonds_over_time_and_space(lattice_run, tmp_path):
    # Given a run written every 10 steps, with the broken count recorded per frame
    atoms, dyn = lattice_run()
    path = tmp_path / "run.h5md"
    w = H5MDWriter(path, atoms, dyn=dyn)
    counts, snaps = [], []
    dyn.attach(w, interval=10)
    dyn.attach(lambda: (counts.append(atoms.calc.bonds.n_broken),
                        snaps.append(atoms.positions.copy())), interval=10)
    dyn.run(50)
    w.close()
    # When the analysis runs on the file
    bb = BrokenBonds(universe(path)).run()
    r = bb.results
    t = atoms.calc.bonds
    # Then the counts per frame are the run's
    assert r.n_broken.tolist() == counts
    assert counts[0] == 0 < counts[1] < counts[-1]
    # each bond is first seen broken at the first frame after its break step
    with h5py.File(path) as f:
        calc_step = f["observables/lsm/calc_step/value"][()]
    broken = np.flatnonzero(~t.intact)
    k = r.break_frame[broken]
    assert np.all(k >= 1)
    # (the frame of step n holds the breaks of steps <= n: calc.nsteps == dyn.nsteps)
    assert np.all(t.break_step[broken] <= calc_step[k])
    assert np.all(t.break_step[broken] > calc_step[k - 1])
    assert np.all(r.break_frame[t.intact] == -1)
    # at the midpoint of the bond in that frame (float32 positions)
    b = broken[0]
    x = snaps[k[0]]
    assert np.allclose(r.midpoint[b], 0.5 * (x[t.i[b]] + x[t.j[b]]), atol=1e-6)
    assert np.allclose(r.break_time[broken], 1.0 * k)
