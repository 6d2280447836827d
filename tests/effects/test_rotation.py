"""Particle rotation: rotational particles, RotationalVerlet, RotationalBond,
RotationalFriction (issue 7). Expected numbers are derived in the comments; the model is
documented in ase_lsm/effects/rotational_bond.py and docs/physics.md."""
import numpy as np
import pytest
from ase.constraints import FixAtoms
from ase.md.verlet import VelocityVerlet

import ase_lsm as lsm
from ase_lsm.lattice import add_rotation, moment_of_inertia, QUAT, OMEGA
from ase_lsm.kernels.integrate import rotate_drift


def quat_about(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.r_[np.cos(angle / 2), np.sin(angle / 2) * axis]


def angular_momentum(atoms):
    """L = sum x (x) p + I omega (about the origin)."""
    x = atoms.get_positions()
    p = atoms.get_momenta()
    i = moment_of_inertia(atoms)
    return np.cross(x, p).sum(axis=0) + (i[:, None] * atoms.arrays[OMEGA]).sum(axis=0)


def turn(atoms, rotvec):
    """Rotate every particle's orientation by its rotation vector (world frame)."""
    q = atoms.arrays[QUAT]
    rotate_drift(q, np.asarray(rotvec, float), 1.0, np.zeros(len(q), dtype=np.bool_))


# ------------------------------------------------------------ particles, integrator
def test_moment_of_inertia_sphere_3d_disc_2d():
    # I = 2/5 m R^2 (solid sphere), 1/2 m R^2 in 2D (disc, ESyS RotSphere 2D)
    a3 = lsm.lattice.make_particles([[0, 0, 0]], 0.5, 2.0)
    a2 = lsm.lattice.make_particles([[0, 0, 0]], 0.5, 2.0, dim=2)
    assert moment_of_inertia(a3)[0] == pytest.approx(0.4 * 2.0 * 0.25)
    assert moment_of_inertia(a2)[0] == pytest.approx(0.5 * 2.0 * 0.25)
    add_rotation(a2, omega=[1.0, 2.0, 3.0])
    assert a2.arrays[OMEGA].tolist() == [[0.0, 0.0, 3.0]]      # 2D: z only
    assert a2.arrays[QUAT].tolist() == [[1.0, 0.0, 0.0, 0.0]]
    # per-particle arrays travel with the particles (copies, slices)
    assert QUAT in a2.copy().arrays and OMEGA in a2[[0]].arrays


def test_free_spin_keeps_omega_energy_unit_quaternion_and_analytic_angle():
    # torque-free sphere: omega constant, E_rot = I |w|^2 / 2 constant, and the exact
    # exponential map turns q by |w| dt per step: q(t) = exp(w t) q(0)
    # (lsm-physics.md 4.6, 5.16)
    w = np.array([0.3, -0.2, 1.0])
    dt, nsteps = 0.01, 100_000
    atoms = lsm.lattice.make_particles([[0, 0, 0]], 0.5, 1.0)
    q0 = quat_about([1, 2, 3], 0.7)
    add_rotation(atoms, omega=w, quat=q0)
    atoms.calc = lsm.LatticeSolid([lsm.effects.RotationalFriction(
        k_n=10.0, k_s=5.0, mu_s=0.5, mu_d=0.5)])
    e0 = atoms.calc.energy_budget(atoms)["kinetic_rotational"]
    lsm.md.RotationalVerlet(atoms, timestep=dt).run(nsteps)
    q = atoms.arrays[QUAT][0]
    wn = np.linalg.norm(w)
    t = dt * nsteps
    qw = quat_about(w, wn * t)                       # exp(w t)
    exact = np.r_[qw[0] * q0[0] - qw[1:] @ q0[1:],
                  qw[0] * q0[1:] + q0[0] * qw[1:] + np.cross(qw[1:], q0[1:])]
    assert abs(np.linalg.norm(q) - 1.0) < 1e-12
    assert np.abs(q - exact).max() < 1e-9            # measured 1.4e-13 after 1e5 steps
    assert np.array_equal(atoms.arrays[OMEGA][0], w)
    assert atoms.calc.energy_budget(atoms)["kinetic_rotational"] == e0


def test_plain_ase_dynamics_and_lsmverlet_refuse_rotational_scenes():
    atoms = lsm.lattice.make_particles([[0, 0, 0], [1.0, 0, 0]], 0.5, 1.0)
    add_rotation(atoms, omega=[0, 0, 1.0])
    atoms.calc = lsm.LatticeSolid([lsm.effects.RotationalBond(kn=1, ks=1, kb=1,
                                                              kt=1)])
    with pytest.raises(lsm.LSMError, match="RotationalVerlet"):
        lsm.md.LSMVerlet(atoms, timestep=0.01)
    atoms.set_momenta([[0, 0.1, 0], [0, 0, 0]])
    dyn = VelocityVerlet(atoms, timestep=0.01)
    with pytest.raises(lsm.LSMError, match="RotationalVerlet"):
        dyn.run(3)


def test_rotational_scene_needs_rotational_particles_and_builds_torques():
    atoms = lsm.lattice.make_particles([[0, 0, 0], [1.0, 0, 0]], 0.5, 1.0)
    atoms.calc = lsm.LatticeSolid([lsm.effects.RotationalBond(kn=1, ks=1, kb=1,
                                                              kt=1)])
    with pytest.raises(ValueError, match="add_rotation"):
        atoms.get_forces()
    add_rotation(atoms)
    atoms.get_forces()
    assert atoms.calc.built == {"bond_table", "rotation"}
    assert atoms.calc.get_torques(atoms).shape == (2, 3)
    # a scene without rotational effects computes no torques
    plain = lsm.lattice.make_particles([[0, 0, 0], [1.0, 0, 0]], 0.5, 1.0)
    plain.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)])
    plain.get_forces()
    assert "rotation" not in plain.calc.built and "torques" not in plain.calc.results


