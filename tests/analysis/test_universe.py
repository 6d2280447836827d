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


def test_truncated_extxyz_error_names_the_file(lattice_run, tmp_path):
    from ase_lsm.io import LSMFileError
    atoms, dyn = lattice_run()
    w = ExtXYZWriter(tmp_path / "r.xyz", atoms, dyn=dyn)
    dyn.attach(w, interval=10)
    dyn.run(10)
    text = (tmp_path / "r.xyz").read_text().splitlines(keepends=True)
    (tmp_path / "cut.xyz").write_text("".join(text[: len(text) - 40]))
    with pytest.raises(LSMFileError, match=r"cut\.xyz: ase\.io\.read cannot read it"):
        universe(tmp_path / "cut.xyz")
    with pytest.raises(FileNotFoundError, match="none.xyz"):
        universe(tmp_path / "none.xyz")


def test_standard_mdanalysis_analyses_run_on_the_universe(lattice_run, tmp_path):
    # Given a written run of the triangular lattice (spacing 1)
    from MDAnalysis.analysis.rdf import InterRDF
    from ase_lsm.io import H5MDWriter
    atoms, dyn = lattice_run(sigma=0.003)
    w = H5MDWriter(tmp_path / "r.h5", atoms, dyn=dyn)
    dyn.attach(w, interval=5)
    dyn.run(10)
    w.close()
    u = universe(tmp_path / "r.h5")
    # When MDAnalysis's own RDF runs on it
    rdf = InterRDF(u.atoms, u.atoms, nbins=60, range=(0.5, 2.0),
                   exclusion_block=(1, 1)).run()
    # Then its first peak is the nearest-neighbour distance 1 and the next
    # shell sqrt(3) (triangular lattice)
    b, g = rdf.results.bins, rdf.results.rdf
    assert b[np.argmax(g)] == pytest.approx(1.0, abs=0.025)
    far = b > 1.4
    assert b[far][np.argmax(g[far])] == pytest.approx(np.sqrt(3), abs=0.025)


def test_plain_mdanalysis_opens_an_h5md_run_with_its_topology(lattice_run, tmp_path):
    # Given a run written to run.h5md (and a copy named run.h5)
    import shutil
    import MDAnalysis as mda
    import ase_lsm.analysis  # noqa: F401  (registers the H5MD topology parser)
    from ase_lsm.io import H5MDWriter
    atoms, dyn = lattice_run()
    w = H5MDWriter(tmp_path / "run.h5md", atoms, dyn=dyn)
    dyn.attach(w, interval=10)
    dyn.run(20)
    w.close()
    shutil.copy(tmp_path / "run.h5md", tmp_path / "run.h5")
    t = atoms.calc.bonds
    for u in (mda.Universe(str(tmp_path / "run.h5md"), convert_units=False),
              mda.Universe(str(tmp_path / "run.h5"), format="H5MD",
                           topology_format="H5MD", convert_units=False)):
        # Then MDAnalysis alone has radii, ids, masses, bonds and the frames
        assert np.array_equal(u.atoms.radii, atoms.arrays["radius"])
        assert np.array_equal(u.atoms.ids, atoms.arrays["lsm_id"])
        assert np.array_equal(u.atoms.masses, atoms.get_masses())
        assert np.array_equal(u.bonds.to_indices(), np.stack([t.i, t.j], axis=1))
        assert u.trajectory.n_frames == 3
        u.trajectory[-1]
        assert np.array_equal(u.atoms.positions, atoms.positions.astype(np.float32))
