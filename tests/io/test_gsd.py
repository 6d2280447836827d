"""GSD trajectories: gsd.hoomd, MDAnalysis and OVITO read the run's values."""
import numpy as np
import pytest

from ase_lsm.io import GSDWriter
from ase_lsm.io.gsd import hoomd_angmom, quat_mul
from ase_lsm.lattice import moment_of_inertia
from ase_lsm.loading import WallMover

from rot_helpers import rotational_run


def gsd_run(tmp_path, precision="double", steps=60, interval=20):
    """A 3D rotational run squeezed by a wall, written to GSD; exact record."""
    atoms, dyn = rotational_run()
    dyn.attach(WallMover(dyn, "top", velocity=(0, 0, -0.01)), interval=1)
    path = tmp_path / f"run_{precision}.gsd"
    w = GSDWriter(path, atoms, dyn=dyn, precision=precision)
    dyn.attach(w, interval=interval)
    ref = []
    dyn.attach(lambda: ref.append({
        "x": atoms.positions.copy(), "v": atoms.get_velocities(),
        "q": atoms.arrays["lsm_quat"].copy(), "w": atoms.arrays["lsm_omega"].copy(),
        "tq": atoms.calc.results["torques"].copy(), "step": dyn.nsteps,
        "time": dyn.get_time(),
        "bonds": np.stack([atoms.calc.bonds.i, atoms.calc.bonds.j], 1)[
            atoms.calc.bonds.intact]}), interval=interval)
    dyn.run(steps)
    w.close()
    return atoms, path, ref


def test_gsd_hoomd_reads_every_field_exactly_in_double(tmp_path):
    import gsd.hoomd
    atoms, path, ref = gsd_run(tmp_path)
    centre = 0.5 * np.diag(atoms.cell)
    inertia = moment_of_inertia(atoms)
    with gsd.hoomd.open(path) as f:
        assert len(f) == len(ref) == 4          # steps 0, 20, 40, 60
        for fr, r in zip(f, ref):
            assert fr.configuration.step == r["step"]
            assert fr.configuration.dimensions == 3
            assert np.array_equal(fr.configuration.box[:3], np.diag(atoms.cell))
            assert np.array_equal(fr.log["lsm/origin"], centre)
            assert fr.log["lsm/time"][0] == r["time"]
            assert np.array_equal(fr.particles.position, r["x"] - centre)
            assert np.array_equal(fr.particles.velocity, r["v"])
            assert np.array_equal(fr.particles.diameter, 2 * atoms.arrays["radius"])
            assert np.array_equal(fr.particles.orientation, r["q"])
            assert np.array_equal(fr.log["particles/lsm_id"], np.arange(len(atoms)))
            assert np.array_equal(fr.log["particles/lsm_omega"], r["w"])
            assert np.array_equal(fr.log["particles/lsm_torque"], r["tq"])
            assert np.array_equal(fr.bonds.group, r["bonds"])
            # HOOMD's angmom: S_body = im(q* P) / 2 = I w_body, so R(q) S / I = w
            qc = fr.particles.orientation * [1, -1, -1, -1]
            s = 0.5 * quat_mul(qc, fr.particles.angmom)[:, 1:]
            s4 = np.concatenate([np.zeros((len(s), 1)), s / inertia[:, None]], 1)
            w = quat_mul(quat_mul(fr.particles.orientation, s4), qc)[:, 1:]
            assert np.allclose(w, r["w"], rtol=0, atol=1e-14)
        assert f[-1].bonds.N < f[0].bonds.N          # bonds broke in between
        assert not np.allclose(f[-1].particles.orientation, [1, 0, 0, 0])


def test_single_precision_is_float32_of_the_run(tmp_path):
    import gsd.hoomd
    atoms, path, ref = gsd_run(tmp_path, precision="single", steps=20)
    centre = 0.5 * np.diag(atoms.cell)
    with gsd.hoomd.open(path) as f:
        fr = f[-1]
        assert fr.particles.position.dtype == np.float32
        assert np.array_equal(fr.particles.position,
                              (ref[-1]["x"] - centre).astype(np.float32))


