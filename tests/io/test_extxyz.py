"""Extended XYZ for ASE viewing: ase.io.read(path, ':') gives every frame and column."""
import ase.io
import numpy as np
import pytest

from ase_lsm.io import ExtXYZWriter


def test_extxyz_frames_read_back_with_ase(lattice_run, tmp_path):
    # Given a run writing extxyz every 10 steps
    atoms, dyn = lattice_run()
    path = tmp_path / "run.xyz"
    w = ExtXYZWriter(path, atoms, dyn=dyn)
    ref = []
    dyn.attach(w, interval=10)
    dyn.attach(lambda: ref.append((atoms.positions.copy(), atoms.get_momenta(),
                                   atoms.calc.bonds.n_broken)), interval=10)
    dyn.run(30)
    # When ASE reads the file
    frames = ase.io.read(path, ":")
    # Then frames, columns and info are there (floats as %16.8f: 5e-9 absolute)
    assert len(frames) == 4
    for fr, (x, p, nb) in zip(frames, ref):
        assert np.allclose(fr.positions, x, rtol=0, atol=5.1e-9)
        assert np.allclose(fr.get_momenta(), p, rtol=0, atol=5.1e-9)
        assert np.array_equal(fr.arrays["radius"], np.full(len(atoms), 0.5))
        assert np.array_equal(fr.arrays["lsm_id"], np.arange(len(atoms)))
        assert fr.info["n_broken"] == nb
        assert fr.arrays["lsm_bonds"].sum() == 2 * (705 - nb)
    assert frames[-1].info["step"] == 30
    assert frames[-1].info["time"] == pytest.approx(3.0)
    assert np.array_equal(frames[0].pbc, atoms.pbc)


def test_extxyz_refuses_existing_file(lattice_run, tmp_path):
    atoms, _ = lattice_run()
    path = tmp_path / "a.xyz"
    path.write_text("mine")
    with pytest.raises(FileExistsError, match="a.xyz"):
        ExtXYZWriter(path, atoms)
    assert path.read_text() == "mine"