# ----------------------------------------------------------------- RotationalBond
def random_cluster(seed=0, n=7):
    rng = np.random.default_rng(seed)
    pos = [[0, 0, 0]]
    while len(pos) < n:      # touching spheres (R = 0.5) grown at random
        d = rng.normal(size=3)
        c = np.asarray(pos[rng.integers(len(pos))]) + d / np.linalg.norm(d)
        if min(np.linalg.norm(c - np.asarray(p)) for p in pos) > 0.999:
            pos.append(c.tolist())
    atoms = lsm.lattice.make_particles(pos, 0.5, rng.uniform(0.5, 2.0, n))
    quats = rng.normal(size=(n, 4))
    add_rotation(atoms, quat=quats)
    return atoms, rng


def test_bonds_between_prerotated_particles_start_stress_free_and_are_objective():
    # bond directions are stored in the body frames (lsm-physics.md 5.18)
    atoms, rng = random_cluster(1)
    atoms.calc = lsm.LatticeSolid([lsm.effects.RotationalBond(kn=10, ks=4, kb=2, kt=1)],
                                  bond_tol=0.05)
    assert np.abs(atoms.get_forces()).max() < 1e-12
    assert np.abs(atoms.calc.get_torques(atoms)).max() < 1e-12
    assert atoms.calc.bonds.n_intact >= len(atoms) - 1
    # a rigid rotation of the whole cluster (positions and orientations) stays free
    axis = np.array([0.3, -0.5, 0.8])
    ang = 1.3
    k = axis / np.linalg.norm(axis)
    rot = (np.cos(ang) * np.eye(3) + np.sin(ang) * np.cross(np.eye(3), k)
           + (1 - np.cos(ang)) * np.outer(k, k))
    atoms.positions = atoms.positions @ rot.T
    turn(atoms, np.tile(ang * k, (len(atoms), 1)))
    assert np.abs(atoms.get_forces()).max() < 1e-12
    assert np.abs(atoms.calc.get_torques(atoms)).max() < 1e-12


