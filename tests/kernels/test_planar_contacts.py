"""The planar frictional loop (``law_loop.frictional_loop_2d``) gives a 2D model the
3D loop's values.

In a 2D model every particle has the same z (z not periodic) and turns about z only
(quaternions (w, 0, 0, z)), so every z term the 3D loop computes is an exact zero
added to, or multiplied into, the others: trajectories, contact histories,
energies, the dissipation and the stress must be equal, not merely close (a zero's
sign may differ: compared with ``np.array_equal``, not by bytes). The reference is
the same run with the 3D loop forced (``FrictionRuntime.planar`` returning False).
"""
import numpy as np
import pytest

import ase_lsm as lsm
from ase_lsm.effects.friction import FrictionRuntime

E = lsm.effects


def packing(rotating, seed=3):
    """Polydisperse discs in a periodic box, shaken hard enough that contacts form,
    slip and are lost within the run."""
    atoms = lsm.lattice.random_packing((14.0, 12.0), 0.3, 0.6, dim=2, pbc=True,
                                       seed=seed)
    rng = np.random.default_rng(seed)
    x = atoms.positions
    x[:, :2] *= 0.985                       # overlaps: normal forces from step 0
    atoms.positions = x
    p = np.zeros((len(atoms), 3))
    p[:, :2] = rng.normal(0.0, 0.05, (len(atoms), 2)) * atoms.get_masses()[:, None]
    atoms.set_momenta(p)
    if rotating:
        w = np.zeros((len(atoms), 3))
        w[:, 2] = rng.normal(0.0, 0.3, len(atoms))
        lsm.lattice.add_rotation(atoms, omega=w)
    return atoms


def lattice_scene(rotating):
    """A compressed triangular lattice: contacts along the x axis (dy exactly 0), the
    zeros whose signs the planar loop may not reproduce."""
    atoms = lsm.lattice.triangular(12, 10)
    atoms.positions = atoms.positions * 0.99
    rng = np.random.default_rng(5)
    p = np.zeros((len(atoms), 3))
    p[::7, 0] = rng.normal(0.0, 0.02, len(p[::7]))
    atoms.set_momenta(p)
    if rotating:
        lsm.lattice.add_rotation(atoms)
    return atoms


SCENES = {
    "friction": (lambda: packing(False),
                 lambda: [E.Friction(k_n=50.0, k_s=20.0, mu_s=0.4, mu_d=0.3)]),
    "rotational": (lambda: packing(True),
                   lambda: [E.RotationalFriction(k_n=50.0, k_s=20.0, mu_s=0.4,
                                                 mu_d=0.3)]),
    "hertz": (lambda: packing(False),
              lambda: [E.HertzMindlin(E=200.0, nu=0.25, mu_s=0.4, mu_d=0.3)]),
    "lattice_rot": (lambda: lattice_scene(True),
                    lambda: [E.RotationalFriction(k_n=30.0, k_s=10.0, mu_s=0.3,
                                                  mu_d=0.2)]),
}


