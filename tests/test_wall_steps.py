"""A wall moved between steps (WallMover, WallServo) re-evaluates the walls only.

At the positions of the evaluation whose proposals were committed, the bond and pair
forces are those of that evaluation: the calculator keeps them and evaluates only the
body forces and walls again. This must be exactly what a full evaluation gives, which
holds because laws with history hand back the committed shear forces untouched there
(``Context.at_committed``)."""
import hashlib

import numpy as np
import pytest
from ase.md.verlet import VelocityVerlet

import ase_lsm as lsm
from ase.io import read
from ase_lsm.bench import walls
from ase_lsm.loading import WallMover, WallServo


def compressed_sample(rotating=False, damping=True, regular=False):
    """The ``bench walls`` sample, small: a bonded random packing (or a regular
    lattice) between two bonded walls, with friction (its contacts slip while the
    sample fails) and viscous damping."""
    return walls.scene(20 if regular else 12, rotating, damping, regular)


def run(reuse, cls=lsm.md.LSMVerlet, rotating=False, steps=600, servo=False):
    atoms, height = compressed_sample(rotating, damping=cls is not VelocityVerlet)
    calc = atoms.calc
    calc.keep_interactions = reuse          # False: always evaluate fully
    dyn = cls(atoms, timestep=0.1)
    dyn.attach(WallMover(dyn, "top", velocity=(0, -2e-3 * height, 0), ramp=50),
               interval=1)
    if servo:
        dyn.attach(WallServo(dyn, "bottom", target=-0.05, gain=0.05, max_speed=0.01),
                   interval=1)
    dyn.run(steps)
    h = hashlib.sha256(atoms.positions.tobytes() + atoms.get_momenta().tobytes()
                       + calc.get_forces(atoms).tobytes()).hexdigest()
    top = calc.walls["top"]
    return dict(hash=h, full=calc.nevaluations - calc.nreused,
                broken=calc.bonds.n_broken,
                force=top.force.copy(), work=top.work,
                diss=calc.energy_budget(atoms)["dissipated"], steps=steps)


@pytest.mark.parametrize("cls,rotating,servo", [
    (lsm.md.LSMVerlet, False, False), (lsm.md.LSMVerlet, False, True),
    (VelocityVerlet, False, False), (lsm.md.RotationalVerlet, True, False)])
def test_a_moved_wall_reevaluates_the_walls_only_bit_for_bit(cls, rotating, servo):
    # Given a sample compressed to failure by a moving wall (bonds break, contacts
    # slip), under LSMVerlet, plain ASE VelocityVerlet and RotationalVerlet
    kept = run(True, cls, rotating, servo=servo)
    full = run(False, cls, rotating, servo=servo)
    assert kept["broken"] > 50                      # it does fail
    # Then keeping the bond and pair forces gives exactly the full re-evaluation's
    # run: positions, momenta, forces, wall force and work, dissipation
    assert kept["hash"] == full["hash"]
    assert np.array_equal(kept["force"], full["force"])
    assert kept["work"] == full["work"] and kept["diss"] == full["diss"]
    # and bonds and contacts are evaluated once per step, not twice (plus the first
    # evaluation and the one the final force query may make)
    assert full["full"] >= 2 * full["steps"]
    assert kept["full"] <= kept["steps"] + 3


@pytest.mark.parametrize("rotating,regular", [(False, True), (True, False)])
def test_the_committed_state_is_evaluated_again_exactly(rotating, regular):
    # Given a sample failing under a moving wall: many contacts slip
    atoms, height = compressed_sample(rotating, regular=regular)
    cls = lsm.md.RotationalVerlet if rotating else lsm.md.LSMVerlet
    dyn = cls(atoms, timestep=0.1)
    dyn.attach(WallMover(dyn, "top", velocity=(0, -2e-3 * height, 0), ramp=50),
               interval=1)
    calc = atoms.calc
    dyn.run(300)
    dyn.observers.clear()          # (the wall stops: the last forces stay valid)
    differ = slipping = 0
    for _ in range(60):
        dyn.run(5)
        slipping += calc.contacts.slip.sum()
        f_step = calc.get_forces(atoms).copy()
        # When the state is evaluated again from scratch (as after a restart, or for
        # a moved wall without the kept forces)
        calc.results = {}
        f_again = calc.get_forces(atoms)
        differ += not np.array_equal(f_step, f_again)
        assert calc.contacts.staged_diss == 0.0     # nothing more dissipated
    # Then the forces are those of the committed evaluation bit for bit: turning the
    # committed shear forces into the tangent plane and capping them again moved
    # them at round-off (before: forces differing in 60 and 59 of the 60 checks,
    # and a dissipation of ~1e-20 at each)
    assert slipping > 100
    assert differ == 0


