"""Field savers: rotation, torques, bond loads and break modes, walls (H5MD, CSV,
extxyz), checked value by value against the run."""
import ase.io
import h5py
import numpy as np
import pytest

from ase_lsm.io import ExtXYZWriter, H5MDWriter, WallLog, read_frames, read_wall_log
from ase_lsm.io.fields import BREAK_MODES, break_modes
from ase_lsm.loading import WallMover

from rot_helpers import rotational_run


def loaded_run(tmp_path, steps=60, interval=10, extra=()):
    """A rotational run squeezed by the top wall, with writers and an exact record."""
    atoms, dyn = rotational_run()
    dyn.attach(WallMover(dyn, "top", velocity=(0, 0, -0.01)), interval=1)
    w = H5MDWriter(tmp_path / "rot.h5md", atoms, dyn=dyn)
    dyn.attach(w, interval=interval)
    for obs in extra:
        dyn.attach(obs, interval=interval)
    ref = []

    def keep():
        c = atoms.calc
        # the torques and wall forces of the last evaluation (get_torques would
        # evaluate again: the WallMover has moved the wall since)
        ref.append({"q": atoms.arrays["lsm_quat"].copy(),
                    "w": atoms.arrays["lsm_omega"].copy(),
                    "tq": c.results["torques"].copy(), "load": c.bonds.load.copy(),
                    "intact": c.bonds.intact.copy(), "step": dyn.nsteps,
                    "walls": {k: (v.origin.copy(), v.force.copy(), v.work)
                              for k, v in c.walls.items()}})
    dyn.attach(keep, interval=interval)
    dyn.run(steps)
    w.close()
    return atoms, dyn, ref


def test_h5md_keeps_orientations_spins_torques_loads_and_walls(tmp_path):
    atoms, dyn, ref = loaded_run(tmp_path)
    with h5py.File(tmp_path / "rot.h5md") as f:
        part = f["particles/trajectory"]
        q, w = part["orientation/value"][()], part["angular_velocity/value"][()]
        tq = part["torque/value"][()]
        load = f["observables/lsm/bond_load/value"][()]
        mode = f["parameters/ase_lsm/bonds/break_mode"][()]
        walls = {k: [f[f"observables/wall_{k}/{q_}/value"][()]
                     for q_ in ("origin", "force", "work")] for k in ("top", "bottom")}
        assert part["angular_velocity/value"].attrs["unit"] == "ps-1"
        assert list(f["parameters/ase_lsm/bonds/break_mode"].attrs["modes"]) == [
            m.encode() for m in BREAK_MODES]
    assert len(ref) == len(q) == 7          # steps 0, 10, ..., 60
    for k, r in enumerate(ref):
        assert np.array_equal(q[k], r["q"]) and np.array_equal(w[k], r["w"])
        assert np.array_equal(tq[k], r["tq"]) and np.array_equal(load[k], r["load"])
        for lab in ("top", "bottom"):
            o, fo, wk = r["walls"][lab]
            assert np.array_equal(walls[lab][0][k], o)
            assert np.array_equal(walls[lab][1][k], fo)
            assert walls[lab][2][k] == wk
    assert walls["top"][0][-1][2] < walls["top"][0][0][2]      # it moved down
    # read_frames gives them back as arrays
    last = read_frames(tmp_path / "rot.h5md", -1)
    assert np.array_equal(last.arrays["lsm_quat"], ref[-1]["q"])
    assert np.array_equal(last.arrays["lsm_torque"], ref[-1]["tq"])
    # break mode: the largest term of max(Fn,0)/fn_max + Fs/fs_max + Mt/mt_max +
    # Mb/mb_max, from the loads of the breaking evaluation (sum > 1 for each)
    b = atoms.calc.scene.bond
    L = ref[-1]["load"]
    terms = np.stack([np.maximum(L[:, 0], 0) / b.fn_max, L[:, 1] / b.fs_max,
                      L[:, 2] / b.mt_max, L[:, 3] / b.mb_max], axis=1)
    broken = ~ref[-1]["intact"]
    assert broken.sum() > 20
    assert np.all(terms[broken].sum(axis=1) > 1.0)
    assert np.all(terms[~broken].sum(axis=1) <= 1.0)
    assert np.array_equal(mode[broken], np.argmax(terms[broken], axis=1))
    assert np.all(mode[~broken] == -1)
    assert set(mode[broken]) >= {0, 1}         # measured: all four modes occur
    # and universe() carries them for the analyses
    from ase_lsm.analysis import universe
    u = universe(tmp_path / "rot.h5md")
    assert np.array_equal(u.lsm.break_mode, mode)