def test_angmom_of_a_spinning_rotated_sphere():
    # a sphere turned 90 degrees about z, spinning about world x at 2 rad/time:
    # body frame w_b = R^T (2, 0, 0) = (0, -2, 0); S = I w_b; P = 2 q (0, S)
    q = np.array([[np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)]])
    P = hoomd_angmom(q, np.array([[2.0, 0, 0]]), np.array([[0.1, 0.1, 0.1]]))
    expect = 2 * quat_mul(q, np.array([[0, 0, -0.2, 0]]))
    assert np.allclose(P, expect, atol=1e-15)


def test_2d_frames_have_dimensions_2_and_lz_0(lattice_run, tmp_path):
    import gsd.hoomd
    atoms, dyn = lattice_run()
    with GSDWriter(tmp_path / "flat.gsd", atoms, dyn=dyn) as w:
        w.write()
    with gsd.hoomd.open(tmp_path / "flat.gsd") as f:
        fr = f[0]
        assert fr.configuration.dimensions == 2
        assert fr.configuration.box[2] == 0.0
        assert np.all(fr.particles.position[:, 2] == 0.0)
        L = np.diag(atoms.cell)
        assert np.allclose(fr.particles.position[:, :2],
                           atoms.positions[:, :2] - L[:2] / 2, atol=1e-6)
        assert fr.bonds.N == len(atoms.calc.bonds)


def test_mdanalysis_opens_the_gsd_file(tmp_path):
    import MDAnalysis as mda
    atoms, path, ref = gsd_run(tmp_path, precision="single")
    u = mda.Universe(str(path))
    centre = 0.5 * np.diag(atoms.cell)
    assert u.trajectory.n_frames == 4
    assert np.allclose(u.atoms.radii, atoms.arrays["radius"], rtol=1e-7)
    assert len(u.bonds) == len(ref[0]["bonds"])      # MDAnalysis: frame 0's bonds
    for ts, r in zip(u.trajectory, ref):
        assert np.array_equal(ts.positions, (r["x"] - centre).astype(np.float32))
        assert np.allclose(ts.dimensions[:3], np.diag(atoms.cell))


def test_gsd_refuses_existing_file_and_bad_precision(lattice_run, tmp_path):
    atoms, _ = lattice_run()
    (tmp_path / "a.gsd").write_text("mine")
    with pytest.raises(FileExistsError, match="a.gsd"):
        GSDWriter(tmp_path / "a.gsd", atoms)
    assert (tmp_path / "a.gsd").read_text() == "mine"
    with pytest.raises(ValueError, match="precision must be"):
        GSDWriter(tmp_path / "b.gsd", atoms, precision="half")


def test_ovito_reads_the_frames_and_renders_one(tmp_path):
    ovito_io = pytest.importorskip(
        "ovito.io", reason="OVITO's Python module is not installed: pip install "
        "'ase_lsm[test]' (it is in the test extra)")
    from ovito.vis import TachyonRenderer, Viewport
    import matplotlib.image
    atoms, path, ref = gsd_run(tmp_path)
    centre = 0.5 * np.diag(atoms.cell)
    pipe = ovito_io.import_file(str(path))
    assert pipe.source.num_frames == 4
    for k, r in enumerate(ref):
        dc = pipe.compute(k)
        assert dc.particles.count == len(atoms)
        assert np.array_equal(np.asarray(dc.particles.positions), r["x"] - centre)
        # (OVITO keeps radii as float32: diameter / 2 rounded once)
        assert np.array_equal(np.asarray(dc.particles["Radius"]),
                              (atoms.arrays["radius"]).astype(np.float32))
        assert np.array_equal(np.asarray(dc.particles["lsm_id"]),
                              np.arange(len(atoms)))
        # the intact bonds of each frame (cracks open as bonds disappear)
        assert np.array_equal(np.asarray(dc.particles.bonds.topology), r["bonds"])
    # one frame rendered headless with the software (Tachyon) renderer
    pipe.add_to_scene()
    vp = Viewport(type=Viewport.Type.Perspective, camera_dir=(1, 1, -1))
    vp.zoom_all()
    png = tmp_path / "frame.png"
    vp.render_image(size=(320, 240), filename=str(png), renderer=TachyonRenderer(),
                    frame=2)
    img = matplotlib.image.imread(png)[..., :3]
    assert img.shape == (240, 320, 3)
    # not blank: the spheres' shading gives many grey levels, a sizeable area
    # differs from the white background
    assert len(np.unique(np.round(img.mean(axis=2), 2))) > 20
    assert np.mean(img.mean(axis=2) < 0.95) > 0.1
    pipe.remove_from_scene()


