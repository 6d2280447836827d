"""Calculator state: trial evaluations never change bonds; steps commit breaks."""
import numpy as np
import pytest
from ase.calculators.fd import calculate_numerical_forces
from ase.md.verlet import VelocityVerlet

import ase_lsm as lsm
from ase_lsm.kernels.neighbors import max_displacement2
from tests.conftest import two_particles


def pulled_pair(v=0.5, r_cut=1.1, rep=None):
    """Bonded pair flying apart at relative speed 2v (breaks after ~0.05/v time)."""
    atoms = two_particles(1.0)
    eff = [lsm.effects.ElasticBond(k=1.0, r_cut=r_cut)]
    if rep:
        eff.append(lsm.effects.Repulsion(k=rep))
    atoms.calc = lsm.LatticeSolid(eff)
    atoms.set_momenta([[-v, 0, 0], [v, 0, 0]])
    return atoms


def test_repeated_get_forces_and_finite_differences_do_not_change_bonds():
    atoms = two_particles(1.0)            # no momenta: a manual move is not a step
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0, r_cut=1.1)])
    atoms.get_forces()
    atoms.positions[1, 0] = 1.0995      # just below r_cut * r0 = 1.1
    n_eval = atoms.calc.nevaluations
    f1 = atoms.get_forces()
    f2 = atoms.get_forces()
    assert atoms.calc.nevaluations == n_eval + 1      # the second call is a cache hit
    assert np.array_equal(f1, f2)
    # finite differences with eps = 1e-3 probe r = 1.1005 > r_cut: a trial, not a step
    calculate_numerical_forces(atoms, eps=1e-3)
    assert atoms.calc.bonds.n_broken == 0
    assert atoms.calc.nsteps == 0
    assert np.array_equal(atoms.get_forces(), f1)


def test_plain_ase_velocity_verlet_breaks_bond_irreversibly():
    atoms = pulled_pair(v=0.5, rep=1.0)
    dyn = VelocityVerlet(atoms, timestep=0.01)
    dyn.run(40)
    assert atoms.calc.bonds.n_broken == 1
    step = atoms.calc.bonds.break_step[0]
    # reverse the motion: the particles come back within r_cut, the bond stays broken
    atoms.set_momenta(-atoms.get_momenta())
    dyn.run(60)
    r = atoms.get_distance(0, 1)
    assert r < 1.0                       # overlapping now: repulsion acts, bond does not
    assert atoms.calc.bonds.n_broken == 1
    assert atoms.calc.bonds.break_step[0] == step
    assert atoms.calc.results["energy_contributions"]["ElasticBond"] == 0.0
    assert atoms.calc.results["energy_contributions"]["Repulsion"] > 0.0


def test_lsmverlet_is_bitwise_ase_velocity_verlet():
    def run(dyn_cls):
        atoms = lsm.lattice.triangular(12, 12)
        atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0, r_cut=1.02),
                                       lsm.effects.Repulsion(k=1.0)])
        rng = np.random.default_rng(7)
        atoms.set_momenta(rng.normal(0, 0.05, (len(atoms), 3)) * [1, 1, 0])
        dyn_cls(atoms, timestep=0.05).run(200)
        return atoms
    a = run(VelocityVerlet)
    b = run(lsm.md.LSMVerlet)
    assert a.calc.bonds.n_broken > 10      # the comparison includes breaking
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.get_momenta(), b.get_momenta())
    assert np.array_equal(a.calc.bonds.intact, b.calc.bonds.intact)
    # plain VV commits a step when it sees the next step's momenta, LSMVerlet at once
    assert np.array_equal(a.calc.bonds.break_step, b.calc.bonds.break_step)


def test_break_energy_is_accounted():
    atoms = pulled_pair(v=0.3)
    e0 = atoms.get_potential_energy() + atoms.get_kinetic_energy()
    lsm.md.LSMVerlet(atoms, timestep=0.005).run(200)
    assert atoms.calc.bonds.n_broken == 1
    e1 = (atoms.get_potential_energy() + atoms.get_kinetic_energy()
          + atoms.calc.energy_released)
    # r_cut crossing happens within one step: released energy ~ k/2 (0.1)^2 = 5e-3
    assert atoms.calc.energy_released == pytest.approx(5e-3, rel=0.05)
    # Breaking is instantaneous, between two evaluations: the step in which it happens
    # misses at most one step of work of the bond force, k (r_cut - 1) r0 * v_rel * dt
    # = 0.1 * 0.6 * 0.005 = 3e-4 (observed 1.5e-4); elsewhere VV conserves energy.
    assert abs(e1 - e0) < 3e-4


