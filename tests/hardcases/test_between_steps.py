"""Nothing slips through between steps (issue 11): whatever an observer or the user
changes between steps is seen, validated and evaluated before it is used, by LSMVerlet
exactly as by plain ASE VelocityVerlet; counters mean the same everywhere; walls report
force and position of one instant; the guard stops cleanly."""
import numpy as np
import pytest
from ase.md.verlet import VelocityVerlet
from hypothesis import given, settings, strategies as st, HealthCheck

import ase_lsm as lsm
from ase_lsm.errors import LSMError


def lattice(periodic=False, seed=1):
    atoms = lsm.lattice.triangular(10, 10)
    if periodic:
        atoms.pbc = (True, True, False)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0, r_cut=1.05),
                                   lsm.effects.Repulsion(k=1.0)])
    rng = np.random.default_rng(seed)
    p = rng.normal(0.0, 0.02, (len(atoms), 3))
    p[:, 2] = 0.0
    atoms.set_momenta(p)
    return atoms


def grow_radii(a):
    a.arrays["radius"] *= 1.02          # the standard way to densify a sample


def heavier(a):
    m = a.get_masses()
    m[::3] *= 1.5
    a.set_masses(m)


def swap_ids(a):
    ids = a.arrays["lsm_id"]
    ids[[3, 4]] = ids[[4, 3]]           # bonds follow the ids, not the rows


def shrink_cell(a):
    a.set_cell(a.cell.array * [0.999, 0.999, 1.0], scale_atoms=True)


MUTATIONS = {"radius": grow_radii, "masses": heavier, "lsm_id": swap_ids,
             "cell": shrink_cell}


@pytest.mark.parametrize("name", sorted(MUTATIONS))
def test_a_change_by_an_observer_is_seen_as_by_plain_ase(name):
    # Given the same run under LSMVerlet and under ASE's VelocityVerlet, with an
    # observer that changes the state once, at step 5
    runs = []
    for cls in (lsm.md.LSMVerlet, VelocityVerlet):
        atoms = lattice(periodic=(name == "cell"))
        dyn = cls(atoms, timestep=0.05)
        done = []

        def mutate(a=atoms, d=dyn, done=done):
            if d.nsteps == 5 and not done:
                MUTATIONS[name](a)
                done.append(1)
        dyn.attach(mutate, interval=1)
        dyn.run(20)
        runs.append(atoms)
    a, b = runs
    # Then the trajectories are identical (ASE's cache check re-evaluates; so must
    # LSMVerlet's fast path)
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.get_momenta(), b.get_momenta())
    assert np.array_equal(a.calc.bonds.intact, b.calc.bonds.intact)
    # and the forces are those a fresh evaluation of the same state gives
    fresh = a.copy()
    fresh.calc = lsm.LatticeSolid(a.calc.scene.effects)
    fresh.calc.load_state_dict(a.calc.state_dict(), fresh)
    fresh.calc.results = {}
    f = fresh.calc.peek(fresh, ["forces"])["forces"]
    assert np.array_equal(f, a.get_forces())


def test_a_turned_particle_is_seen_by_rotational_verlet():
    atoms = lsm.lattice.triangular(6, 6)
    lsm.lattice.add_rotation(atoms)
    atoms.calc = lsm.LatticeSolid([lsm.effects.RotationalBond(kn=1, ks=0.5, kb=0.2,
                                                              kt=0.1)])
    atoms.get_forces()                         # before the dynamics (issue 11.6)
    dyn = lsm.md.RotationalVerlet(atoms, timestep=0.05)
    dyn.run(3)
    q = atoms.arrays["lsm_quat"]
    c, s = np.cos(0.05), np.sin(0.05)
    q[7] = [c, 0, 0, s]                        # an observer turns particle 7
    dyn.run(1)
    # the turned particle's bonds bend: it feels a restoring torque
    assert abs(atoms.calc.get_torques(atoms)[7, 2]) > 1e-3


@pytest.mark.parametrize("what,mutate,match", [
    ("zero mass", lambda a: a.set_masses(np.where(np.arange(len(a)) == 5, 0.0,
                                                  a.get_masses())), "mass"),
    ("negative radius", lambda a: a.arrays["radius"].__setitem__(5, -0.5), "radius"),
    ("duplicate ids", lambda a: a.arrays["lsm_id"].__setitem__(5, 6),
     "more than once"),
    ("NaN position", lambda a: a.positions.__setitem__((5, 0), np.nan), "NaN"),
])
def test_a_bad_change_between_steps_is_refused_naming_it(what, mutate, match):
    atoms = lattice()
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.05)
    dyn.run(2)
    mutate(atoms)
    with pytest.raises(ValueError, match=match):
        dyn.run(1)


