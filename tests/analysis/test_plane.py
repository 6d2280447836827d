"""Analyses in 3D: maps on the loading plane; strain of under-connected particles."""
import matplotlib
matplotlib.use("Agg")
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import ase_lsm as lsm  # noqa: E402
from ase_lsm.analysis import BrokenBonds, Displacement, to_universe, universe  # noqa
from ase_lsm.analysis._common import loading_axis, plane_of  # noqa: E402
from ase_lsm.io import H5MDWriter  # noqa: E402
from ase_lsm.loading import WallMover  # noqa: E402


def compressed_fcc(tmp_path, axis=2, steps=300):
    """An FCC block (long along y) squeezed between two walls along ``axis``."""
    atoms = lsm.lattice.fcc(3, 6, 3)
    x = atoms.positions[:, axis]
    n = np.eye(3)[axis]
    e = lsm.effects
    atoms.calc = lsm.LatticeSolid([
        e.ElasticBond(k=1.0, r_cut=1.005), e.Repulsion(k=1.0),
        e.ElasticWall("lo", origin=tuple((x.min() - 0.5) * n), normal=tuple(n), k=5),
        e.ElasticWall("hi", origin=tuple((x.max() + 0.5) * n), normal=tuple(-n), k=5),
        e.ViscousDamping(nu=0.05)])
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.1)
    dyn.attach(WallMover(dyn, "hi", velocity=-0.01 * n), interval=1)
    path = tmp_path / f"c{axis}.h5md"
    w = H5MDWriter(path, atoms, dyn=dyn)
    dyn.attach(w, interval=50)
    dyn.run(steps)
    w.close()
    return atoms, universe(path)


def test_3d_maps_use_the_loading_plane(tmp_path):
    # Given a block compressed along z (widest across: y)
    atoms, u = compressed_fcc(tmp_path, axis=2)
    assert loading_axis(u) == (2, "wall 'hi' moved most")
    assert plane_of(u) == (1, 2)
    bb = BrokenBonds(u).run()
    assert bb.results.n_broken[-1] > 0
    # When the fracture map is drawn
    ax = bb.plot()
    # Then it shows the y-z plane: labels, and the points are the midpoints' (y, z)
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("y", "z")
    ok = bb.results.break_frame >= 0
    pts = ax.collections[0].get_offsets()
    assert np.allclose(pts, bb.results.midpoint[ok][:, [1, 2]])
    # and another plane can be asked for
    ax = bb.plot(plane="xz")
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("x", "z")
    with pytest.raises(ValueError, match="plane must name two different axes"):
        bb.plot(plane="zz")


def test_loading_along_x_puts_x_vertical(tmp_path):
    atoms, u = compressed_fcc(tmp_path, axis=0, steps=100)
    assert plane_of(u) == (1, 0)
    d = Displacement(u).run()
    ax = d.plot()
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("y", "x")


def test_2d_maps_stay_in_xy(lattice_run, tmp_path):
    atoms, dyn = lattice_run()
    w = H5MDWriter(tmp_path / "r.h5md", atoms, dyn=dyn)
    dyn.attach(w, interval=10)
    dyn.run(20)
    w.close()
    u = universe(tmp_path / "r.h5md")
    assert plane_of(u) == (0, 1)


def test_displacement_marks_and_reports_underconnected_particles():
    # Given a triangle (defined 2D strain) plus a dangling straight chain 1-3-4:
    # particle 3's two bonds are collinear, 4 has one bond: both undefined in 2D
    pos = np.array([[0, 0, 0], [1, 0, 0], [0.5, 0.8, 0], [2, 0, 0], [3, 0, 0.0]])
    a = lsm.lattice.make_particles(pos, 0.5, 1.0, dim=2)
    b = a.copy()
    b.positions = pos * [1.01, 1.0, 1.0]              # 1% stretch along x
    bonds = np.array([[0, 1], [0, 2], [1, 2], [1, 3], [3, 4]])
    u = to_universe([a, b], bonds=bonds)
    # When the strain is computed, it says so instead of averaging NaN silently
    with pytest.warns(RuntimeWarning, match="2 of 5 particles have fewer than 2"):
        d = Displacement(u).run()
    r = d.results
    assert r.valid.tolist() == [True, True, True, False, False]
    assert r.n_undefined == 2
    assert np.all(np.isnan(r.shear[:, ~r.valid]))
    assert np.all(np.isfinite(r.mean_shear))
    assert r.mean_volumetric[1] == pytest.approx(r.volumetric[1, r.valid].mean())
    assert r.mean_volumetric[1] == pytest.approx(0.5 * (1.01 ** 2 - 1), rel=1e-4)
