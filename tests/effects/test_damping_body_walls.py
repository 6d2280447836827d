"""Damping, body forces and walls: analytic values."""
import numpy as np
import pytest

import ase_lsm as lsm
from ase_lsm.loading import WallServo


def test_free_particle_viscous_damping_is_exact_exponential():
    atoms = lsm.lattice.make_particles([[0, 0, 0]], 0.5, 2.0)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ViscousDamping(nu=0.5)])
    atoms.set_momenta([[2.0, 0, 0]])
    ke0 = atoms.get_kinetic_energy()
    lsm.md.LSMVerlet(atoms, timestep=0.1).run(100)     # t = 10
    # dp/dt = -nu p integrated exactly: p = p0 exp(-nu t), for any nu dt
    assert atoms.get_momenta()[0, 0] == pytest.approx(2.0 * np.exp(-5.0), rel=1e-12)
    assert atoms.calc.energy_dissipated == pytest.approx(
        ke0 - atoms.get_kinetic_energy(), rel=1e-12)


def test_damping_stable_for_large_nu_dt():
    atoms = lsm.lattice.make_particles([[0, 0, 0]], 0.5, 1.0)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ViscousDamping(nu=100.0)])
    atoms.set_momenta([[1e-5, 0, 0]])                 # ESyS is explicit below 1e-3
    lsm.md.LSMVerlet(atoms, timestep=0.1).run(3)       # nu dt = 10
    assert atoms.get_momenta()[0, 0] == pytest.approx(1e-5 * np.exp(-30.0), rel=1e-12)


def test_head_on_collision_with_damping_restitution():
    # lsm-physics.md 4.4: background damping nu on both + linear repulsion: relative
    # motion x'' = -(2k/m) x - nu x' in contact, e = exp(-pi zeta / sqrt(1 - zeta^2)),
    # zeta = nu / (2 sqrt(2k/m)); k = m = 1, nu = 0.2 -> e = 0.80035 (ESyS: 0.80022)
    k, nu = 1.0, 0.2
    atoms = lsm.lattice.make_particles([[0, 0, 0], [1.2, 0, 0]], 0.5, 1.0)
    atoms.calc = lsm.LatticeSolid([lsm.effects.Repulsion(k=k),
                                   lsm.effects.ViscousDamping(nu=nu)])
    atoms.set_momenta([[0.2, 0, 0], [-0.2, 0, 0]])
    dyn = lsm.md.LSMVerlet(atoms, timestep=1e-3)
    gap, vrel = [], []

    def rec():
        gap.append(atoms.get_distance(0, 1) - 1.0)
        v = atoms.get_velocities()
        vrel.append(v[1, 0] - v[0, 0])
    dyn.attach(rec, interval=1)
    dyn.run(8000)
    gap, vrel = np.array(gap), np.array(vrel)
    inside = np.flatnonzero(gap < 0)
    v_in = vrel[inside[0] - 1]
    v_out = vrel[inside[-1] + 1]
    zeta = nu / (2 * np.sqrt(2 * k))
    e = np.exp(-np.pi * zeta / np.sqrt(1 - zeta ** 2))
    assert abs(v_out / v_in) == pytest.approx(e, abs=2e-3)


def test_gravity_force_and_potential():
    atoms = lsm.lattice.make_particles([[0, 3, 0], [1, 5, 0]], 0.25, [1.0, 2.0])
    atoms.calc = lsm.LatticeSolid([lsm.effects.Gravity(g=(0, -9.81, 0))])
    f = atoms.get_forces()
    assert f[:, 1] == pytest.approx([-9.81, -19.62])
    # potential -m g . x = m 9.81 y
    assert atoms.get_potential_energy() == pytest.approx(9.81 * 3 + 2 * 9.81 * 5)


def test_elastic_wall_force_and_recorded_reaction():
    atoms = lsm.lattice.make_particles([[0.3, 0, 0], [0.45, 2, 0], [3, 0, 0]], 0.5, 1.0)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticWall(
        "left", origin=(0, 0, 0), normal=(1, 0, 0), k=10.0)])
    f = atoms.get_forces()
    # penetrations 0.2 and 0.05 -> forces 2.0 and 0.5 along +x; third particle free
    assert f[:, 0] == pytest.approx([2.0, 0.5, 0.0])
    wall = atoms.calc.walls["left"]
    assert wall.force == pytest.approx([-2.5, 0, 0])   # sum of reactions on the wall
    assert atoms.get_potential_energy() == pytest.approx(5 * (0.04 + 0.0025))


def test_wall_moved_further_than_skin_still_meets_particles():
    atoms = lsm.lattice.make_particles([[1.0, 0, 0]], 0.5, 1.0)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticWall(
        "w", origin=(-5, 0, 0), normal=(1, 0, 0), k=10.0)])
    atoms.get_forces()
    atoms.calc.walls["w"].move_by([5.7, 0, 0])         # now penetrates by 0.2
    assert atoms.get_forces()[0, 0] == pytest.approx(2.0)