def run(scene, planar, steps=150):
    build, effects = SCENES[scene]
    atoms = build()
    atoms.calc = lsm.LatticeSolid(effects())
    rotating = "lsm_quat" in atoms.arrays
    dyn = (lsm.md.RotationalVerlet if rotating else lsm.md.LSMVerlet)(atoms,
                                                                      timestep=0.01)
    calls = {"planar": 0}
    real = FrictionRuntime.planar

    def chosen(ctx):
        used = planar and real(ctx)
        calls["planar"] += used
        return used
    slipping = 0
    FrictionRuntime.planar = staticmethod(chosen)
    try:
        for _ in range(steps // 10):
            dyn.run(10)
            rt = atoms.calc.runtimes[0]
            h = rt.table
            slipping += int(h.h_slip[1:h.n_active + 1].sum())
        out = {"positions": atoms.positions.copy(),
               "momenta": atoms.get_momenta(),
               "energy": atoms.get_potential_energy(),
               "stress": atoms.get_stress(voigt=False),
               "dissipated": rt.energy_dissipated,
               "pair": rt.state()["pair"]}
    finally:
        FrictionRuntime.planar = staticmethod(real)
    if rotating:
        out["quat"] = atoms.arrays["lsm_quat"].copy()
        out["omega"] = atoms.arrays["lsm_omega"].copy()
    return out, calls["planar"], slipping


@pytest.mark.parametrize("scene", sorted(SCENES))
def test_planar_loop_gives_the_3d_loops_values(scene):
    ref, n3, slips = run(scene, planar=False)
    new, n2, _ = run(scene, planar=True)
    assert n3 == 0 and n2 >= 150          # each run took the loop it was meant to
    if scene != "lattice_rot":
        # the run exercised the history: slipping contacts and lost ones
        assert slips > 0
        assert ref["dissipated"] > 0.0
    for k, v in ref.items():
        if k == "pair":
            assert set(v) == set(new[k])
            for c in v:
                assert np.array_equal(v[c], new[k][c]), (k, c)
        else:
            assert np.array_equal(v, new[k]), k
    if "quat" in ref:
        assert np.any(ref["quat"][:, 3] != 0.0)      # the discs did turn


def test_a_2d_model_refuses_orientations_out_of_its_plane():
    law = dict(k_n=50.0, k_s=20.0, mu_s=0.4, mu_d=0.3)
    atoms = packing(True)
    atoms.calc = lsm.LatticeSolid([E.RotationalFriction(**law)])
    dyn = lsm.md.RotationalVerlet(atoms, timestep=0.01)
    dyn.run(2)
    q = atoms.arrays["lsm_quat"].copy()
    q[4] = [np.cos(0.1), np.sin(0.1), 0.0, 0.0]          # tilted about x
    atoms.arrays["lsm_quat"] = q
    with pytest.raises(ValueError, match="turn out of its plane"):
        dyn.run(1)
    fresh = packing(True)
    fresh.arrays["lsm_omega"][2, 1] = 0.5                # spinning about y
    fresh.calc = lsm.LatticeSolid([E.RotationalFriction(**law)])
    with pytest.raises(ValueError, match="lsm_omega"):
        lsm.md.RotationalVerlet(fresh, timestep=0.01).run(1)


def test_turned_levers_z_is_turned_levers_of_a_rotation_about_z():
    # every angle (not only a step's small turn: there the terms that differ
    # would be lost in the sums) and in-plane levers; exact equality
    from ase_lsm.kernels.quaternion import turned_levers, turned_levers_z
    rng = np.random.default_rng(11)
    for a, sx, sy, ex, ey in zip(rng.uniform(-np.pi, np.pi, 400),
                                 *rng.normal(0.0, 1.0, (4, 400))):
        w, z = np.cos(a / 2), np.sin(a / 2)
        ref = turned_levers(w, 0.0, 0.0, z, sx, sy, 0.0, ex, ey, 0.0)
        assert ref[2] == 0.0
        assert turned_levers_z(w, z, sx, sy, ex, ey) == ref[:2]


def test_planar_turns_and_rotations_are_the_3d_ones():
    # RotationalVerlet's drift of a 2D model (integrate.turn_all_z,
    # quaternion.relative_rotations_z): the values of turn_all and
    # relative_rotations on rotations about z, small turns (the series), large ones
    # (libm), none (omega 0) and a NaN
    from ase_lsm.kernels.integrate import turn_all, turn_all_z
    from ase_lsm.kernels.quaternion import relative_rotations, relative_rotations_z
    rng = np.random.default_rng(4)
    n = 300
    a = rng.uniform(-np.pi, np.pi, n)
    q = np.zeros((n, 4))
    q[:, 0], q[:, 3] = np.cos(a / 2), np.sin(a / 2)
    w = np.zeros((n, 3))
    w[:, 2] = rng.normal(0.0, 1.0, n) * np.where(np.arange(n) % 3 == 0, 40.0, 1.0)
    w[::17, 2] = 0.0
    w[5, 2] = np.nan
    ref, new = q.copy(), q.copy()
    turn_all(ref, w, 0.05)
    turn_all_z(new, w, 0.05)
    assert np.array_equal(ref, new, equal_nan=True)
    assert np.isnan(new[5]).all() and np.array_equal(new[17], q[17])
    q_ref = q[rng.permutation(n)]
    out3, out2 = np.empty((n, 4)), np.empty((n, 4))
    relative_rotations(new, q_ref, out3)
    relative_rotations_z(new, q_ref, out2)
    assert np.array_equal(out3, out2, equal_nan=True)


def test_a_2d_model_refuses_angular_velocities_out_of_its_plane_between_runs():
    # set after the model was prepared: the integrator's check of outside changes
    # finds them (its drift of a 2D model turns about z only)
    atoms = packing(True)
    atoms.calc = lsm.LatticeSolid([E.RotationalFriction(k_n=50.0, k_s=20.0, mu_s=0.4,
                                                        mu_d=0.3)])
    dyn = lsm.md.RotationalVerlet(atoms, timestep=0.01)
    dyn.run(2)
    atoms.arrays["lsm_omega"][7, 0] = 0.2
    with pytest.raises(ValueError, match="lsm_omega"):
        dyn.run(1)