def test_a_zeroed_quaternion_is_refused_before_use():
    atoms = lsm.lattice.triangular(4, 4)
    lsm.lattice.add_rotation(atoms)
    atoms.calc = lsm.LatticeSolid([lsm.effects.RotationalBond(kn=1, ks=0.5, kb=0.2,
                                                              kt=0.1)])
    dyn = lsm.md.RotationalVerlet(atoms, timestep=0.05)
    dyn.run(1)
    atoms.arrays["lsm_quat"][2] = 0.0
    with pytest.raises(ValueError, match="unit quaternions"):
        dyn.run(1)


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.integers(1, 8), st.sampled_from(sorted(MUTATIONS)
                                                              + ["move"])),
                min_size=1, max_size=3))
def test_random_changes_between_steps_give_fresh_forces(plan):
    # Given a run with random changes between steps (hypothesis picks when and what)
    atoms = lattice(periodic=True, seed=3)
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.05, guard=False)
    rng = np.random.default_rng(0)
    for steps, what in plan:
        dyn.run(steps)
        if what == "move":
            atoms.positions = atoms.positions + rng.normal(0, 0.01, (len(atoms), 3)) \
                * [1, 1, 0]
        else:
            MUTATIONS[what](atoms)
        dyn.run(1)
        # Then the forces the integrator holds are a fresh evaluation's
        fresh = atoms.copy()
        fresh.calc = lsm.LatticeSolid(atoms.calc.scene.effects)
        fresh.calc.load_state_dict(atoms.calc.state_dict(), fresh)
        fresh.calc.results = {}
        f = fresh.calc.peek(fresh, ["forces"])["forces"]
        assert np.array_equal(f, atoms.calc.force_buffer)


def test_counters_mean_the_same_in_every_dynamics(make_lattice):
    for cls in (lsm.md.LSMVerlet, VelocityVerlet):
        atoms = make_lattice()
        assert len(atoms.calc.bonds) == 0          # before the first evaluation
        dyn = cls(atoms, timestep=0.1)
        dyn.run(30)
        calc = atoms.calc
        assert calc.nsteps == dyn.nsteps == 30
        assert calc.get_number_of_broken_bonds() == calc.bonds.n_broken \
            == int(np.count_nonzero(~calc.bonds.intact)) > 0
        # a break is numbered by the step whose positions broke it
        assert calc.bonds.break_step.max() <= 30


def test_wall_force_and_position_belong_to_one_instant_and_balance_momentum():
    # Given a bonded block between a fixed and a moving bonded wall (no other force)
    atoms = lsm.lattice.triangular(8, 8)
    y = atoms.positions[:, 1]
    tags = np.zeros(len(atoms), int)
    tags[y < 0.1] = 1
    tags[y > y.max() - 0.1] = 2
    atoms.set_tags(tags)
    E = lsm.effects
    atoms.calc = lsm.LatticeSolid([
        E.ElasticBond(k=1.0, within=((0, 1, 2),)),
        E.BondedWall("bottom", (0, 0, 0), (0, 1, 0), k=5.0, tags=(1,)),
        E.BondedWall("top", (0, y.max(), 0), (0, -1, 0), k=5.0, tags=(2,))])
    dt = 0.05
    dyn = lsm.md.LSMVerlet(atoms, timestep=dt)
    from ase_lsm.loading import WallMover
    dyn.attach(WallMover(dyn, "top", velocity=(0, -0.002, 0)), interval=1)
    walls = atoms.calc.walls
    for _ in range(200):
        p0 = atoms.get_momenta().sum(axis=0)
        dyn.run(1)
        dp = atoms.get_momenta().sum(axis=0) - p0
        # Then the particles' momentum changed by exactly the walls' impulse over the
        # step: dp = -dt (F_top + F_bottom), with the step-averaged wall forces
        impulse = -dt * (walls["top"].step_force + walls["bottom"].step_force)
        assert np.allclose(dp, impulse, rtol=0, atol=1e-13)
        # and each force is reported with the position it was evaluated at
        assert np.array_equal(walls["top"].force_origin,
                              atoms.calc.state_dict()["effects"][2]["global"]
                              ["evaluated_at"])
    # quasi-static compression: what the top pushes, the bottom holds (to the
    # block's small inertia)
    ft, fb = walls["top"].step_force[1], walls["bottom"].step_force[1]
    assert ft > 0.01 and abs(ft + fb) < 0.05 * abs(ft)


def test_a_wall_inside_the_sample_is_warned_about():
    atoms = lsm.lattice.triangular(6, 6)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0),
                                   lsm.effects.ElasticWall("w", (0, 2.0, 0),
                                                           (0, 1, 0), k=1.0)])
    with pytest.warns(RuntimeWarning, match="starts inside the sample"):
        atoms.get_forces()


def test_bonded_wall_needs_its_tags():
    with pytest.raises(ValueError, match="needs tags="):
        lsm.effects.BondedWall("b", (0, 0, 0), (0, 1, 0), k=1.0)


