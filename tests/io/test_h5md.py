"""H5MD trajectories: every array round trips (float64 exactly, MDAnalysis to float32)."""
import h5py
import numpy as np
import pytest

from ase_lsm.analysis import universe
from ase_lsm.io import BreakEventLog, H5MDWriter, LSMFileError, open_h5md, read_frames


def record_run(atoms, dyn, path, steps=60, interval=10, **kw):
    """Run with an H5MDWriter and keep an exact in-memory copy of every frame."""
    ref = []

    def keep():
        calc = atoms.calc
        ref.append({"x": atoms.positions.copy(), "v": atoms.get_velocities(),
                    "f": calc.results["forces"].copy(),
                    "e": calc.get_potential_energies(atoms).copy(),
                    "r": atoms.arrays["radius"].copy(),
                    "intact": calc.bonds.intact.copy(),
                    "step": dyn.nsteps, "calc_step": calc.nsteps,
                    "released": calc.energy_released})
    w = H5MDWriter(path, atoms, dyn=dyn, **kw)
    dyn.attach(w, interval=interval)
    dyn.attach(keep, interval=interval)   # after the writer: sees the same state
    dyn.run(steps)
    w.close()
    return ref


def test_every_array_round_trips_exactly_in_float64(lattice_run, tmp_path):
    # Given a breaking run written every 10 steps
    atoms, dyn = lattice_run()
    path = tmp_path / "run.h5md"
    ref = record_run(atoms, dyn, path)
    # When the file is read back with h5py and read_frames
    frames = read_frames(path)
    with h5py.File(path) as f:
        intact = f["observables/lsm/bond_intact/value"][()]
        energies = f["observables/lsm/energies/value"][()]
        released = f["observables/energy_released/value"][()]
        calc_step = f["observables/lsm/calc_step/value"][()]
        bonds = f["connectivity/bonds"][()]
        break_step = f["parameters/ase_lsm/bonds/break_step"][()]
        r0 = f["parameters/ase_lsm/bonds/r0"][()]
        ids = f["particles/trajectory/id"][()]
    # Then every stored array equals the run's, bit for bit
    assert len(frames) == len(ref) == 7
    t = atoms.calc.bonds
    for k, (fr, r) in enumerate(zip(frames, ref)):
        assert np.array_equal(fr.positions, r["x"])
        assert np.array_equal(fr.get_velocities(), r["v"])
        assert np.array_equal(fr.get_forces(), r["f"])
        assert np.array_equal(fr.arrays["radius"], r["r"])
        assert np.array_equal(energies[k], r["e"])
        assert np.array_equal(intact[k], r["intact"])
        assert released[k] == r["released"]
        assert calc_step[k] == r["calc_step"]
        assert fr.info["step"] == r["step"] == 10 * k
    assert np.array_equal(ids, np.arange(len(atoms)))
    assert np.array_equal(bonds, np.stack([t.id_i, t.id_j], axis=1))
    assert np.array_equal(break_step, t.break_step)
    assert np.array_equal(r0, t.r0)
    assert 0 < np.count_nonzero(~intact[-1]) == t.n_broken


def test_mdanalysis_reads_the_same_arrays_to_float32(lattice_run, tmp_path):
    # Given a written run
    atoms, dyn = lattice_run()
    path = tmp_path / "run.h5md"
    ref = record_run(atoms, dyn, path, steps=30)
    # When MDAnalysis opens it in one call
    u = universe(path)
    t = atoms.calc.bonds
    # Then topology: radii, ids, masses, bonds (all bonds ever made)
    assert np.array_equal(u.atoms.radii, atoms.arrays["radius"])
    assert np.array_equal(u.atoms.ids, atoms.arrays["lsm_id"])
    assert np.array_equal(u.atoms.masses, atoms.get_masses())
    assert len(u.bonds) == len(t) == 705
    assert np.array_equal(u.bonds.to_indices(), np.stack([t.i, t.j], axis=1))
    # and per frame: positions, velocities, forces, box, time, bond state
    assert u.trajectory.n_frames == len(ref)
    for ts, r in zip(u.trajectory, ref):
        assert np.array_equal(ts.positions, r["x"].astype(np.float32))
        assert np.array_equal(ts.velocities, r["v"].astype(np.float32))
        assert np.array_equal(ts.forces, r["f"].astype(np.float32))
        assert np.array_equal(ts.dimensions[:3], np.diag(atoms.cell).astype(np.float32))
        assert ts.time == pytest.approx(0.1 * r["step"], rel=1e-6)
        assert np.array_equal(ts.data["lsm/bond_intact"], r["intact"])


def test_writer_does_not_change_the_run(lattice_run, tmp_path):
    # Given two identical runs, one with a writer asking for per-particle energies
    a1, d1 = lattice_run()
    a2, d2 = lattice_run()
    w = H5MDWriter(tmp_path / "w.h5md", a2, dyn=d2, energies=True)
    d2.attach(w, interval=3)
    # When both run
    d1.run(40)
    d2.run(40)
    w.close()
    # Then the step count and every break step are untouched
    assert a2.calc.nsteps == a1.calc.nsteps
    assert np.array_equal(a2.calc.bonds.break_step, a1.calc.bonds.break_step)
    assert np.array_equal(a2.positions, a1.positions)