def test_a_step_after_which_only_loaders_run_computes_forces_only():
    # Given a compression driven by a WallMover and a WallServo (loaders read the wall
    # force, never an energy), and then the same with an energy logger as well
    for logger in (False, True):
        atoms, height = compressed_sample()
        calc = atoms.calc
        with_energy = []        # (the bond runtime evaluates at every full evaluation)
        bonds = calc.runtimes[0]
        orig = bonds.evaluate
        bonds.evaluate = lambda ctx: (with_energy.append(ctx.want_energy), orig(ctx))[1]
        dyn = lsm.md.LSMVerlet(atoms, timestep=0.1, guard=False)
        dyn.attach(WallMover(dyn, "top", velocity=(0, -2e-3 * height, 0)), interval=1)
        dyn.attach(WallServo(dyn, "bottom", target=-0.05, gain=0.05, max_speed=0.01),
                   interval=1)
        energies = []
        if logger:
            dyn.attach(lambda: energies.append(atoms.get_potential_energy()),
                       interval=5)
        dyn.run(40)
        # Then without the logger only the run's last step sums energies (besides
        # the first evaluation); with it, the logged steps too, and the logged
        # energies are those of full evaluations
        if not logger:
            assert sum(with_energy) <= 2
        else:
            assert len(energies) == 9 and np.all(np.isfinite(energies))   # (step 0 too)
            assert 9 <= sum(with_energy) <= 11


def test_moved_particles_handed_over_without_changes_are_evaluated_in_full():
    # calculate(atoms, props, []) after moving particles misstates the changes (ASE's
    # own calls never do): the committed shear forces must not be handed back
    forces = []
    for said in ([], ["positions"]):
        atoms, height = compressed_sample(regular=True)
        dyn = lsm.md.LSMVerlet(atoms, timestep=0.1)
        dyn.attach(WallMover(dyn, "top", velocity=(0, -2e-3 * height, 0)), interval=1)
        dyn.run(300)
        calc = atoms.calc
        calc.get_forces(atoms)
        assert calc.contacts.slip.any()
        atoms.positions[:, 0] += 1e-4 * np.sin(atoms.positions[:, 1])
        calc.calculate(atoms, ["forces"], said)
        forces.append(calc.results["forces"].copy())
    assert np.array_equal(forces[0], forces[1])


def test_after_loaders_alone_no_arrays_are_compared():
    # Given a driven run whose only observers are loaders (they change a wall, an
    # input outside the Atoms, and say so: changes = ("inputs",))
    def counted(logger):
        atoms, height = compressed_sample()
        calc = atoms.calc
        calls = []
        orig = calc.check_state
        calc.check_state = lambda a, *x, **k: (calls.append(1), orig(a, *x, **k))[1]
        dyn = lsm.md.LSMVerlet(atoms, timestep=0.1, guard=False)
        dyn.attach(WallMover(dyn, "top", velocity=(0, -2e-3 * height, 0)), interval=1)
        if logger:
            dyn.attach(lambda: None, interval=10)      # may change anything
        dyn.run(40)
        return len(calls), calc.nreused
    # Then the steps compare no arrays (the run's start does: the user may have
    # changed the state), and each still re-evaluates the moved wall
    calls, reused = counted(False)
    assert calls <= 2 and reused >= 39
    # an observer that may change anything makes the next step compare everything
    calls, _ = counted(True)
    assert 5 <= calls <= 7


