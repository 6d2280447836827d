"""HertzMindlin against Hertz impact theory (Johnson, Contact Mechanics 1985, 11.4).

Two equal spheres (R = 0.5, m = 1) collide head on at approach speed v. Hertz theory
gives the contact duration 2.868 (m*^2 / (R* E*^2 v))^(1/5), the largest overlap
(15 m* v^2 / (16 E* sqrt(R*)))^(2/5) and restitution 1 (elastic), with
m* = m/2, R* = R/2, E* = E / (2 (1 - nu^2)).
"""
import numpy as np
import pytest

import ase_lsm as lsm


def collide(v, E=1000.0, nu=0.3, steps_per_contact=4000, rotational=False):
    R, m = 0.5, 1.0
    cls = lsm.effects.RotationalHertzMindlin if rotational else lsm.effects.HertzMindlin
    eff = cls(E=E, nu=nu, mu_s=0.5, mu_d=0.4)
    atoms = lsm.lattice.make_particles([[0, 0, 0], [1.1, 0, 0]], R, m)
    atoms.set_velocities([[v / 2, 0, 0], [-v / 2, 0, 0]])
    if rotational:
        lsm.lattice.add_rotation(atoms)
    atoms.calc = lsm.LatticeSolid([eff])
    es, rs, ms = eff.e_star, R / 2, m / 2
    T = 2.868 * (ms ** 2 / (rs * es ** 2 * v)) ** 0.2
    dmax = (15 * ms * v ** 2 / (16 * es * np.sqrt(rs))) ** 0.4
    dt = T / steps_per_contact
    dyn = (lsm.md.RotationalVerlet if rotational else lsm.md.LSMVerlet)(atoms, dt)
    touching, deepest = 0, 0.0
    for _ in range(int((0.1 / v + 1.5 * T) / dt)):
        dyn.run(1)
        d = 2 * R - np.linalg.norm(atoms.positions[1] - atoms.positions[0])
        if d > 0:
            touching += 1
            deepest = max(deepest, d)
    vel = atoms.get_velocities()
    return touching * dt, T, deepest, dmax, (vel[1, 0] - vel[0, 0]) / v, dt


@pytest.mark.parametrize("v", [0.2, 1.0])
def test_head_on_collision_follows_hertz_theory(v):
    t, T, d, dmax, e, dt = collide(v)
    # duration: counted in whole steps, so to dt (1/4000 of T) plus O(dt^2)
    assert abs(t - T) <= 2 * dt
    # largest overlap: sampled every step near the peak, O(dt^2) relative
    assert abs(d / dmax - 1) < 1e-6
    # elastic: the spheres separate with the approach speed (restitution 1)
    assert abs(e - 1) < 1e-6


def test_rotational_variant_collides_the_same_way_head_on():
    # a head-on impact exerts no tangential force: rotation changes nothing
    t, T, d, dmax, e, dt = collide(0.5, rotational=True, steps_per_contact=2000)
    assert abs(t - T) <= 2 * dt
    assert abs(d / dmax - 1) < 1e-5 and abs(e - 1) < 1e-6


def test_bad_parameters_are_refused_naming_them():
    with pytest.raises(ValueError, match="HertzMindlin.nu"):
        lsm.effects.HertzMindlin(E=1.0, nu=0.5, mu_s=0.5, mu_d=0.4)
    with pytest.raises(ValueError, match="HertzMindlin.E"):
        lsm.effects.HertzMindlin(E=-1.0, nu=0.2, mu_s=0.5, mu_d=0.4)
    with pytest.raises(ValueError, match="mu_d"):
        lsm.effects.HertzMindlin(E=1.0, nu=0.2, mu_s=0.3, mu_d=0.4)