def test_bond_forces_and_torques_are_energy_gradients():
    atoms, rng = random_cluster(2, n=4)
    atoms.calc = lsm.LatticeSolid([lsm.effects.RotationalBond(kn=10, ks=4, kb=2, kt=1)],
                                  bond_tol=0.05)
    atoms.get_forces()
    atoms.positions += rng.normal(scale=0.05, size=(4, 3))
    turn(atoms, rng.normal(scale=0.3, size=(4, 3)))
    f = atoms.get_forces().copy()
    tq = atoms.calc.get_torques(atoms)
    eps = 1e-6
    for a in range(4):
        for d in range(3):
            x = atoms.positions.copy()
            e = []
            for s in (1, -1):
                x[a, d] += s * eps
                atoms.positions = x
                e.append(atoms.get_potential_energy())
                x[a, d] -= s * eps
            atoms.positions = x
            assert -(e[0] - e[1]) / (2 * eps) == pytest.approx(f[a, d], abs=1e-7)
            q = atoms.arrays[QUAT].copy()
            e = []
            for s in (1, -1):
                v = np.zeros((4, 3))
                v[a, d] = s * eps
                turn(atoms, v)
                e.append(atoms.get_potential_energy())
                atoms.arrays[QUAT][:] = q
            assert -(e[0] - e[1]) / (2 * eps) == pytest.approx(tq[a, d], abs=1e-7)


def test_angular_momentum_and_energy_of_isolated_rotating_cluster_conserved():
    # forces and torques of each bond satisfy T_i + T_j = d x F_i exactly and the
    # splitting changes sum x (x) p + I w only by rounding: |dL|/|L| < 1e-8 over 1e4
    # steps (measured 1e-13). Energy: velocity Verlet, |dE/E| < 1e-3 (measured 4e-5).
    atoms, rng = random_cluster(3)
    atoms.calc = lsm.LatticeSolid([lsm.effects.RotationalBond(kn=10, ks=4, kb=2, kt=1)],
                                  bond_tol=0.05)
    spin = np.array([0.2, 0.5, -0.3])                   # rigid spin plus noise
    v = np.cross(spin, atoms.positions) + rng.normal(scale=0.05, size=(len(atoms), 3))
    atoms.set_velocities(v)
    atoms.arrays[OMEGA][:] = spin + rng.normal(scale=0.3, size=(len(atoms), 3))
    l0 = angular_momentum(atoms)
    dyn = lsm.md.RotationalVerlet(atoms, timestep=0.2 * atoms.calc.critical_timestep(atoms))
    e0 = atoms.calc.energy_budget(atoms)["total"]
    dyn.run(10_000)
    l1 = angular_momentum(atoms)
    assert np.linalg.norm(l1 - l0) / np.linalg.norm(l0) < 1e-8
    budget = atoms.calc.energy_budget(atoms)
    assert budget["kinetic_rotational"] > 0
    assert abs(budget["total"] - e0) / e0 < 1e-3
    assert atoms.calc.bonds.n_broken == 0


def cantilever(n_bonds, bond, tip_force, rotational=True, nu=0.3):
    """2D chain along x (R = 0.5, r0 = 1, m = 1), particle 0 clamped (position and
    orientation), transverse force on the tip; damped to rest."""
    pos = [[float(a), 0.0, 0.0] for a in range(n_bonds + 1)]
    atoms = lsm.lattice.make_particles(pos, 0.5, 1.0, dim=2)
    tags = np.zeros(n_bonds + 1, dtype=int)
    tags[-1] = 1
    atoms.set_tags(tags)
    atoms.set_constraint(FixAtoms(indices=[0]))
    eff = [bond, lsm.effects.ExternalForce(force=(0.0, -tip_force, 0.0), tags=(1,)),
           lsm.effects.ViscousDamping(nu=nu)]
    atoms.calc = lsm.LatticeSolid(eff)
    atoms.set_momenta(np.zeros((n_bonds + 1, 3)))
    if rotational:
        add_rotation(atoms)
        return atoms, lsm.md.RotationalVerlet
    return atoms, lsm.md.LSMVerlet


