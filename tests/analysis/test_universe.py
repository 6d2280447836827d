"""universe(path) / to_universe(frames): one call gives an MDAnalysis Universe."""
import numpy as np
import pytest

from ase_lsm.analysis import to_universe, universe
from ase_lsm.io import ExtXYZWriter


def test_to_universe_from_atoms_frames_keeps_arrays_and_bonds(lattice_run):
    # Given frames collected in memory during a run
    atoms, dyn = lattice_run()
    frames = []
    dyn.attach(lambda: frames.append(atoms.copy()), interval=5)
    dyn.run(20)
    # When they become a Universe (rows given in reverse id order)
    rev = [f[::-1] for f in frames]
    u = to_universe(rev, bonds=atoms.calc.bonds)
    # Then positions, velocities, radii, ids and bonds match to float32
    assert u.trajectory.n_frames == 5
    assert np.array_equal(u.atoms.ids, np.arange(len(atoms)))
    for ts, f in zip(u.trajectory, frames):
        assert np.array_equal(ts.positions, f.positions.astype(np.float32))
        assert np.array_equal(ts.velocities, f.get_velocities().astype(np.float32))
    assert u.trajectory.dt == pytest.approx(1.0)      # no time in info: 1 per frame
    assert np.array_equal(u.atoms.radii, atoms.arrays["radius"])
    t = atoms.calc.bonds
    assert np.array_equal(u.lsm.bonds, np.stack([t.id_i, t.id_j], axis=1))
    assert len(u.bonds) == len(t)
    # and MDAnalysis can work with the bonds: lengths at the last frame
    u.trajectory[-1]
    lengths = u.bonds.values()
    x = frames[-1].positions
    assert np.allclose(np.sort(lengths),
                       np.sort(np.linalg.norm(x[t.j] - x[t.i], axis=1)), atol=1e-5)


def test_universe_opens_extxyz_through_ase(lattice_run, tmp_path):
    atoms, dyn = lattice_run()
    w = ExtXYZWriter(tmp_path / "r.xyz", atoms, dyn=dyn)
    dyn.attach(w, interval=10)
    dyn.run(20)
    u = universe(tmp_path / "r.xyz")
    assert u.trajectory.n_frames == 3
    assert u.trajectory.dt == pytest.approx(1.0)       # 10 steps x dt 0.1
    u.trajectory[-1]
    assert np.allclose(u.atoms.positions, atoms.positions, atol=1e-6)
    assert np.array_equal(u.atoms.radii, atoms.arrays["radius"])
    assert u.lsm.dim == 2


def test_analyses_need_lsm_data():
    import MDAnalysis as mda
    from ase_lsm.analysis import BrokenBonds
    u = mda.Universe.empty(3, trajectory=True)
    with pytest.raises(TypeError, match="ase_lsm.analysis.universe"):
        BrokenBonds(u)