def test_explicit_bonds_array_and_missing_particle_error():
    atoms = lsm.lattice.make_particles([[0, 0, 0], [1.5, 0, 0], [3, 0, 0]], 0.5, 1.0)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)], bonds=[[0, 2]])
    atoms.get_forces()
    assert len(atoms.calc.bonds) == 1 and atoms.calc.bonds.r0[0] == 3.0
    atoms2 = atoms.copy()
    atoms2.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)], bonds=[[0, 7]])
    with pytest.raises(ValueError, match=r"\(0, 7\)"):
        atoms2.get_forces()
    # a negative id is no particle either (it once passed as the last row, and as an
    # unsigned row it would write before the force array)
    for bad in ([[0, -1]], [[-2, 1]]):
        atoms3 = atoms.copy()
        atoms3.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)], bonds=bad)
        with pytest.raises(ValueError, match=r"not in the Atoms: \(-?\d, -?\d\)"):
            atoms3.get_forces()


def test_scene_builds_only_what_its_effects_need():
    atoms = lsm.lattice.triangular(8, 8)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)])
    atoms.get_forces()
    assert atoms.calc.built == {"bond_table"}
    assert atoms.calc.nlist is None
    atoms.calc = lsm.LatticeSolid([lsm.effects.Repulsion(k=1.0)])
    atoms.get_forces()
    assert atoms.calc.built == {"neighbor_list"}
    assert atoms.calc.bonds is None
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0),
                                   lsm.effects.Repulsion(k=1.0)])
    atoms.get_forces()
    assert atoms.calc.built == {"bond_table", "neighbor_list"}


@pytest.mark.parametrize("make, match", [
    (lambda: lsm.effects.ElasticBond(k=-1.0), "positive"),
    (lambda: lsm.effects.ElasticBond(k=1.0, r_cut=0.9), "below 1"),
    (lambda: lsm.effects.Repulsion(k=float("nan")), "positive"),
    (lambda: lsm.effects.ElasticBond(k=1.0, strain=0.1), "unexpected keyword"),
    (lambda: lsm.LatticeSolid([]), "at least one effect"),
    (lambda: lsm.LatticeSolid([lsm.effects.Repulsion(k=1.0)], bonds=[[0, 1]]),
     "no bond effect"),
    (lambda: lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)], bonds=[[0, 0]]),
     "itself"),
    (lambda: lsm.LatticeSolid(["bond"]), "not an ase_lsm effect"),
])
def test_bad_parameters_raise_clear_errors(make, match):
    with pytest.raises((ValueError, TypeError), match=match):
        make()