def test_tags_that_select_no_particle_are_refused_naming_the_effect():
    atoms = lsm.lattice.triangular(4, 4)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0),
                                   lsm.effects.Repulsion(k=1.0, tags=(7,))])
    with pytest.raises(ValueError, match=r"Repulsion\(tags=\(7,\)\) selects no"):
        atoms.get_forces()


def test_bond_tol_not_finite_is_refused_naming_it():
    for bad in (np.inf, np.nan, -1.0):
        with pytest.raises(ValueError, match="bond_tol"):
            lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)], bond_tol=bad)


def test_numpy_scalars_are_accepted_as_numbers():
    e = lsm.effects.ElasticBond(k=np.float64(2.0), r_cut=np.float32(1.1))
    f = lsm.effects.Friction(k_n=np.int64(2), k_s=np.float64(1), mu_s=np.float64(0.5),
                             mu_d=np.float32(0.25))
    assert (e.k, f.k_n, f.mu_d) == (2.0, 2.0, 0.25)


def test_a_rotational_scene_at_rest_never_trips_the_guard(tmp_path):
    # round-off of a scene at rest (energies ~1e-30) is not an instability
    atoms = lsm.lattice.triangular(6, 6)
    lsm.lattice.add_rotation(atoms)
    atoms.calc = lsm.LatticeSolid([lsm.effects.RotationalBond(kn=1, ks=0.5, kb=0.2,
                                                              kt=0.1),
                                   lsm.effects.RotationalFriction(1, 0.5, 0.5, 0.4)])
    dyn = lsm.md.RotationalVerlet(atoms, timestep=0.05,
                                  rescue=str(tmp_path / "rescue.h5"))
    dyn.run(2000)
    assert not list(tmp_path.iterdir())


def test_nan_momenta_are_reported_as_input_not_as_a_time_step_problem(tmp_path):
    atoms = lattice()
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.05, rescue=str(tmp_path / "r.h5"))
    dyn.run(20)
    p = atoms.get_momenta()
    p[4, 0] = np.nan
    atoms.set_momenta(p)
    with pytest.raises(LSMError, match="check the input") as err:
        dyn.run(5)
    assert "time step" not in str(err.value).split("Check")[-1]


def test_checkpoint_leftover_temp_files_are_cleaned(tmp_path):
    import os
    import time
    from ase_lsm.io import write_checkpoint
    atoms = lattice()
    atoms.get_forces()
    stale = tmp_path / ".c.h5.abc123.tmp"       # what a SIGKILL mid-write leaves
    stale.write_text("partial")
    old = time.time() - 3600
    os.utime(stale, (old, old))
    write_checkpoint(tmp_path / "c.h5", atoms)
    assert not stale.exists() and (tmp_path / "c.h5").exists()


def test_checkpoint_whose_rows_do_not_match_its_particles_is_refused(tmp_path):
    import h5py
    from ase_lsm.io import read_checkpoint, write_checkpoint, LSMFileError
    atoms = lattice()
    atoms.get_forces()
    path = tmp_path / "c.h5"
    write_checkpoint(path, atoms)
    with h5py.File(path, "a") as f:
        ids = f["ase_lsm/checkpoint/calc/effects/000/bond/id_j"]
        v = ids[()]
        v[0] = 10_000
        ids[...] = v
    with pytest.raises(LSMFileError, match=r"c\.h5.*10000"):
        read_checkpoint(path)


def test_rotational_scene_runs_with_wall_loaders_after_a_get_forces():
    # (issue 11.6: this raised "exert torques: run this scene with RotationalVerlet")
    from ase_lsm.loading import WallMover, WallServo
    atoms = lsm.lattice.triangular(6, 6)
    y = atoms.positions[:, 1]
    atoms.set_tags(np.where(y > y.max() - 0.1, 2, np.where(y < 0.1, 1, 0)))
    lsm.lattice.add_rotation(atoms)
    E = lsm.effects
    atoms.calc = lsm.LatticeSolid([
        E.RotationalBond(kn=1, ks=0.5, kb=0.2, kt=0.1, within=((0, 1, 2),)),
        E.BondedWall("bottom", (0, 0, 0), (0, 1, 0), k=2.0, tags=(1,)),
        E.ElasticWall("top", (0, y.max() + 0.5, 0), (0, -1, 0), k=2.0)])
    atoms.get_forces()
    dyn = lsm.md.RotationalVerlet(atoms, timestep=0.05)
    dyn.attach(WallMover(dyn, "top", velocity=(0, -0.01, 0)), interval=1)
    dyn.attach(WallServo(dyn, "bottom", target=0.0, gain=0.01), interval=1)
    dyn.run(50)
    assert atoms.calc.nsteps == 50
    assert atoms.calc.walls["top"].force[1] > 0      # the sample pushes it back up