def test_after_loggers_and_writers_the_step_compares_no_arrays(tmp_path, monkeypatch):
    # Given a driven run with the loggers and writers of ase_lsm.io attached every
    # step: they read the state and say so (changes = ())
    from ase_lsm import io
    from ase_lsm.md.verlet import declared_changes
    kinds = (io.BreakEventLog, io.Progress, io.H5MDWriter, io.GSDWriter,
             io.VTKWriter, io.ExtXYZWriter, io.WallLog)

    def run(tag):
        atoms, height = compressed_sample()
        calc = atoms.calc
        dyn = lsm.md.LSMVerlet(atoms, timestep=0.1, guard=False)
        dyn.attach(WallMover(dyn, "top", velocity=(0, -2e-3 * height, 0)),
                   interval=1)
        log = io.BreakEventLog(atoms)
        d = tmp_path / tag
        d.mkdir()
        readers = [log, io.Progress(40, dyn=dyn, stream=open(d / "p.txt", "w")),
                   io.H5MDWriter(str(d / "a.h5md"), atoms, dyn=dyn, events=log),
                   io.GSDWriter(str(d / "a.gsd"), atoms, dyn=dyn),
                   io.VTKWriter(str(d / "a.pvd"), atoms, dyn=dyn),
                   io.ExtXYZWriter(str(d / "a.xyz"), atoms, dyn=dyn),
                   io.WallLog(str(d / "w.csv"), atoms, dyn=dyn)]
        for r in readers:
            dyn.attach(r, interval=1)
        calls = []
        orig = calc.check_state
        calc.check_state = lambda a, *x, **k: (calls.append(1), orig(a, *x, **k))[1]
        dyn.run(40)
        readers[2].close()
        readers[3].close()
        frames = len(read(str(d / "a.xyz"), ":"))
        return len(calls), frames, atoms.positions.copy(), atoms.get_momenta()

    said = run("said")
    for k in kinds:
        assert declared_changes(k) == ()
        monkeypatch.delattr(k, "changes")
    unsaid = run("unsaid")
    # Then the same run, the frames written every step, and one state comparison
    # per step fewer than when they did not say it (their own queries through
    # ASE's get_forces / get_potential_energy still compare, as ASE's cache does)
    assert said[1] == unsaid[1] == 41
    assert np.array_equal(said[2], unsaid[2]) and np.array_equal(said[3], unsaid[3])
    assert unsaid[0] - said[0] >= 39
    # while an observer that does not say what it changes may change anything
    assert declared_changes(lambda: None) is None


def test_a_change_at_an_irun_yield_is_seen_whatever_the_observers_say():
    # Given a run driven through ASE's irun() with only a logger attached (it says
    # it changes nothing), and a particle moved by the caller at the 10th yield
    def run(split):
        atoms, height = compressed_sample()
        dyn = lsm.md.LSMVerlet(atoms, timestep=0.1, guard=False)
        dyn.attach(lsm.io.BreakEventLog(atoms), interval=1)
        if split:
            # the reference: two run() calls with the edit between them (a run's
            # start compares the whole state)
            dyn.run(9)
            atoms.positions[0, 0] += 0.2
            dyn.run(21)
        else:
            for k, _ in enumerate(dyn.irun(30)):
                if k == 9:
                    atoms.positions[0, 0] += 0.2
        return atoms.positions.copy(), atoms.get_momenta()
    got, ref = run(False), run(True)
    # Then the step after the yield evaluates the changed state first: the same
    # trajectory as the two runs
    assert np.array_equal(got[0], ref[0]) and np.array_equal(got[1], ref[1])


def test_a_non_finite_velocity_stops_a_run_without_the_guard():
    # Given a run without the stability guard and a particle no force reaches
    # (apart from the other, nothing bonded) whose momentum is NaN: only the
    # velocities can show it
    for cls in (lsm.md.LSMVerlet, lsm.md.RotationalVerlet):
        atoms = lsm.lattice.make_particles([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]], 0.5,
                                           1.0)
        if cls is lsm.md.RotationalVerlet:
            lsm.lattice.add_rotation(atoms)
        law = (lsm.effects.RotationalFriction(k_n=1.0, k_s=0.5, mu_s=0.5, mu_d=0.5)
               if cls is lsm.md.RotationalVerlet else lsm.effects.Repulsion(k=1.0))
        atoms.calc = lsm.LatticeSolid([law])
        atoms.set_momenta([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.0]])
        dyn = cls(atoms, timestep=0.1, guard=False)
        # Then the first step stops with a clear message
        with pytest.raises(lsm.LSMError, match="non-finite forces.* velocities at "
                           "step 1"):
            dyn.run(5)


def test_rotational_verlet_refuses_a_scene_without_torques():
    atoms = lsm.lattice.make_particles([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]], 0.5, 1.0)
    lsm.lattice.add_rotation(atoms)
    atoms.calc = lsm.LatticeSolid([lsm.effects.Repulsion(k=1.0)])
    with pytest.raises(ValueError, match="no effect of this scene makes a torque"):
        lsm.md.RotationalVerlet(atoms, timestep=0.1)