@pytest.mark.parametrize("ks_factor", [1.0, 4.0])
def test_cantilever_deflects_as_euler_bernoulli(ks_factor):
    # Small deformations: each bond is a two-node beam element with bending mode
    # (theta_i - theta_j), stiffness kb, and shear mode ((theta_i + theta_j)/2 - psi),
    # stiffness ks r0^2. With EI = kb r0 the Euler-Bernoulli (cubic Hermite) element
    # has shear-mode stiffness 12 kb, so ks = 12 kb / r0^2 is exactly Euler-Bernoulli:
    #   delta = P L^3 / (3 EI),  L = n r0;
    # otherwise (Castigliano, shear force P in every element) the shear compliance
    # adds n P r0^2 (1 / (ks r0^2) - 1 / (12 kb)).
    n, kb, p = 6, 2.0, 2e-3
    ks = ks_factor * 12.0 * kb
    bond = lsm.effects.RotationalBond(kn=200.0, ks=ks, kb=kb, kt=kb)
    atoms, dyn_cls = cantilever(n, bond, p)
    dyn = dyn_cls(atoms, timestep=0.5 * atoms.calc.critical_timestep(atoms))
    dyn.run(int(150.0 / dyn.dt))
    length = n * 1.0
    expected = p * length ** 3 / (3 * kb * 1.0) + n * p * (1 / ks - 1 / (12 * kb))
    tip = -atoms.positions[-1, 1]
    assert tip == pytest.approx(expected, rel=0.02)    # measured within 4e-4
    assert np.abs(atoms.get_velocities()).max() < 1e-3 * expected     # at rest


def test_non_rotational_chain_cannot_carry_the_tip_moment():
    # central springs only: the chain is a mechanism and swings towards the load
    n, p = 6, 2e-3
    atoms, dyn_cls = cantilever(n, lsm.effects.ElasticBond(k=200.0), p,
                                rotational=False)
    dyn = dyn_cls(atoms, timestep=0.5 * atoms.calc.critical_timestep(atoms))
    dyn.run(int(150.0 / dyn.dt))
    eb = p * n ** 3 / (3 * 2.0)                        # the rotational chain: 0.036
    assert -atoms.positions[-1, 1] > 10 * eb


KN, KS, KB, KT = 100.0, 40.0, 5.0, 3.0
FN0, FS0, MT0, MB0 = 0.5, 0.8, 0.2, 0.3


def pair_with_strengths(**strengths):
    atoms = lsm.lattice.make_particles([[0, 0, 0], [1.0, 0, 0]], 0.5, 1.0)
    add_rotation(atoms)
    atoms.calc = lsm.LatticeSolid([lsm.effects.RotationalBond(
        kn=KN, ks=KS, kb=KB, kt=KT, **strengths)])
    atoms.get_forces()
    return atoms


def pose_tension(atoms, s):            # Fn = kn s
    atoms.positions = [[0, 0, 0], [1.0 + s, 0, 0]]


def pose_shear(atoms, s):              # chord turned by g, r = r0: Fs = ks r0 sin g
    atoms.positions = [[0, 0, 0], [np.cos(s), np.sin(s), 0]]


def pose_torsion(atoms, s):            # j twisted by psi about the bond: Mt = kt sin psi
    atoms.arrays[QUAT][:] = [[1, 0, 0, 0], quat_about([1, 0, 0], s)]


def pose_bending(atoms, s):     # i, j turned by -/+ theta/2: Mb = 2 kb sin(theta/2)
    atoms.arrays[QUAT][:] = [quat_about([0, 0, 1], -s / 2), quat_about([0, 0, 1], s / 2)]


BREAK_CASES = {
    # mode: (pose, strength keyword, parameter at which the load equals the strength)
    "tension": (pose_tension, "fn_max", FN0 / KN),
    "shear": (pose_shear, "fs_max", np.arcsin(FS0 / KS)),
    "torsion": (pose_torsion, "mt_max", np.arcsin(MT0 / KT)),
    "bending": (pose_bending, "mb_max", 2 * np.arcsin(MB0 / (2 * KB))),
}


@pytest.mark.parametrize("mode", list(BREAK_CASES))
def test_rotational_bond_breaks_exactly_at_its_strength(mode):
    # criterion (Wang et al. 2006): max(Fn,0)/fn_max + Fs/fs_max + Mt/mt_max + Mb/mb_max
    # > 1; each pose loads one mode only, so the bond breaks where load = strength
    pose, key, s_star = BREAK_CASES[mode]
    strengths = {"fn_max": FN0, "fs_max": FS0, "mt_max": MT0, "mb_max": MB0}
    atoms = pair_with_strengths(**strengths)
    calc = atoms.calc
    pose(atoms, s_star * (1 - 1e-9))
    atoms.get_forces()
    load = dict(zip(("fn_max", "fs_max", "mt_max", "mb_max"), calc.bonds.load[0]))
    assert load[key] == pytest.approx(strengths[key], rel=1e-8)
    assert all(abs(v) < 1e-9 for k, v in load.items() if k != key)   # pure mode
    assert len(calc.pending_breaks) == 0
    pose(atoms, s_star * (1 + 1e-9))
    f = atoms.get_forces()
    assert len(calc.pending_breaks) == 1 and calc.bonds.intact[0]   # staged, not committed
    assert np.all(f == 0) and np.all(calc.get_torques(atoms) == 0)
    calc.commit()
    assert not calc.bonds.intact[0] and calc.bonds.break_step[0] == 0


