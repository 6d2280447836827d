"""ElasticWall tests only the particles that can touch it (a candidate list tied to
the Verlet list), bit for bit the full scan of every selected particle.

A particle is at most half a skin from its position at the list's last build, so
one that was more than two skins beyond touching a wall when the candidates were
listed cannot touch it until the list is rebuilt or the wall moves a skin towards
the sample; the list is made again then (``ElasticWallRuntime._candidates``)."""
import hashlib

import numpy as np
import pytest

import ase_lsm as lsm
import ase_lsm.effects.walls as walls_mod
from ase_lsm.lattice import add_rotation
from ase_lsm.loading import WallMover, WallServo


def boxed_sample(rotating):
    """A small random packing between six ElasticWalls, grains touching by friction
    (rotating: the rock of examples/rock_compression_3d.py, cemented bonds that
    break, viscous damping)."""
    atoms = lsm.lattice.random_packing((5.0, 5.0, 8.0), 0.4, 0.6, dim=3, seed=3)
    x, r = atoms.positions, atoms.arrays["radius"]
    lo, hi = (x - r[:, None]).min(axis=0), (x + r[:, None]).max(axis=0)
    e = lsm.effects
    walls = e.ElasticWall.box(lo, hi, k=10.0)
    if rotating:
        add_rotation(atoms)
        eff = [e.RotationalBond(kn=1.0, ks=0.4, kb=0.05, kt=0.05, fn_max=0.01,
                                fs_max=0.01),
               e.RotationalFriction(k_n=1.0, k_s=0.4, mu_s=0.6, mu_d=0.5),
               *walls, e.ViscousDamping(nu=0.05)]
        atoms.calc = lsm.LatticeSolid(eff, bond_tol=0.2)
    else:
        atoms.set_velocities(np.random.default_rng(1).normal(0.0, 0.05,
                                                            (len(atoms), 3)))
        atoms.calc = lsm.LatticeSolid([e.Friction(k_n=1.0, k_s=0.3, mu_s=0.5,
                                                  mu_d=0.5), *walls])
    return atoms, hi[2] - lo[2]


def run(candidates, rotating, monkeypatch):
    """The sample squeezed by the top wall (and, rotating, servoed sides); halfway
    the top wall jumps 3 skins into the sample at once. Returns the run's
    fingerprint and how often the candidates were listed."""
    listed = []
    real = walls_mod.wall_candidates

    def counting(*args):
        rows = real(*args)
        listed.append(len(rows))
        return rows

    monkeypatch.setattr(walls_mod, "wall_candidates", counting)
    if not candidates:
        monkeypatch.setattr(walls_mod.ElasticWallRuntime, "use_candidates", False)
    atoms, height = boxed_sample(rotating)
    calc = atoms.calc
    cls = lsm.md.RotationalVerlet if rotating else lsm.md.LSMVerlet
    dyn = cls(atoms, timestep=0.05)
    dyn.attach(WallMover(dyn, "z+", velocity=(0, 0, -0.02 * height), ramp=20),
               interval=1)
    if rotating:
        for s in "-+":
            dyn.attach(WallServo(dyn, "x" + s, target=0.01, gain=0.02,
                                 max_speed=0.01), interval=1)
    dyn.run(150)
    top = calc.walls["z+"]
    top.origin[2] -= 3.0 * calc.nlist.skin          # a jump (lsm-physics.md 5.10)
    dyn.run(150)
    h = hashlib.sha256(atoms.positions.tobytes() + atoms.get_momenta().tobytes()
                       + calc.get_forces(atoms).tobytes()).hexdigest()
    out = {"hash": h, "n": len(atoms), "listed": listed,
           "rebuilds": calc.nlist.nbuilds}
    for lab, w in calc.walls.items():
        out[lab] = (w.force.copy(), w.work, w.energy)
    return out


@pytest.mark.parametrize("rotating", [False, True])
def test_wall_candidates_give_the_full_scan_bit_for_bit(rotating, monkeypatch):
    # Given a packing squeezed between six walls, a wall jumping three skins at once
    near = run(True, rotating, monkeypatch)
    monkeypatch.undo()
    full = run(False, rotating, monkeypatch)
    # Then testing only the candidates gives the run of testing every particle:
    # positions, momenta, forces, every wall's force, work and energy
    assert near["hash"] == full["hash"]
    for lab in ("x-", "x+", "y-", "y+", "z-", "z+"):
        f1, w1, e1 = near[lab]
        f2, w2, e2 = full[lab]
        assert np.array_equal(f1, f2) and w1 == w2 and e1 == e2
    assert near["z+"][2] > 0.0                      # the top wall does press
    # and the candidates were a fraction of the particles, listed again as the
    # list was rebuilt and the wall moved (the full scan lists none)
    assert full["listed"] == []
    assert near["rebuilds"] > 3
    assert len(near["listed"]) >= 6 * near["rebuilds"]
    assert max(near["listed"]) < 0.5 * near["n"]


def test_walls_without_a_pair_list_test_every_particle():
    # Given a bonded block (no contact law: no Verlet list) and a wall
    atoms = lsm.lattice.fcc(3, 3, 3)
    z = atoms.positions[:, 2]
    r = atoms.arrays["radius"]
    calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0),
                             lsm.effects.ElasticWall("top",
                                                     origin=(0, 0, (z + r).max()),
                                                     normal=(0, 0, -1), k=10.0)])
    atoms.calc = calc
    atoms.get_forces()
    assert calc.nlist is None
    # When the wall jumps deep into the block in one go
    calc.walls["top"].origin[2] -= 1.5
    f = atoms.get_forces()
    # Then every particle it reaches is pushed (each selected one is tested)
    reached = (z + r) > (z + r).max() - 1.5
    assert np.all(f[reached, 2] < 0) and np.count_nonzero(reached) > 9


def test_a_particle_at_an_unknown_distance_is_a_candidate():
    # as in the full scan, where its NaN force stops the run
    from ase_lsm.kernels.particle_loop import wall_candidates
    x = np.array([[0.0, 5.0, 0.0], [0.0, np.nan, 0.0], [0.0, 0.6, 0.0]])
    rows = wall_candidates(x, np.full(3, 0.5), np.ones(3, dtype=bool),
                           np.zeros(3), np.array([0.0, 1.0, 0.0]), 0.3)
    assert rows.tolist() == [1, 2]