def test_gsd_refuses_tilted_cells_and_atoms_without_calculator(lattice_run, tmp_path):
    import ase
    atoms, _ = lattice_run()
    atoms.cell[1, 0] = 1.0                     # a tilted cell
    w = GSDWriter(tmp_path / "t.gsd", atoms)
    with pytest.raises(ValueError, match="not orthorhombic"):
        w.write()
    w.close()
    with pytest.raises(TypeError, match="GSDWriter: atoms.calc must be an ase_lsm"):
        GSDWriter(tmp_path / "u.gsd", ase.Atoms("H2", positions=[[0, 0, 0], [1, 0, 0]]))


def test_writing_to_a_closed_gsd_writer_is_an_error(lattice_run, tmp_path):
    atoms, _ = lattice_run()
    w = GSDWriter(tmp_path / "c.gsd", atoms)
    w.write()
    w.close()
    with pytest.raises(ValueError, match=r"c\.gsd: this GSDWriter is closed"):
        w.write()


def test_2d_rotational_discs_have_z_inertia_only(tmp_path):
    import gsd.hoomd
    import ase_lsm as lsm
    from ase_lsm.lattice import add_rotation
    atoms = lsm.lattice.triangular(6, 6)
    add_rotation(atoms, omega=[0, 0, 0.3])
    atoms.calc = lsm.LatticeSolid([lsm.effects.RotationalBond(kn=1, ks=1, kb=1, kt=1)])
    with GSDWriter(tmp_path / "d.gsd", atoms, precision="double") as w:
        w.write()
    with gsd.hoomd.open(tmp_path / "d.gsd") as f:
        p = f[0].particles
        i_disc = 0.5 * atoms.get_masses() * atoms.arrays["radius"] ** 2   # m R^2 / 2
        assert np.array_equal(p.moment_inertia[:, :2], np.zeros((len(atoms), 2)))
        assert np.array_equal(p.moment_inertia[:, 2], i_disc)
        # identity orientation: P = 2 (0, 0, 0, I w_z)
        assert np.allclose(p.angmom[:, 3], 2 * i_disc * 0.3, rtol=1e-15, atol=0)
        assert np.all(p.angmom[:, :3] == 0)


def test_periodic_positions_are_wrapped_with_image_flags(tmp_path):
    import gsd.hoomd
    import ase_lsm as lsm
    atoms = lsm.lattice.triangular(8, 8, pbc=True)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)])
    L = np.diag(atoms.cell).copy()
    atoms.positions[0, 0] -= 0.3          # out through the lower x face
    atoms.positions[1, 1] += L[1]         # one whole period up in y
    with GSDWriter(tmp_path / "p.gsd", atoms, precision="double") as w:
        w.write()
    with gsd.hoomd.open(tmp_path / "p.gsd") as f:
        p = f[0].particles
        box = f[0].configuration.box[:3]
    half = 0.5 * box[:2]
    assert np.all(p.position[:, :2] >= -half) and np.all(p.position[:, :2] < half)
    assert p.image[0].tolist() == [-1, 0, 0] and p.image[1].tolist() == [0, 1, 0]
    unwrapped = p.position + p.image * [box[0], box[1], 0.0]
    assert np.allclose(unwrapped, atoms.positions - [*(L[:2] / 2), 0.0], atol=1e-12)
