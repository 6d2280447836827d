"""VTK for ParaView: .vtu frames and a .pvd collection, read back with meshio."""
import meshio
import numpy as np
import pytest

from ase_lsm.io import VTKWriter, read_pvd
from ase_lsm.loading import WallMover

from rot_helpers import rotational_run


def test_vtu_frames_hold_the_run_values_and_the_pvd_their_times(tmp_path):
    # Given a breaking rotational run written every 20 steps
    atoms, dyn = rotational_run()
    dyn.attach(WallMover(dyn, "top", velocity=(0, 0, -0.01)), interval=1)
    w = VTKWriter(tmp_path / "run.pvd", atoms, dyn=dyn)
    dyn.attach(w, interval=20)
    ref = []
    calc = atoms.calc

    def keep():
        t = calc.bonds
        # the torques of the last evaluation, read before get_potential_energies
        # evaluates again (the WallMover has moved the wall since)
        tq = calc.results["torques"].copy()
        ref.append({"x": atoms.positions.copy(), "v": atoms.get_velocities(),
                    "e": calc.get_potential_energies(atoms).copy(),
                    "q": atoms.arrays["lsm_quat"].copy(),
                    "w": atoms.arrays["lsm_omega"].copy(),
                    "tq": tq,
                    "bonds": np.stack([t.i, t.j], 1)[t.intact],
                    "time": dyn.get_time(), "step": dyn.nsteps})
    dyn.attach(keep, interval=20)
    dyn.run(60)
    # When the collection and each frame are read back
    entries = read_pvd(tmp_path / "run.pvd")
    # Then there is one frame per call, at the run's times, with its values exactly
    assert [t for t, _ in entries] == [r["time"] for r in ref]
    assert [p.rsplit("/", 1)[1] for _, p in entries] == [
        f"run_{k:06d}.vtu" for k in range(4)]
    for (t, p), r in zip(entries, ref):
        m = meshio.read(p)
        assert np.array_equal(m.points, r["x"])
        d = m.point_data
        assert np.array_equal(d["radius"], atoms.arrays["radius"])
        assert np.array_equal(d["velocity"], r["v"])
        assert np.array_equal(d["id"], np.arange(len(atoms)))
        assert np.array_equal(d["energy"], r["e"])
        assert np.array_equal(d["orientation"], r["q"])
        assert np.array_equal(d["angular_velocity"], r["w"])
        assert np.array_equal(d["torque"], r["tq"])
        blocks = {c.type: c.data for c in m.cells}
        assert np.array_equal(blocks["vertex"][:, 0], np.arange(len(atoms)))
        assert np.array_equal(blocks["line"], r["bonds"])
    assert len(ref[-1]["bonds"]) < len(ref[0]["bonds"])


def test_vtk_writer_needs_a_pvd_name_and_refuses_existing_files(lattice_run, tmp_path):
    atoms, dyn = lattice_run()
    with pytest.raises(ValueError, match="path must be the .pvd"):
        VTKWriter(tmp_path / "run.vtu", atoms)
    (tmp_path / "a.pvd").write_text("mine")
    with pytest.raises(FileExistsError, match="a.pvd"):
        VTKWriter(tmp_path / "a.pvd", atoms)
    (tmp_path / "b_000000.vtu").write_text("mine too")
    with pytest.raises(FileExistsError, match="b_000000.vtu"):
        VTKWriter(tmp_path / "b.pvd", atoms)
    assert (tmp_path / "a.pvd").read_text() == "mine"
    with VTKWriter(tmp_path / "b.pvd", atoms, dyn=dyn, overwrite=True) as w:
        w.write()
    m = meshio.read(tmp_path / "b_000000.vtu")
    assert len(m.points) == len(atoms)
    assert len({c.type: c.data for c in m.cells}["line"]) == len(atoms.calc.bonds)