def test_bad_atoms_raise_before_any_work():
    from ase import Atoms
    calc = lambda: lsm.LatticeSolid([lsm.effects.Repulsion(k=1.0)])
    a = Atoms("H2", positions=[[0, 0, 0], [1, 0, 0]])
    a.calc = calc()
    with pytest.raises(ValueError, match="radius"):
        a.get_forces()
    a.set_array("radius", np.array([0.5, -0.5]))
    with pytest.raises(ValueError, match="radius"):
        a.get_forces()
    a.set_array("radius", np.array([0.5, 0.5]))
    a.positions[1, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        a.get_forces()
    a.positions[1, 0] = 1.0
    a.set_masses([1.0, 0.0])
    with pytest.raises(ValueError, match="mass"):
        a.get_forces()


def test_coincident_particles_raise_instead_of_nan():
    atoms = lsm.lattice.make_particles([[0, 0, 0], [0, 0, 0], [3, 0, 0]], 0.5, 1.0)
    atoms.calc = lsm.LatticeSolid([lsm.effects.Repulsion(k=1.0)])
    with pytest.raises(lsm.LSMError, match=r"particles 0 and 1.*same position"):
        atoms.get_forces()


def test_a_force_request_at_new_positions_commits_only_a_moving_system():
    # Given a stretched pair whose bond is staged as broken at each evaluation
    def staged():
        atoms = pulled_pair(v=0.0, r_cut=1.05)
        atoms.positions[1, 0] = 1.2
        atoms.get_forces()
        return atoms

    def request_at_new_positions(atoms):
        atoms.positions[1, 0] += 1e-3
        atoms.get_forces()
        return atoms.calc.nsteps

    # Then with zero momenta, as an optimiser's, nothing is committed
    atoms = staged()
    assert request_at_new_positions(atoms) == 0
    assert atoms.calc.bonds.intact.all()
    # with non-zero momenta (ASE's VelocityVerlet) the proposal is committed
    atoms = staged()
    atoms.set_momenta([[0.0, 0, 0], [1e-3, 0, 0]])
    assert request_at_new_positions(atoms) == 1
    assert not atoms.calc.bonds.intact.any()
    # and momenta set to zero after an evaluation with motion count as a change
    atoms = staged()
    atoms.set_momenta([[0.0, 0, 0], [1e-3, 0, 0]])
    atoms.positions[1, 0] += 1e-3
    atoms.get_forces()                       # (commits the first evaluation)
    atoms.set_momenta(np.zeros((2, 3)))
    assert request_at_new_positions(atoms) == 2


def test_numbers_count_only_as_the_masses_ase_derives_from_them():
    # Given a lattice with a masses array (as every ase_lsm builder makes)
    atoms = lsm.lattice.triangular(4, 4)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)])
    atoms.get_forces()
    # Then relabelling the species (e.g. to colour a region in a viewer) changes
    # nothing the evaluation reads: the cached results stand
    atoms.numbers[:3] = 8
    assert atoms.calc.check_state(atoms) == []
    # and without a masses array the numbers are the masses: a change is seen
    del atoms.arrays["masses"]
    assert atoms.calc.check_state(atoms) == ["masses"]
    atoms.get_forces()
    atoms.numbers[5] = 26
    assert atoms.calc.check_state(atoms) == ["numbers"]
    atoms.set_masses(atoms.get_masses())   # the array appears: a change too
    assert atoms.calc.check_state(atoms) == ["masses"]


def test_radius_change_invalidates_cache():
    atoms = two_particles(1.0)
    atoms.calc = lsm.LatticeSolid([lsm.effects.Repulsion(k=1.0)])
    assert atoms.get_potential_energy() == 0.0
    atoms.arrays["radius"][:] = 0.6       # in place: ASE's own check would miss it
    assert atoms.get_potential_energy() == pytest.approx(0.5 * 0.2 ** 2)


def test_lsmverlet_refuses_unstable_timestep_naming_the_limit():
    atoms = lsm.lattice.triangular(6, 6)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)])
    with pytest.raises(ValueError, match=r"dt_crit = 0\.57"):
        lsm.md.LSMVerlet(atoms, timestep=0.7)
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.7, allow_unstable_dt=True)
    assert dyn.dt_crit == pytest.approx(2 / np.sqrt(12), rel=1e-12)


def test_2d_run_stays_exactly_in_plane():
    atoms = lsm.lattice.triangular(10, 10)
    atoms.positions[:, 2] = 3.25          # any common z offset
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0, r_cut=1.03),
                                   lsm.effects.Repulsion(k=1.0)])
    rng = np.random.default_rng(1)
    atoms.set_momenta(rng.normal(0, 0.05, (len(atoms), 3)))   # z momenta too
    atoms.arrays["momenta"][:, 2] = 0.0
    lsm.md.LSMVerlet(atoms, timestep=0.05).run(200)
    assert np.all(atoms.positions[:, 2] == 3.25)
    assert np.all(atoms.get_forces()[:, 2] == 0.0)


def test_observer_energy_requests_do_not_change_the_run():
    # an observer asking for per-particle energies re-evaluates committed positions:
    # that proposes nothing, so steps and break steps are those of an unobserved run
    def run(observe):
        atoms = lsm.lattice.triangular(12, 12)
        atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0, r_cut=1.02),
                                       lsm.effects.Repulsion(k=1.0)])
        rng = np.random.default_rng(7)
        atoms.set_momenta(rng.normal(0, 0.05, (len(atoms), 3)) * [1, 1, 0])
        dyn = lsm.md.LSMVerlet(atoms, timestep=0.05)
        if observe:
            dyn.attach(lambda: atoms.get_potential_energies(), interval=3)
        dyn.run(120)
        return atoms
    a, b = run(False), run(True)
    assert a.calc.bonds.n_broken > 10
    assert a.calc.nsteps == b.calc.nsteps
    assert np.array_equal(a.calc.bonds.break_step, b.calc.bonds.break_step)
    assert np.array_equal(a.positions, b.positions)