def test_rotational_bond_breaks_at_the_combined_criterion():
    # tension at 60% of fn_max plus bending: breaks when Mb / mb_max exceeds 0.4
    atoms = pair_with_strengths(fn_max=FN0, mb_max=MB0)
    calc = atoms.calc
    theta = 2 * np.arcsin(0.4 * MB0 / (2 * KB))
    for factor, broken in ((1 - 1e-7, 0), (1 + 1e-7, 1)):
        atoms.positions = [[0, 0, 0], [1.0 + 0.6 * FN0 / KN, 0, 0]]
        pose_bending(atoms, theta * factor)
        atoms.get_forces()
        assert len(calc.pending_breaks) == broken
    # compression does not count (max(Fn, 0))
    atoms.positions = [[0, 0, 0], [1.0 - 0.6 * FN0 / KN, 0, 0]]
    atoms.get_forces()
    assert len(calc.pending_breaks) == 0


# ------------------------------------------------------------- RotationalFriction
@pytest.mark.parametrize("dim", [3, 2])
def test_sliding_sphere_starts_rolling_at_the_analytic_time(dim):
    # sphere (3D, I = 2/5 m R^2) launched sliding at v0 with no spin on a plane with
    # friction mu: rolls without slipping after t = 2 v0 / (7 mu g) at v = 5 v0 / 7,
    # losing 2/7 of its kinetic energy; disc (2D, I = 1/2 m R^2): t = v0 / (3 mu g),
    # v = 2 v0 / 3, loss 1/3 (lsm-physics.md 4.5). Plane: a fixed particle of radius
    # 1e5 (flat to 1e-5 over the path); F_n = m g.
    mu, g, v0, big = 0.3, 1.0, 1.0, 1e5
    kn = 1e4
    delta = g / kn
    atoms = lsm.lattice.make_particles([[0, -big, 0], [0, 0.5 - delta, 0]],
                                       [big, 0.5], [1e6, 1.0], dim=dim)
    atoms.set_tags([0, 1])
    atoms.set_constraint(FixAtoms(indices=[0]))
    add_rotation(atoms)
    atoms.calc = lsm.LatticeSolid([
        lsm.effects.RotationalFriction(k_n=kn, k_s=kn, mu_s=mu, mu_d=mu),
        lsm.effects.Gravity(g=(0, -g, 0), tags=(1,))], skin=0.05)
    atoms.set_momenta([[0, 0, 0], [v0, 0, 0]])
    dyn = lsm.md.RotationalVerlet(atoms, timestep=2e-4)
    e0 = atoms.calc.energy_budget(atoms)
    t_roll = []

    def slip():
        v = atoms.get_velocities()[1, 0]
        w = atoms.arrays[OMEGA][1, 2]
        if not t_roll and abs(v + 0.5 * w) < 1e-3 * v0:    # v_contact = v + w x (-R y)
            t_roll.append(dyn.get_time())
    dyn.attach(slip, interval=1)
    ratio, expect_t = (5 / 7, 2 * v0 / (7 * mu * g)) if dim == 3 else \
        (2 / 3, v0 / (3 * mu * g))
    dyn.run(int(1.5 * expect_t / dyn.dt))
    assert t_roll and t_roll[0] == pytest.approx(expect_t, rel=0.02)
    assert atoms.get_velocities()[1, 0] == pytest.approx(ratio * v0, rel=0.02)
    b = atoms.calc.energy_budget(atoms)
    lost = (1 - ratio) * 0.5 * v0 ** 2
    assert b["dissipated"] == pytest.approx(lost, rel=0.02)
    assert abs(b["total"] - e0["total"]) < 1e-3 * e0["kinetic"]