def test_rows_are_written_in_global_id_order(lattice_run, tmp_path):
    # Given the same run with particles stored in a permuted local order
    a1, d1 = lattice_run()
    a2, _ = lattice_run()
    perm = np.random.default_rng(3).permutation(len(a2))
    a2 = a2[perm]
    a2.calc = a1.calc.__class__(a1.calc.scene.effects)
    # When one frame of each is written
    for a, name in ((a1, "a.h5md"), (a2, "b.h5md")):
        with H5MDWriter(tmp_path / name, a) as w:
            w.write()
    # Then both files hold the same rows
    fa, fb = read_frames(tmp_path / "a.h5md", -1), read_frames(tmp_path / "b.h5md", -1)
    assert np.array_equal(fa.positions, fb.positions)
    assert np.array_equal(fa.arrays["lsm_id"], np.arange(len(a1)))
    assert np.array_equal(fa.get_momenta(), fb.get_momenta())


def test_break_events_go_into_the_file(lattice_run, tmp_path):
    atoms, dyn = lattice_run()
    log = BreakEventLog(atoms)
    dyn.attach(log, interval=1)
    path = tmp_path / "run.h5md"
    record_run(atoms, dyn, path, steps=30, events=log)
    u = universe(path)
    ev = u.lsm.events
    t = atoms.calc.bonds
    assert len(ev["step"]) == t.n_broken > 0
    assert ev["energy"].sum() == pytest.approx(atoms.calc.energy_released, rel=1e-12)


def test_existing_file_is_not_overwritten(lattice_run, tmp_path):
    atoms, dyn = lattice_run()
    path = tmp_path / "mine.h5md"
    path.write_bytes(b"precious")
    with pytest.raises(FileExistsError, match="mine.h5md"):
        H5MDWriter(path, atoms)
    assert path.read_bytes() == b"precious"
    with H5MDWriter(path, atoms, overwrite=True) as w:
        w.write()
    assert len(read_frames(path)) == 1


def _written(tmp_path, lattice_run, frames=3):
    atoms, dyn = lattice_run()
    path = tmp_path / "run.h5md"
    record_run(atoms, dyn, path, steps=10 * (frames - 1))
    return path


def test_truncated_file_error_names_the_file(lattice_run, tmp_path):
    path = _written(tmp_path, lattice_run)
    data = path.read_bytes()
    bad = tmp_path / "cut.h5"
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(LSMFileError, match=r"cut\.h5.*(truncated|not a readable)"):
        universe(bad)
    with pytest.raises(LSMFileError, match=r"cut\.h5"):
        read_frames(bad)


def test_garbage_and_foreign_files_give_clear_errors(tmp_path):
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"\x89HDF\r\n" + b"x" * 1000)
    with pytest.raises(LSMFileError, match="junk.h5: not a readable HDF5"):
        open_h5md(junk)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["data"] = np.zeros(3)
    with pytest.raises(LSMFileError, match="other.h5: not an H5MD file"):
        universe(other)
    with pytest.raises(FileNotFoundError, match="nothere.h5"):
        universe(tmp_path / "nothere.h5")


def test_frame_cut_by_a_crash_is_reported(lattice_run, tmp_path):
    # Given a file whose last frame was interrupted after the positions were grown
    path = _written(tmp_path, lattice_run)
    with h5py.File(path, "a") as f:
        f["particles/trajectory/position/value"].resize(4, axis=0)
    # Then reading says which series disagree
    with pytest.raises(LSMFileError, match=r"run\.h5md: incomplete frame.*4 frames"):
        universe(path)
    # and a file whose frame counter was not advanced is reported too
    with h5py.File(path, "a") as f:
        f["particles/trajectory/position/value"].resize(3, axis=0)
        f["parameters/ase_lsm"].attrs["n_frames"] = 2
    with pytest.raises(LSMFileError, match="only 2 were completed"):
        read_frames(path)


def test_writing_to_a_closed_writer_is_an_error(lattice_run, tmp_path):
    atoms, _ = lattice_run()
    w = H5MDWriter(tmp_path / "c.h5md", atoms)
    w.write()
    w.close()
    with pytest.raises(ValueError, match=r"c\.h5md: this H5MDWriter is closed"):
        w.write()


def test_per_particle_stresses_are_stored_when_asked(tmp_path, lattice_run):
    import h5py
    atoms, dyn = lattice_run()
    atoms.cell = [20.0, 20.0, 1.0]
    w = H5MDWriter(tmp_path / "s.h5md", atoms, dyn=dyn, stresses=True)
    dyn.attach(w, interval=10)
    dyn.run(20)
    w.close()
    with h5py.File(tmp_path / "s.h5md") as f:
        s = f["observables/lsm/stresses/value"][()]
        assert f["observables/lsm/stresses/value"].attrs["unit"]
    assert s.shape == (3, len(atoms), 6)
    # the last frame is the run's own per-particle stress, summing to its stress
    assert np.allclose(s[-1], atoms.get_stresses(), rtol=0, atol=1e-15)
    assert np.allclose(s[-1].sum(axis=0), atoms.get_stress(), rtol=0, atol=1e-15)