def test_moving_wall_with_damping_and_initial_motion_starts_cleanly():
    from ase_lsm.loading import WallMover
    atoms = lsm.lattice.triangular(6, 6)
    atoms.calc = lsm.LatticeSolid([
        lsm.effects.ElasticBond(k=1.0), lsm.effects.ViscousDamping(nu=0.1),
        lsm.effects.ElasticWall("w", (0, -0.6, 0), (0, 1, 0), k=5.0)])
    atoms.set_momenta(np.full((len(atoms), 3), 0.01) * [1, 1, 0])
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.05)
    dyn.attach(WallMover(dyn, "w", velocity=(0, 0.01, 0)), interval=1)
    dyn.run(20)
    assert atoms.calc.nsteps == 20 == dyn.nsteps      # the same step count
    assert atoms.calc.walls["w"].displacement[1] == pytest.approx(0.01 * 0.05 * 21)


def granular_block(seed=3):
    """Bonded block with breaking, friction history and repulsion (every energy
    kernel that can skip its sum)."""
    atoms = lsm.lattice.triangular(10, 10)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0, r_cut=1.02),
                                   lsm.effects.Friction(k_n=1.0, k_s=0.3, mu_s=0.6,
                                                        mu_d=0.5)])
    rng = np.random.default_rng(seed)
    atoms.set_momenta(rng.normal(0, 0.05, (len(atoms), 3)) * [1, 1, 0])
    return atoms


def test_steps_skip_the_energy_only_when_nobody_reads_it():
    # Given a run of 12 steps with an observer every 5 and the guard's energy check
    # every 4 steps, recording what each force call was asked for
    atoms = granular_block()
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.05, check_interval=4,
                           snapshot_interval=8)
    asked = []
    step = atoms.calc.evaluate_step
    atoms.calc.evaluate_step = lambda a, energy=True, **kw: (asked.append(energy),
                                                             step(a, energy, **kw))[1]
    dyn.attach(lambda: None, interval=5)
    dyn.run(12)
    # Then exactly steps 4, 5, 8, 10 and 12 (the last) computed energies
    assert [k + 1 for k, e in enumerate(asked) if e] == [4, 5, 8, 10, 12]
    assert "energy" in atoms.calc.results


def test_an_energy_asked_after_a_forces_only_step_leaves_the_run_unchanged():
    # Given two identical runs; in one, a step evaluated forces only and then the
    # energy is asked for at that state
    def run(ask):
        atoms = granular_block()
        dyn = lsm.md.LSMVerlet(atoms, timestep=0.05, guard=False)
        dyn.run(30)
        calc = atoms.calc
        e_full = atoms.get_potential_energy()
        got = None
        if ask:
            calc.evaluate_step(atoms, energy=False)     # the same state again
            assert "energy" not in calc.results
            got = atoms.get_potential_energy()
            parts = calc.results["energy_contributions"]
        dyn.run(30)
        return atoms, e_full, got, (parts if ask else None)
    a, e_a, _, _ = run(False)
    b, e_b, got, parts = run(True)
    # Then the energy is the full evaluation's (same committed state), its parts are
    # reported, and the continued run is bit for bit the unobserved one
    assert got == e_b == e_a
    assert set(parts) == {"ElasticBond", "Friction"}
    assert a.calc.bonds.n_broken > 5
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.get_momenta(), b.get_momenta())
    ta, tb = a.calc.runtimes[1].table, b.calc.runtimes[1].table
    assert ta.n_active > 10
    assert np.array_equal(ta.ft, tb.ft) and np.array_equal(ta.d0, tb.d0)


def test_forces_only_steps_give_the_trajectory_of_full_steps():
    # irun() computes the energy at every step (the caller may read it), run() only
    # when it is read: the trajectories are the same bit for bit
    a, b = granular_block(), granular_block()
    da = lsm.md.LSMVerlet(a, timestep=0.05, guard=False)
    db = lsm.md.LSMVerlet(b, timestep=0.05, guard=False)
    energies = [a.get_potential_energy() for _ in da.irun(40)]
    db.run(40)
    assert len(energies) == 41 and np.ptp(energies) > 0
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.get_momenta(), b.get_momenta())
    assert a.get_potential_energy() == b.get_potential_energy() == energies[-1]