def test_break_modes_pick_the_dominant_term():
    inv = (1 / 2.0, 1 / 1.0, 0.0, 1 / 4.0)        # no torsion limit
    load = np.array([[3.0, 0.5, 9.0, 1.0],       # 1.5 vs 0.5, 0.25 -> tension
                     [-5.0, 0.9, 0.0, 1.0],      # compression counts 0 -> shear
                     [0.1, 0.1, 100.0, 3.9],     # torsion unlimited -> bending
                     [3.0, 0.0, 0.0, 0.0]])
    got = break_modes(load, inv, [False, False, False, True])
    assert got.tolist() == [0, 1, 3, -1]


def test_wall_log_rows_are_the_walls_at_each_call(tmp_path):
    atoms, dyn = rotational_run()
    dyn.attach(WallMover(dyn, "top", velocity=(0, 0, -0.01)), interval=1)
    log = WallLog(tmp_path / "walls.csv", atoms, dyn=dyn)
    dyn.attach(log, interval=5)
    ref = []
    dyn.attach(lambda: ref.append({k: (dyn.nsteps, v.origin.copy(), v.force.copy(),
                                       v.work, v.energy, v.displacement.copy())
                                   for k, v in atoms.calc.walls.items()}), interval=5)
    dyn.run(40)
    got = read_wall_log(tmp_path / "walls.csv")
    assert set(got) == {"top", "bottom"}
    for lab, d in got.items():
        assert len(d["step"]) == len(ref) == 9     # steps 0, 5, ..., 40
        for k, r in enumerate(ref):
            step, o, f, wk, e, disp = r[lab]
            assert d["step"][k] == step
            assert np.array_equal([d["x"][k], d["y"][k], d["z"][k]], o)
            assert np.array_equal([d["fx"][k], d["fy"][k], d["fz"][k]], f)
            assert np.array_equal([d["dx"][k], d["dy"][k], d["dz"][k]], disp)
            assert d["work"][k] == wk and d["energy"][k] == e
    assert got["top"]["work"][-1] != 0.0 and got["top"]["fz"][-1] > 0
    # normal (0, 0, -1): f_normal = -F.n = F_z, positive when pushed out
    assert np.array_equal(got["top"]["f_normal"], got["top"]["fz"])
    with pytest.raises(FileExistsError, match="walls.csv"):
        WallLog(tmp_path / "walls.csv", atoms)


def test_wall_log_needs_walls(lattice_run, tmp_path):
    atoms, _ = lattice_run()
    with pytest.raises(ValueError, match="no walls"):
        WallLog(tmp_path / "w.csv", atoms)


def test_extxyz_keeps_every_per_particle_array(tmp_path):
    # Given a rotational run with a user array
    atoms, dyn = rotational_run()
    atoms.set_array("grain", np.arange(len(atoms)) % 7)
    atoms.set_array("damage", np.linspace(0, 1, len(atoms)))
    tensor = np.arange(9 * len(atoms), dtype=float).reshape(-1, 3, 3)
    atoms.set_array("my_tensor", tensor)
    w = ExtXYZWriter(tmp_path / "r.xyz", atoms, dyn=dyn)
    dyn.attach(w, interval=10)
    dyn.run(10)
    fr = ase.io.read(tmp_path / "r.xyz", -1)
    # Then user arrays, orientations, spins and torques are columns
    assert np.array_equal(fr.arrays["grain"], np.arange(len(atoms)) % 7)
    assert np.allclose(fr.arrays["damage"], atoms.arrays["damage"], atol=5e-9)
    shape = tuple(np.atleast_1d(fr.info["my_tensor_shape"]).astype(int))   # "3 3"
    assert np.array_equal(fr.arrays["my_tensor"].reshape(-1, *shape), tensor)
    for k in ("lsm_quat", "lsm_omega"):
        assert np.allclose(fr.arrays[k], atoms.arrays[k], rtol=0, atol=5.1e-9)
    assert np.allclose(fr.arrays["lsm_torque"], atoms.calc.get_torques(atoms),
                       rtol=0, atol=5.1e-9)
    assert np.array_equal(fr.get_masses(), atoms.get_masses())
