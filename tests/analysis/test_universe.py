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
    w = H5MDWriter(tmp_path / "r.h5md", atoms, dyn=dyn)
    dyn.attach(w, interval=5)
    dyn.run(10)
    w.close()
    u = universe(tmp_path / "r.h5md")
    # When MDAnalysis's own RDF runs on it
    rdf = InterRDF(u.atoms, u.atoms, nbins=60, range=(0.5, 2.0),
                   exclusion_block=(1, 1)).run()
    # Then its first peak is the nearest-neighbour distance 1 and the next
    # shell sqrt(3) (triangular lattice)
    b, g = rdf.results.bins, rdf.results.rdf
    assert b[np.argmax(g)] == pytest.approx(1.0, abs=0.025)
    far = b > 1.4
    assert b[far][np.argmax(g[far])] == pytest.approx(np.sqrt(3), abs=0.025)


STOCK = """
import sys, json, warnings
warnings.filterwarnings("error", message="Reader has no dt")
import numpy as np
import MDAnalysis as mda
u = mda.Universe(sys.argv[1])         # no format=, no convert_units=, no ase_lsm
assert "ase_lsm" not in sys.modules
out = {"n_atoms": u.atoms.n_atoms, "n_frames": u.trajectory.n_frames,
       "dt": u.trajectory.dt, "units": u.trajectory.units, "frames": []}
for ts in u.trajectory:
    out["frames"].append({"x": ts.positions.tolist(), "v": ts.velocities.tolist(),
                          "f": ts.forces.tolist(), "box": ts.dimensions.tolist(),
                          "time": ts.time, "step": int(ts.data["step"]),
                          "intact": np.asarray(ts.data["lsm/bond_intact"]).tolist(),
                          "released": float(ts.data["energy_released"])})
json.dump(out, sys.stdout)
"""


def test_stock_mdanalysis_opens_a_run_with_no_arguments(lattice_run, tmp_path):
    # Given a run written every 20 steps of dt 0.1 (frames 2.0 apart in time)
    import json
    import subprocess
    import sys
    from ase_lsm.io import H5MDWriter
    atoms, dyn = lattice_run()
    w = H5MDWriter(tmp_path / "run.h5md", atoms, dyn=dyn)
    ref = []

    def keep():
        ref.append((atoms.positions.copy(), atoms.get_velocities(),
                    atoms.calc.results["forces"].copy(),
                    atoms.calc.bonds.intact.copy(), dyn.nsteps,
                    atoms.calc.energy_released))
    dyn.attach(w, interval=20)
    dyn.attach(keep, interval=20)
    dyn.run(60)
    w.close()
    # When a Python with MDAnalysis alone opens it: Universe("run.h5md")
    p = subprocess.run([sys.executable, "-c", STOCK, str(tmp_path / "run.h5md")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    got = json.loads(p.stdout)
    # Then it has every particle and frame, the frame interval, the units
    # (MDAnalysis's base units: no conversion) and the run's values to float32
    assert got["n_atoms"] == len(atoms) and got["n_frames"] == len(ref) == 4
    assert got["dt"] == pytest.approx(2.0, rel=1e-12)
    assert got["units"] == {"time": "ps", "length": "Angstrom",
                            "velocity": "Angstrom/ps", "force": "kJ/(mol*Angstrom)"}
    for fr, (x, v, f, intact, step, released) in zip(got["frames"], ref):
        assert np.array_equal(np.float32(fr["x"]), x.astype(np.float32))
        assert np.array_equal(np.float32(fr["v"]), v.astype(np.float32))
        assert np.array_equal(np.float32(fr["f"]), f.astype(np.float32))
        assert np.array_equal(np.float32(fr["box"][:3]),
                              np.diag(atoms.cell).astype(np.float32))
        assert fr["time"] == pytest.approx(0.1 * step, rel=1e-6)
        assert fr["step"] == step
        assert np.array_equal(fr["intact"], intact)
        assert fr["released"] == released
    assert sum(not b for b in got["frames"][-1]["intact"]) > 0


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
    for u in (mda.Universe(str(tmp_path / "run.h5md")),
              mda.Universe(str(tmp_path / "run.h5"), format="H5MD",
                           topology_format="H5MD")):
        # Then MDAnalysis alone has radii, ids, masses, bonds and the frames
        assert np.array_equal(u.atoms.radii, atoms.arrays["radius"])
        assert np.array_equal(u.atoms.ids, atoms.arrays["lsm_id"])
        assert np.array_equal(u.atoms.masses, atoms.get_masses())
        assert np.array_equal(u.bonds.to_indices(), np.stack([t.i, t.j], axis=1))
        assert u.trajectory.n_frames == 3
        assert u.trajectory.dt == pytest.approx(1.0)      # 10 steps of 0.1
        u.trajectory[-1]
        assert np.array_equal(u.atoms.positions, atoms.positions.astype(np.float32))


def test_files_of_the_old_layout_still_open_with_universe(lattice_run, tmp_path):
    # Given a file rewritten to format version 1 (/particles/all, no unit attributes)
    import h5py
    from ase_lsm.io import H5MDWriter, read_frames
    atoms, dyn = lattice_run()
    w = H5MDWriter(tmp_path / "old.h5md", atoms, dyn=dyn)
    dyn.attach(w, interval=10)
    dyn.run(20)
    w.close()
    with h5py.File(tmp_path / "old.h5md", "a") as f:
        f.move("particles/trajectory", "particles/all")
        f.visititems(lambda n, o: o.attrs.pop("unit", None))
        del f["observables/dt"]
        f["parameters/ase_lsm"].attrs["format_version"] = 1
    # When ase_lsm opens it
    u = universe(tmp_path / "old.h5md")
    last = read_frames(tmp_path / "old.h5md", -1)
    # Then everything is read as before
    assert u.trajectory.n_frames == 3
    u.trajectory[-1]
    assert np.array_equal(u.atoms.positions, atoms.positions.astype(np.float32))
    assert np.array_equal(last.positions, atoms.positions)
    assert len(u.bonds) == len(atoms.calc.bonds)
    u.trajectory.close()
    # and appending to it in the new format is refused with the reason
    from ase_lsm.io import LSMFileError
    with pytest.raises(LSMFileError, match="format version 1.*new file"):
        H5MDWriter(tmp_path / "old.h5md", atoms, dyn=dyn, append=True)
