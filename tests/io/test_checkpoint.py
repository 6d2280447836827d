"""Checkpoint and restart: N straight steps == N/2 + checkpoint + restart + N/2, to the bit."""
import os

import numpy as np
import pytest

import ase_lsm as lsm
from ase.md.verlet import VelocityVerlet

import ase_lsm.io.checkpoint as ckpt
from ase_lsm.analysis import universe
from ase_lsm.io import (Checkpointer, H5MDWriter, LSMFileError, read_checkpoint,
                        write_checkpoint)

N = 120


def assert_same_state(a, b):
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.get_momenta(), b.get_momenta())
    ta, tb = a.calc.bonds, b.calc.bonds
    for col in ("id_i", "id_j", "r0", "k", "r_break", "intact", "break_step"):
        assert np.array_equal(getattr(ta, col), getattr(tb, col)), col
    assert a.calc.nsteps == b.calc.nsteps
    assert a.calc.energy_released == b.calc.energy_released
    assert a.calc.scene.effects == b.calc.scene.effects


def test_restart_continues_bit_for_bit_with_bonds_breaking(lattice_run, tmp_path):
    # Given a straight run of N steps
    straight, dyn = lattice_run()
    dyn.run(N)
    # and the same run stopped at N/2, checkpointed and restarted in fresh objects
    half, dyn2 = lattice_run()
    dyn2.run(N // 2)
    n_broken_mid = half.calc.bonds.n_broken
    path = tmp_path / "run.ckpt.h5"
    write_checkpoint(path, half, dyn=dyn2)
    del half, dyn2
    restart = read_checkpoint(path)
    dyn3 = restart.dynamics()
    assert dyn3.nsteps == N // 2
    dyn3.run(N // 2)
    # Then the states are identical, and bonds broke in both halves
    final = straight.calc.bonds.n_broken
    assert 0 < n_broken_mid < final
    assert_same_state(straight, restart.atoms)
    assert dyn3.nsteps == dyn.nsteps == N


def test_restart_under_plain_ase_velocity_verlet(make_lattice, tmp_path):
    # Plain ASE dynamics commits breaks one force call late: the checkpoint must keep
    # the calculator's pending proposals pending.
    a = make_lattice()
    VelocityVerlet(a, timestep=0.1).run(N)
    b = make_lattice()
    d = VelocityVerlet(b, timestep=0.1)
    d.run(N // 2)
    write_checkpoint(tmp_path / "c.h5", b, dyn=d)
    r = read_checkpoint(tmp_path / "c.h5")
    d2 = r.dynamics()
    assert isinstance(d2, VelocityVerlet) and d2.nsteps == N // 2
    d2.run(N // 2)
    assert_same_state(a, r.atoms)


def test_checkpoint_keeps_every_array_and_info(lattice_run, tmp_path):
    atoms, dyn = lattice_run()
    atoms.set_array("tag_custom", np.arange(len(atoms), dtype=np.int32) % 3)
    atoms.info["sample"] = "granite"
    dyn.run(10)
    write_checkpoint(tmp_path / "c.h5", atoms, dyn)
    b = read_checkpoint(tmp_path / "c.h5").atoms
    assert set(b.arrays) == set(atoms.arrays)
    for k, v in atoms.arrays.items():
        assert np.array_equal(b.arrays[k], v) and b.arrays[k].dtype == v.dtype, k
    assert b.info == atoms.info
    assert np.array_equal(b.cell, atoms.cell) and np.array_equal(b.pbc, atoms.pbc)
    # the checkpoint is also a one-frame trajectory
    u = universe(tmp_path / "c.h5")
    assert u.trajectory.n_frames == 1 and len(u.bonds) == len(atoms.calc.bonds)


def test_checkpoint_refuses_to_overwrite_a_file(lattice_run, tmp_path):
    atoms, dyn = lattice_run()
    path = tmp_path / "keep.h5"
    path.write_text("user data")
    with pytest.raises(FileExistsError, match="keep.h5"):
        write_checkpoint(path, atoms, dyn)
    with pytest.raises(FileExistsError, match="keep.h5"):
        Checkpointer(path, atoms, dyn)
    assert path.read_text() == "user data"


def test_failed_write_leaves_the_previous_checkpoint_intact(lattice_run, tmp_path,
                                                            monkeypatch):
    # Given a good checkpoint at step 10
    atoms, dyn = lattice_run()
    dyn.run(10)
    path = tmp_path / "run.ckpt.h5"
    write_checkpoint(path, atoms, dyn)
    before = path.read_bytes()
    # When a later write fails half-way (after the frame, during the state)
    dyn.run(10)

    def boom(f, *args):
        f.create_group("ase_lsm/checkpoint")     # partial data, then the crash
        raise OSError("disk full (simulated)")
    monkeypatch.setattr(ckpt, "_write_state", boom)
    with pytest.raises(OSError, match="simulated"):
        write_checkpoint(path, atoms, dyn, overwrite=True)
    # Then the old checkpoint is untouched and readable, and no temp file is left
    assert path.read_bytes() == before
    assert read_checkpoint(path).dyn_nsteps == 10
    assert os.listdir(tmp_path) == ["run.ckpt.h5"]


def test_checkpointer_replaces_its_own_file(lattice_run, tmp_path):
    atoms, dyn = lattice_run()
    c = Checkpointer(tmp_path / "c.h5", atoms, dyn)
    dyn.attach(c, interval=5)
    dyn.run(12)
    assert c.nwritten == 3     # steps 0, 5, 10
    r = read_checkpoint(tmp_path / "c.h5")
    assert r.dyn_nsteps == 10


def test_truncated_checkpoint_error_names_the_file(lattice_run, tmp_path):
    atoms, dyn = lattice_run()
    path = tmp_path / "c.h5"
    write_checkpoint(path, atoms, dyn)
    data = path.read_bytes()
    cut = tmp_path / "cut.h5"
    cut.write_bytes(data[: int(0.7 * len(data))])
    with pytest.raises(LSMFileError, match=r"cut\.h5"):
        read_checkpoint(cut)


def test_a_trajectory_is_not_a_checkpoint(lattice_run, tmp_path):
    atoms, dyn = lattice_run()
    with H5MDWriter(tmp_path / "t.h5", atoms) as w:
        w.write()
    with pytest.raises(LSMFileError, match=r"t\.h5: an ase_lsm trajectory, not a "
                                           "checkpoint"):
        read_checkpoint(tmp_path / "t.h5")


def test_checkpoint_with_a_missing_dataset_is_reported(lattice_run, tmp_path):
    import h5py
    atoms, dyn = lattice_run()
    path = tmp_path / "c.h5"
    write_checkpoint(path, atoms, dyn)
    with h5py.File(path, "a") as f:
        del f["ase_lsm/checkpoint/calc/effects/000/bond/intact"]
    with pytest.raises(LSMFileError, match=r"c\.h5: incomplete checkpoint.*intact"):
        read_checkpoint(path)


def test_restarted_run_continues_its_trajectory_file(lattice_run, tmp_path):
    from ase_lsm.io import BreakEventLog
    from h5_helpers import datasets
    # Given a straight 60-step run writing frames every 10 steps, with events
    a, d = lattice_run()
    log = BreakEventLog(a)
    d.attach(log, interval=1)
    w = H5MDWriter(tmp_path / "straight.h5", a, dyn=d, events=log)
    d.attach(w, interval=10)
    d.run(60)
    w.close()
    # and a run that checkpoints at 30, writes on to step 40 and dies
    b, d2 = lattice_run()
    log2 = BreakEventLog(b)
    d2.attach(log2, interval=1)
    w2 = H5MDWriter(tmp_path / "run.h5", b, dyn=d2, events=log2)
    d2.attach(w2, interval=10)
    d2.attach(Checkpointer(tmp_path / "c.h5", b, d2), interval=30)
    d2.run(40)
    w2.close()
    # When it restarts from the checkpoint and appends to its trajectory
    r = read_checkpoint(tmp_path / "c.h5")
    d3 = r.dynamics()
    log3 = BreakEventLog(r.atoms)
    d3.attach(log3, interval=1)
    w3 = H5MDWriter(tmp_path / "run.h5", r.atoms, dyn=d3, events=log3, append=True)
    d3.attach(w3, interval=10)
    d3.run(30)
    w3.close()
    # Then the file is the straight run's file, dataset by dataset
    s, m = datasets(tmp_path / "straight.h5"), datasets(tmp_path / "run.h5")
    assert set(s) == set(m)
    for k in s:
        assert np.array_equal(s[k], m[k]), k
    assert len(m["particles/trajectory/position/step"]) == 7


def test_restart_bit_for_bit_in_a_periodic_3d_polydisperse_packing(tmp_path):
    import ase_lsm as lsm
    from ase_lsm.md import LSMVerlet

    def make():
        a = lsm.lattice.random_packing((8, 8, 8), 0.4, 0.8, dim=3, seed=2, pbc=True)
        a.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0, r_cut=1.01),
                                   lsm.effects.Repulsion(k=1.0)])
        rng = np.random.default_rng(1)
        a.set_momenta(rng.normal(0, 0.02, (len(a), 3)) * a.get_masses()[:, None])
        return a
    a = make()
    LSMVerlet(a, 0.05).run(200)
    b = make()
    d = LSMVerlet(b, 0.05)
    d.run(100)
    write_checkpoint(tmp_path / "c.h5", b, d)
    r = read_checkpoint(tmp_path / "c.h5")
    r.dynamics().run(100)
    assert 0 < a.calc.bonds.n_broken < len(a.calc.bonds)
    assert a.calc.nlist.nbuilds > 5      # the pair list was rebuilt during the run
    assert_same_state(a, r.atoms)
    assert r.atoms.calc.nlist.nbuilds == a.calc.nlist.nbuilds


def test_repulsion_only_scene_round_trips(tmp_path):
    import ase_lsm as lsm
    from ase_lsm.md import LSMVerlet
    a = lsm.lattice.fcc(3, 3, 3, pbc=True)
    a.calc = lsm.LatticeSolid([lsm.effects.Repulsion(k=1.0)])
    a.set_momenta(np.random.default_rng(0).normal(0, 0.05, (len(a), 3)))
    d = LSMVerlet(a, 0.05)
    w = H5MDWriter(tmp_path / "t.h5", a, dyn=d)
    d.attach(w, interval=5)
    d.run(10)
    w.close()
    write_checkpoint(tmp_path / "c.h5", a, d)
    u = universe(tmp_path / "t.h5")
    assert len(u.bonds) == 0 and u.trajectory.n_frames == 3
    u.trajectory[-1]
    assert np.array_equal(u.atoms.positions, a.positions.astype(np.float32))
    r = read_checkpoint(tmp_path / "c.h5")
    assert r.atoms.calc.bonds is None
    assert np.array_equal(r.atoms.positions, a.positions)


def test_restart_bit_for_bit_with_friction_walls_servo_and_damping(tmp_path):
    """Contact history, wall positions/forces/work, held particles and damping survive:
    a sheared gouge (bonded blocks, frictional contacts, a servo-controlled top wall
    dragged sideways, viscous damping) continues exactly."""
    import ase_lsm as lsm
    from ase_lsm.loading import WallMover, WallServo
    from ase_lsm.md import LSMVerlet
    LOWER, UPPER, GOUGE, BOTTOM, TOP = 1, 2, 3, 4, 5
    lx, ly = 16.0, 12.0

    def build():
        a = lsm.lattice.random_packing((lx, ly), 0.4, 0.6, dim=2, seed=3, mass=1.0)
        a.pbc = (True, False, False)
        y = a.positions[:, 1]
        tags = np.full(len(a), GOUGE)
        tags[y < ly / 3] = LOWER
        tags[y > 2 * ly / 3] = UPPER
        tags[y < 1.0] = BOTTOM
        tags[y > ly - 1.0] = TOP
        a.set_tags(tags)
        e = lsm.effects
        a.calc = lsm.LatticeSolid([
            e.ElasticBond(k=1.0, r_cut=1.05, within=((LOWER, BOTTOM), (UPPER, TOP))),
            e.Friction(k_n=1.0, k_s=0.5, mu_s=0.35, mu_d=0.3),
            e.BondedWall("bottom", origin=(0, 0, 0), normal=(0, 1, 0), k=5.0,
                         tags=(BOTTOM,)),
            e.BondedWall("top", origin=(0, ly, 0), normal=(0, -1, 0), k=5.0,
                         tags=(TOP,)),
            e.ViscousDamping(nu=0.01)], bond_tol=0.3)
        a.set_momenta(np.zeros((len(a), 3)))
        return a

    def loading(dyn):
        dyn.attach(WallServo(dyn, "top", target=0.01 * lx, gain=0.02, max_speed=0.02),
                   interval=1)
        dyn.attach(WallMover(dyn, "top", velocity=(0.02, 0, 0)), interval=1)

    a = build()
    d = LSMVerlet(a, 0.1)
    loading(d)
    d.run(300)
    b = build()
    d2 = LSMVerlet(b, 0.1)
    loading(d2)
    w = H5MDWriter(tmp_path / "t.h5", b, dyn=d2)     # energies: must not perturb
    d2.attach(w, interval=7)
    d2.run(150)
    w.close()
    write_checkpoint(tmp_path / "c.h5", b, d2)
    r = read_checkpoint(tmp_path / "c.h5")
    d3 = r.dynamics()
    loading(d3)
    d3.run(150)
    c = r.atoms
    assert np.array_equal(c.positions, a.positions)
    assert np.array_equal(c.get_momenta(), a.get_momenta())
    assert a.calc.contacts.n_active > 50
    for k in ("ft", "slip", "active", "keys"):
        assert np.array_equal(getattr(c.calc.contacts, k), getattr(a.calc.contacts, k))
    assert c.calc.energy_dissipated == a.calc.energy_dissipated > 0
    for k in ("top", "bottom"):
        wa, wc = a.calc.walls[k], c.calc.walls[k]
        assert np.array_equal(wa.origin, wc.origin) and wa.work == wc.work
        assert np.array_equal(wa.force, wc.force)


def test_rotational_restart_is_bit_for_bit(tmp_path):
    # RotationalBond frames/loads and the reference orientations of RotationalFriction
    # are part of the checkpoint: N steps == N/2 + restart + N/2, to the bit
    from ase_lsm.io import read_checkpoint, write_checkpoint
    from ase_lsm.lattice import add_rotation

    def make():
        atoms = lsm.lattice.triangular(8, 8)
        rng = np.random.default_rng(3)
        add_rotation(atoms, omega=np.c_[np.zeros((64, 2)), rng.normal(0, 0.2, 64)])
        atoms.calc = lsm.LatticeSolid([
            lsm.effects.RotationalBond(kn=1.0, ks=0.5, kb=0.05, kt=0.05,
                                       fn_max=0.004, fs_max=0.004, mt_max=1.0,
                                       mb_max=0.01),
            lsm.effects.RotationalFriction(k_n=1.0, k_s=0.5, mu_s=0.6, mu_d=0.5)])
        p = rng.normal(0, 0.03, (64, 3))
        p[:, 2] = 0
        atoms.set_momenta(p)
        return atoms

    n = 200
    a = make()
    lsm.md.RotationalVerlet(a, timestep=0.05).run(n)
    b = make()
    d = lsm.md.RotationalVerlet(b, timestep=0.05)
    d.run(n // 2)
    write_checkpoint(tmp_path / "rot.h5", b, dyn=d)
    r = read_checkpoint(tmp_path / "rot.h5")
    d2 = r.dynamics()
    assert type(d2).__name__ == "RotationalVerlet"
    d2.run(n // 2)
    c = r.atoms
    assert a.calc.bonds.n_broken > 0
    assert np.array_equal(a.positions, c.positions)
    assert np.array_equal(a.arrays["lsm_quat"], c.arrays["lsm_quat"])
    assert np.array_equal(a.arrays["lsm_omega"], c.arrays["lsm_omega"])
    assert np.array_equal(a.calc.bonds.intact, c.calc.bonds.intact)
    assert np.array_equal(a.calc.bonds.break_step, c.calc.bonds.break_step)