def test_drift_measured_rebuilds_are_the_calculators_own():
    # Given the granular block run by LSMVerlet (the drift measures the half-skin
    # displacement) and by ASE's VelocityVerlet (the calculator measures it itself)
    runs = []
    for dyn_cls in (lsm.md.LSMVerlet, VelocityVerlet):
        atoms = granular_block()
        dyn = dyn_cls(atoms, timestep=0.05)
        builds = []
        for _ in range(60):
            dyn.run(1)
            builds.append(atoms.calc.nlist.nbuilds)
        runs.append((builds, atoms.positions.copy()))
    # Then the pair list is rebuilt at the same steps (several times), and the
    # trajectories are bit for bit the same
    assert runs[0][0] == runs[1][0] and runs[0][0][-1] >= 4
    assert np.array_equal(runs[0][1], runs[1][1])


def test_a_displacement_measured_against_another_reference_is_ignored():
    # Given a prepared block whose particle 0 then moves by a whole skin
    atoms = granular_block()
    calc = atoms.calc
    calc.get_forces(atoms)
    n0 = calc.nlist.nbuilds
    atoms.arrays["positions"][0, 0] += calc.nlist.skin
    # When a step's evaluation is handed "moved 0" measured against a copy of the
    # reference (not the reference itself, e.g. made before a rebuild)
    stale = calc.nlist.x_build.copy()
    calc.evaluate_step(atoms, moved=(stale, 0.0))
    # Then the calculator measures itself and rebuilds
    assert calc.nlist.nbuilds == n0 + 1
    # and against its own reference the figure handed over is taken as measured (no
    # pass of its own: here "moved 0" although particle 1 moved by a skin, so no
    # rebuild; the integrators hand over what their drift measured)
    ref = calc.skin_reference(atoms.positions)
    assert ref is calc.nlist.x_build
    atoms.arrays["positions"][1, 0] += calc.nlist.skin
    calc.evaluate_step(atoms, moved=(ref, 0.0))
    assert calc.nlist.nbuilds == n0 + 1
    calc.evaluate_step(atoms, moved=(ref, max_displacement2(atoms.positions, ref)))
    assert calc.nlist.nbuilds == n0 + 2


def settling_heap(law):
    """A 3D heap of overlapping polydisperse spheres settling under gravity on a
    floor (contacts open, close and slip)."""
    rng = np.random.default_rng(2)
    g = np.arange(5) * 0.9 + 0.45
    pos = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    r = rng.uniform(0.85, 0.95, len(pos)) / 2.0
    atoms = lsm.lattice.make_particles(pos, r, r ** 3, cell=[4.5, 4.5, 20.0],
                                       pbc=(True, True, False))
    if law == "RotationalFriction":
        lsm.lattice.add_rotation(atoms)
        contact = lsm.effects.RotationalFriction(k_n=2000.0, k_s=600.0, mu_s=0.5,
                                                 mu_d=0.4)
    else:
        contact = lsm.effects.HertzMindlin(E=2e4, nu=0.25, mu_s=0.5, mu_d=0.4)
    atoms.calc = lsm.LatticeSolid(
        [contact, lsm.effects.Gravity(g=(0.0, 0.0, -1.0)),
         lsm.effects.ElasticWall(label="floor", origin=(0, 0, 0), normal=(0, 0, 1),
                                 k=2000.0)], skin=0.1)
    atoms.set_momenta(rng.normal(0.0, 0.2, (len(atoms), 3)) * r[:, None] ** 3)
    return atoms


@pytest.mark.parametrize("law", ["RotationalFriction", "HertzMindlin"])
def test_forces_only_contact_steps_give_the_trajectory_of_full_steps(law):
    # The settling heap run with the energy at every step (irun) and forces only
    # (run): the contact loop without tallies must give the same trajectory, contact
    # history and dissipated energy bit for bit
    def block():
        return settling_heap(law)
    cls = lsm.md.RotationalVerlet if law == "RotationalFriction" else lsm.md.LSMVerlet
    a, b = block(), block()
    da, db = cls(a, timestep=0.002, guard=False), cls(b, timestep=0.002, guard=False)
    energies, contacts = [], []
    for _ in da.irun(300):
        energies.append(a.get_potential_energy())
        contacts.append(a.calc.runtimes[0].table.n_active)
    db.run(300)
    ta, tb = a.calc.runtimes[0].table, b.calc.runtimes[0].table
    assert np.ptp(energies) > 0 and max(contacts) > 50 and ta.n_active > 0
    assert a.calc.energy_dissipated > 0
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.get_momenta(), b.get_momenta())
    assert np.array_equal(ta.ft, tb.ft) and np.array_equal(ta.slip, tb.slip)
    assert a.calc.energy_dissipated == b.calc.energy_dissipated
    if law == "RotationalFriction":
        assert np.array_equal(a.arrays["lsm_quat"], b.arrays["lsm_quat"])
        assert np.array_equal(a.arrays["lsm_omega"], b.arrays["lsm_omega"])