def test_rigidly_rotating_contact_keeps_its_friction_force():
    # two touching particles turning together as a rigid body: the contact points move
    # together, the spring keeps its magnitude (objectivity, lsm-physics.md 5.19)
    atoms = lsm.lattice.make_particles([[0, 0, 0], [0.98, 0.0, 0]], 0.5, 1.0)
    add_rotation(atoms)
    atoms.calc = calc = lsm.LatticeSolid([lsm.effects.RotationalFriction(
        k_n=100.0, k_s=50.0, mu_s=0.9, mu_d=0.9)])
    atoms.get_forces()
    calc.commit()
    atoms.positions = [[0, 0, 0], [0.98, 0.002, 0]]     # shear the contact
    atoms.get_forces()
    calc.commit()
    ft0 = np.linalg.norm(calc.contacts.ft[0])
    assert ft0 == pytest.approx(50.0 * 0.002, rel=1e-3)
    ang = 0.01
    for step in range(1, 100):
        a = step * ang
        x1 = np.array([0.98 * np.cos(a) - 0.002 * np.sin(a),
                       0.98 * np.sin(a) + 0.002 * np.cos(a), 0])
        atoms.positions = [[0, 0, 0], x1]
        turn(atoms, [[0, 0, ang], [0, 0, ang]])
        atoms.get_forces()
        calc.commit()
    ft = calc.contacts.ft[0]
    assert np.linalg.norm(ft) == pytest.approx(ft0, rel=1e-9)
    n = atoms.positions[1] / np.linalg.norm(atoms.positions[1])
    assert abs(ft @ n) < 1e-12 * ft0                   # still tangential


# ----------------------------------------------------------------------- time step
def test_rotational_timestep_bound_is_safe_and_checked():
    # periodic triangular lattice of discs with ks = kn: exact omega_max^2 = 24 k/m
    # (uniform spin mode, lsm-physics.md 2.4); the translational bound (12 k/m) would
    # be unsafe. The rotational Gershgorin bound (I and lever arms) must lie below the
    # exact limit, and RotationalVerlet refuses a larger dt.
    atoms = lsm.lattice.triangular(4, 4, pbc=True)
    add_rotation(atoms)
    atoms.calc = calc = lsm.LatticeSolid([lsm.effects.RotationalBond(
        kn=1.0, ks=1.0, kb=0.0, kt=0.0)])
    dt_bound = calc.critical_timestep(atoms)
    # exact limit from the Hessian in (x, y, theta_z), by central differences
    n = len(atoms)
    m = np.r_[atoms.get_masses(), atoms.get_masses(), moment_of_inertia(atoms)]
    eps = 1e-6
    hess = np.zeros((3 * n, 3 * n))
    for a in range(n):
        for d in range(3):
            cols = []
            for sgn in (1, -1):
                if d < 2:
                    x = atoms.positions.copy()
                    x[a, d] += sgn * eps
                    atoms.positions = x
                else:
                    v = np.zeros((n, 3))
                    v[a, 2] = sgn * eps
                    q = atoms.arrays[QUAT].copy()
                    turn(atoms, v)
                f = atoms.get_forces()
                t = calc.get_torques(atoms)
                cols.append(np.r_[f[:, 0], f[:, 1], t[:, 2]])
                if d < 2:
                    x[a, d] -= sgn * eps
                    atoms.positions = x
                else:
                    atoms.arrays[QUAT][:] = q
            hess[:, d * n + a] = -(cols[0] - cols[1]) / (2 * eps)
    w2 = np.linalg.eigvalsh(hess / np.sqrt(np.outer(m, m))).max()
    assert w2 == pytest.approx(24.0, rel=1e-5)
    dt_exact = 2 / np.sqrt(w2)                        # 0.408
    assert dt_bound <= dt_exact
    assert dt_bound > 0.5 * dt_exact                  # measured 0.765 of exact
    with pytest.raises(ValueError, match="stability bound"):
        lsm.md.RotationalVerlet(atoms, timestep=1.01 * dt_bound)