def test_bonded_wall_pulls_its_particles():
    atoms = lsm.lattice.triangular(4, 4)
    tags = np.where(atoms.positions[:, 1] < 0.1, 1, 0)
    atoms.set_tags(tags)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0),
                                   lsm.effects.BondedWall("bottom", (0, 0, 0), (0, 1, 0),
                                                          k=5.0, tags=(1,))])
    atoms.get_forces()
    atoms.calc.walls["bottom"].move_by([0.0, -0.1, 0])
    f = atoms.get_forces()
    assert f[tags == 1, 1] == pytest.approx(-0.5)    # -k (u_p - u_w) = -5 * 0.1
    assert atoms.calc.walls["bottom"].force[1] == pytest.approx(0.5 * 4)


def test_wall_mover_and_servo_hold_target():
    # a bonded column squeezed by a servo-controlled top wall: F_n -> target
    atoms = lsm.lattice.triangular(6, 10)
    top = atoms.positions[:, 1].max() + 0.5
    atoms.calc = lsm.LatticeSolid([
        lsm.effects.ElasticBond(k=100.0), lsm.effects.Repulsion(k=100.0),
        lsm.effects.ElasticWall("bottom", (0, -0.5, 0), (0, 1, 0), k=100.0),
        lsm.effects.ElasticWall("top", (0, top, 0), (0, -1, 0), k=100.0),
        lsm.effects.ViscousDamping(nu=1.0)])
    atoms.set_momenta(np.zeros((len(atoms), 3)))
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.01)
    servo = WallServo(dyn, "top", target=3.0, gain=0.01, max_speed=0.05)
    dyn.attach(servo, interval=1)
    forces = []
    dyn.attach(lambda: forces.append(servo.normal_force), interval=10)
    dyn.run(6000)
    late = np.array(forces[-100:])
    assert np.abs(late - 3.0).max() < 0.03 * 3.0       # within 3% of the target
    # the bottom wall carries the same load in equilibrium
    assert -atoms.calc.walls["bottom"].force[1] == pytest.approx(3.0, rel=0.03)


def test_scene_builds_only_listed_effects():
    atoms = lsm.lattice.triangular(6, 6)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)])
    atoms.get_forces()
    assert atoms.calc.built == {"bond_table"}
    atoms.calc = lsm.LatticeSolid([lsm.effects.Friction(k_n=1, k_s=1, mu_s=.5, mu_d=.4),
                                   lsm.effects.Gravity()])
    atoms.get_forces()
    assert atoms.calc.built == {"neighbor_list", "contact_table", "body_forces"}
    atoms.calc = lsm.LatticeSolid([lsm.effects.Repulsion(k=1.0),
                                   lsm.effects.ElasticWall("w", (0, 0, 0), (0, 1, 0), 1.0),
                                   lsm.effects.ViscousDamping(nu=0.1)])
    atoms.get_forces()
    assert atoms.calc.built == {"neighbor_list", "walls", "damping"}
    assert atoms.calc.contacts is None


def test_damping_under_plain_ase_dynamics_is_refused():
    from ase.md.verlet import VelocityVerlet
    atoms = lsm.lattice.make_particles([[0, 0, 0]], 0.5, 1.0)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ViscousDamping(nu=0.5)])
    atoms.set_momenta([[1.0, 0, 0]])
    with pytest.raises(lsm.LSMError, match="LSMVerlet"):
        VelocityVerlet(atoms, timestep=0.1).run(3)


def test_a_box_of_elastic_walls_faces_inwards():
    # Given the corners of a box
    walls = lsm.effects.ElasticWall.box((0.0, 1.0, 2.0), (4.0, 5.0, 7.0), k=10.0)
    # Then two walls per axis, labelled by axis and side, each through its face
    # with its normal into the box
    assert [w.label for w in walls] == ["x-", "x+", "y-", "y+", "z-", "z+"]
    inside = np.array([2.0, 3.0, 4.5])
    for w in walls:
        o, n = np.asarray(w.origin), np.asarray(w.normal)
        ax = "xyz".index(w.label[0])
        assert abs(n[ax]) == 1.0 and np.count_nonzero(n) == 1 and w.k == 10.0
        assert (inside - o) @ n > 0                      # the box is in front of it
        assert o[ax] == ((0.0, 1.0, 2.0) if w.label[1] == "-" else (4.0, 5.0, 7.0))[ax]
    assert [w.label for w in lsm.effects.ElasticWall.box((0, 0, 0), (1, 1, 1), 1.0,
                                                          axes="xy")] == \
        ["x-", "x+", "y-", "y+"]
    # and a box turned inside out, or unknown axes, are refused
    with pytest.raises(ValueError, match="lo < hi"):
        lsm.effects.ElasticWall.box((0, 0, 0), (1, -1, 1), 1.0)
    with pytest.raises(ValueError, match="axes"):
        lsm.effects.ElasticWall.box((0, 0, 0), (1, 1, 1), 1.0, axes="xw")