def test_rotations_measured_in_the_drift_are_the_laws_own(monkeypatch):
    # Given the rotating heap run by RotationalVerlet, which measures each particle's
    # rotation since the committed step in its drift (calc.rotation_reference), and
    # the same run with that hint refused (the law computes the rotations itself)
    import ase_lsm.effects.friction as friction
    calls = []
    real = friction.relative_rotations
    monkeypatch.setattr(friction, "relative_rotations",
                        lambda *a: calls.append(1) or real(*a))
    a, b = settling_heap("RotationalFriction"), settling_heap("RotationalFriction")
    b.calc.rotation_reference = lambda q: None
    da = lsm.md.RotationalVerlet(a, timestep=0.002, guard=False)
    db = lsm.md.RotationalVerlet(b, timestep=0.002, guard=False)
    da.run(5)
    calls.clear()
    contacts = []
    for _ in range(4):
        da.run(50)
        contacts.append(a.calc.runtimes[0].table.n_active)
    # Then the law used the drift's figures (computed none itself) ...
    assert calls == []
    db.run(205)
    assert len(calls) >= 200
    # ... and the trajectories and contact histories are the same bit for bit
    assert max(contacts) > 50 and a.calc.energy_dissipated > 0
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.arrays["lsm_quat"], b.arrays["lsm_quat"])
    assert np.array_equal(a.arrays["lsm_omega"], b.arrays["lsm_omega"])
    ta, tb = a.calc.runtimes[0].table, b.calc.runtimes[0].table
    assert np.array_equal(ta.ft, tb.ft) and np.array_equal(ta.d0, tb.d0)
    assert a.calc.energy_dissipated == b.calc.energy_dissipated


def test_rotational_verlet_plain_path_is_its_general_path():
    # RotationalVerlet without clamps or damping runs fused kernels (kick and drift,
    # rotational kick and turn with 1/I in the pass, the rotations measured in the
    # drift); an empty FixAtoms sends the same heap through the general kernels
    # (damped kicks, drift, rotate_drift with a clamp mask, the law's own rotations).
    # Nothing is clamped or damped, so the arithmetic and the trajectory must be the
    # same bit for bit
    from ase.constraints import FixAtoms
    a, b = settling_heap("RotationalFriction"), settling_heap("RotationalFriction")
    b.set_constraint(FixAtoms(indices=[]))
    lsm.md.RotationalVerlet(a, timestep=0.002, guard=False).run(150)
    lsm.md.RotationalVerlet(b, timestep=0.002, guard=False).run(150)
    assert a.calc.energy_dissipated > 0
    for name in ("positions", "momenta", "lsm_quat", "lsm_omega"):
        assert np.array_equal(a.arrays[name], b.arrays[name]), name
    assert a.calc.energy_dissipated == b.calc.energy_dissipated


def test_the_guards_energy_check_after_a_step_compares_no_state():
    # Given a run with the guard's energy check every 4 steps and no observer
    atoms = granular_block()
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.05, check_interval=4)
    dyn.run(2)
    calc = atoms.calc
    calls = []
    orig = calc.check_state
    calc.check_state = lambda a, *args, **kw: (calls.append(1), orig(a, *args, **kw))[1]
    per_run = []
    for steps in (16, 32):
        checks, n0 = dyn.guard.checks, len(calls)
        dyn.run(steps)
        assert dyn.guard.checks == checks + steps // 4
        per_run.append(len(calls) - n0)
    # Then the checks ran without ASE's state comparison: a run compares the state
    # twice at its start (the guard's new reference and the first step: the user may
    # have changed the state between runs), however many checks it makes; and the
    # budget they read is the one a full query gives
    assert per_run == [2, 2]
    calc.check_state = orig
    b_full = calc.energy_budget(atoms)
    b_step = calc.energy_budget(atoms, evaluated=True)
    assert b_full == b_step and np.isfinite(b_full["total"])