# ------------------------------------------------------------------ energy budget
def test_energy_budget_closes_with_breaking_rotational_bonds_and_friction():
    # FCC block of pre-rotated spheres, random velocities and spins: almost every
    # bond breaks (in tension, shear, bending, torsion, also under compression, where
    # the contact law takes over the normal energy: RotationalBondRuntime.break_energy).
    # kinetic + rotational + potential + released + dissipated is conserved; residual
    # measured 1.1e-3 at dt = 0.1 dt_crit, 3e-4 at 0.05 (second order in dt for the
    # breaks; friction contacts that separate add the O(dt) term of Friction).
    atoms = lsm.lattice.fcc(3, 3, 3)
    rng = np.random.default_rng(1)
    add_rotation(atoms, quat=np.random.default_rng(0).normal(size=(len(atoms), 4)))
    atoms.calc = lsm.LatticeSolid([
        lsm.effects.RotationalBond(kn=10, ks=4, kb=1, kt=1, fn_max=0.3, fs_max=0.3,
                                   mb_max=0.2, mt_max=0.2),
        lsm.effects.RotationalFriction(k_n=10, k_s=4, mu_s=0.5, mu_d=0.4)])
    atoms.set_velocities(rng.normal(scale=0.15, size=(len(atoms), 3)))
    atoms.arrays[OMEGA][:] = rng.normal(scale=0.3, size=(len(atoms), 3))
    dyn = lsm.md.RotationalVerlet(atoms, timestep=0.1 * atoms.calc.critical_timestep(atoms))
    e0 = atoms.calc.energy_budget(atoms)["total"]
    dyn.run(int(20 / dyn.dt))
    b = atoms.calc.energy_budget(atoms)
    assert atoms.calc.bonds.n_broken > 0.9 * len(atoms.calc.bonds)
    assert b["released"] > 0 and b["dissipated"] > 0
    assert abs(b["total"] - e0) / e0 < 3e-3
    assert b["released"] == pytest.approx(atoms.calc.bonds.e_released.sum())


def test_viscous_damping_damps_spin_and_counts_the_energy():
    # omega <- omega exp(-nu dt) each step: E_rot(t) = E_rot(0) exp(-2 nu t), and the
    # removed energy is added to the dissipated energy
    nu, dt, n = 0.5, 0.01, 200
    atoms = lsm.lattice.make_particles([[0, 0, 0]], 0.5, 1.0)
    add_rotation(atoms, omega=[0.0, 2.0, 1.0])
    atoms.calc = lsm.LatticeSolid([
        lsm.effects.RotationalFriction(k_n=10.0, k_s=5.0, mu_s=0.5, mu_d=0.5),
        lsm.effects.ViscousDamping(nu=nu)])
    e0 = atoms.calc.energy_budget(atoms)["kinetic_rotational"]
    lsm.md.RotationalVerlet(atoms, timestep=dt).run(n)
    b = atoms.calc.energy_budget(atoms)
    assert b["kinetic_rotational"] == pytest.approx(e0 * np.exp(-2 * nu * dt * n),
                                                    rel=1e-12)
    assert b["total"] == pytest.approx(e0, rel=1e-12)


def test_calculators_that_bypass_the_serial_rotation_path_refuse_rotation():
    # a subclass with its own calculate() must declare routes_rotation = True
    # (ParallelLatticeSolid does: its ghosts carry orientations)
    class Other(lsm.LatticeSolid):
        def calculate(self, *args, **kwargs):
            super().calculate(*args, **kwargs)

    with pytest.raises(NotImplementedError, match="rotational"):
        Other([lsm.effects.RotationalBond(kn=1, ks=1, kb=1, kt=1)])


def test_rotational_verlet_keeps_ase_observers_and_trajectories(tmp_path):
    from ase.io import read
    atoms = lsm.lattice.make_particles([[0, 0, 0], [1.0, 0, 0]], 0.5, 1.0)
    add_rotation(atoms, omega=[[0, 0, 0.5], [0, 0, -0.5]])
    atoms.calc = lsm.LatticeSolid([lsm.effects.RotationalBond(kn=10, ks=4, kb=1,
                                                              kt=1)])
    path = str(tmp_path / "rot.traj")
    dyn = lsm.md.RotationalVerlet(atoms, timestep=0.01, trajectory=path)
    seen = []
    dyn.attach(lambda: seen.append(atoms.arrays[OMEGA][0, 2]), interval=2)
    dyn.run(10)
    assert len(read(path, ":")) == 11 and len(seen) == 6
    assert atoms.calc.nsteps == 10 == dyn.nsteps     # the same step count
    assert seen[-1] != seen[0]              # the bond's bending moment acted
