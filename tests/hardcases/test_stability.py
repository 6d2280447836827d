"""Numerical hard cases (lsm-physics.md section 5): stable, or failing cleanly.

Each test states the expected number and where it comes from.
"""
import numpy as np
import pytest

import ase_lsm as lsm
from ase_lsm.stability import exact_critical_timestep


def thermal_lattice(seed=0, n=8):
    atoms = lsm.lattice.triangular(n, n, pbc=True)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)])
    rng = np.random.default_rng(seed)
    p = rng.normal(0, 0.01, (len(atoms), 3))
    p[:, 2] = 0
    p -= p.mean(axis=0)
    atoms.set_momenta(p)
    return atoms


def energy_trace(atoms, dt, steps, every):
    out = []
    # guard off: these tests measure the (in)stability itself
    dyn = lsm.md.LSMVerlet(atoms, timestep=dt, allow_unstable_dt=True, guard=False)
    dyn.attach(lambda: out.append(atoms.get_potential_energy()
                                  + atoms.get_kinetic_energy()), interval=every)
    dyn.run(steps)
    return np.array(out)


def test_exact_limits_of_regular_lattices():
    # Bloch analysis (lsm-physics.md 2.4): 2D triangular 0.8165, FCC 0.7071 sqrt(m/k)
    a = thermal_lattice()
    assert exact_critical_timestep(a) == pytest.approx(np.sqrt(2 / 3), rel=1e-9)
    f = lsm.lattice.fcc(3, 3, 3, pbc=True)
    f.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)])
    assert exact_critical_timestep(f) == pytest.approx(np.sqrt(0.5), rel=1e-9)
    # the Gershgorin bound used by LSMVerlet is provable and below the exact limit
    dt_g = f.calc.critical_timestep(f)
    assert dt_g == pytest.approx(2 / np.sqrt(24), rel=1e-12) and dt_g < np.sqrt(0.5)


def test_dt_at_0p9_of_limit_stays_bounded_for_1e5_steps():
    atoms = thermal_lattice()
    dt = 0.9 * exact_critical_timestep(atoms)
    e = energy_trace(atoms, dt, 100_000, 1000)
    # velocity Verlet conserves a shadow energy: the true energy oscillates without
    # drift; at omega dt = 1.8 the oscillation is large but bounded. No growth: the
    # spread over the last tenth is no larger than 1.5x that over the first tenth.
    spread = lambda s: s.max() - s.min()
    assert spread(e[-10:]) <= 1.5 * spread(e[:10])
    assert np.all(np.isfinite(e))


def test_dt_just_above_limit_grows_exponentially():
    atoms = thermal_lattice()
    dt = 1.01 * exact_critical_timestep(atoms)
    e = energy_trace(atoms, dt, 3000, 100)
    assert e[-1] > 1e3 * e[0]      # the M-point mode is amplified every step


def test_stiff_bonds_k_1e6_conserve_energy_at_bounded_dt():
    atoms = lsm.lattice.fcc(3, 3, 3, pbc=True)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1e6)])
    rng = np.random.default_rng(2)
    atoms.set_momenta(rng.normal(0, 1.0, (len(atoms), 3)))
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.1 * np.sqrt(1 / 1e6))   # 0.1 sqrt(m/k)
    e0 = atoms.get_potential_energy() + atoms.get_kinetic_energy()
    dyn.run(2000)
    e1 = atoms.get_potential_energy() + atoms.get_kinetic_energy()
    # energy error of VV ~ (omega dt)^2 / 4 with omega dt <= 0.28 -> < 2%
    assert abs(e1 - e0) / e0 < 2e-2


def test_large_absolute_coordinates_do_not_change_dynamics():
    # hard case 2: translating by 1e6 spacings must not change forces beyond round-off
    def run(offset):
        atoms = lsm.lattice.fcc(3, 3, 3)
        atoms.positions += offset
        atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0, r_cut=1.5),
                                       lsm.effects.Repulsion(k=1.0)])
        rng = np.random.default_rng(3)
        atoms.set_momenta(rng.normal(0, 0.05, (len(atoms), 3)))
        lsm.md.LSMVerlet(atoms, timestep=0.05).run(400)
        return atoms.positions - offset, atoms.get_potential_energy()
    x0, e0 = run(0.0)
    x1, e1 = run(1e6)
    # float64 spacing of numbers ~1e6 is 1.2e-10: trajectories agree to ~1e-8
    assert np.abs(x1 - x0).max() < 1e-7
    assert e1 == pytest.approx(e0, rel=1e-5)


def test_polydispersity_1_to_100_radius_pairs_and_stability():
    # radii 0.01..1 (log-uniform; masses ~ R^3 span 1e6), placed without overlap,
    # moving towards each other: the neighbour list equals brute force and a run at
    # dt = 0.2 sqrt(m_min / k) conserves energy through the collisions
    rng = np.random.default_rng(4)
    box = 9.0
    pos, rad = [], []
    while len(pos) < 250:
        r = float(np.exp(rng.uniform(np.log(0.01), np.log(1.0))))
        x = rng.uniform(r, box - r, 3)
        if all(np.linalg.norm(x - y) > r + q for y, q in zip(pos, rad)):
            pos.append(x)
            rad.append(r)
    r = np.array(rad)
    atoms = lsm.lattice.make_particles(np.array(pos), r, r ** 3)
    atoms.calc = lsm.LatticeSolid([lsm.effects.Repulsion(k=1.0)], skin=0.005)
    centre = np.full(3, box / 2)
    atoms.set_momenta(-0.05 * (atoms.positions - centre) * (r ** 3)[:, None])
    atoms.get_forces()
    nl = atoms.calc.nlist
    x = atoms.positions
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    brute = {(i, j) for i, j in zip(*np.nonzero(np.triu(d < r[:, None] + r[None] + 0.005, 1)))}
    assert set(zip(nl.pi[:nl.npairs].tolist(), nl.pj[:nl.npairs].tolist())) == brute
    # no contact yet, so the provable bound is unlimited: take 0.2 sqrt(m_min / k)
    dt = 0.2 * np.sqrt((r ** 3).min() / 1.0)
    e0 = atoms.get_potential_energy() + atoms.get_kinetic_energy()
    contacts = []
    dyn = lsm.md.LSMVerlet(atoms, timestep=dt)
    dyn.attach(lambda: contacts.append(atoms.get_potential_energy() > 0), interval=50)
    dyn.run(4000)
    e1 = atoms.get_potential_energy() + atoms.get_kinetic_energy()
    assert sum(contacts) > 5                     # collisions did happen
    assert abs(e1 - e0) <= 0.02 * e0


def test_huge_overlap_warns():
    atoms = lsm.lattice.make_particles([[0, 0, 0], [0.3, 0, 0]], 0.5, 1.0)
    atoms.calc = lsm.LatticeSolid([lsm.effects.Repulsion(k=1.0)])
    with pytest.warns(RuntimeWarning, match="overlap of 0.7"):
        atoms.get_forces()


def test_particle_faster_than_skin_per_step_still_collides():
    # v dt = 1.5 x skin: the half-skin test runs before every evaluation, so the pair
    # enters the list in time. k = 1012 keeps the peak overlap ~0.1 (v_rel sqrt(mu/k)).
    skin = 0.015
    atoms = lsm.lattice.make_particles([[0, 0, 0], [3.0, 0, 0]], 0.5, 1.0)
    atoms.calc = lsm.LatticeSolid([lsm.effects.Repulsion(k=1012.5)], skin=skin)
    v = 1.5 * skin / 0.01
    atoms.set_momenta([[v, 0, 0], [-v, 0, 0]])
    lsm.md.LSMVerlet(atoms, timestep=0.01).run(150)
    p = atoms.get_momenta()
    assert p[0, 0] == pytest.approx(-v, rel=0.02)       # bounced back, e ~ 1
    assert atoms.get_distance(0, 1) > 1.0


def test_bond_family_cascade_breaks_in_one_step_and_stays_broken():
    # lsm-physics.md 4.7: uniaxial x stretch strains only x bonds (n_x^2 = 1); the
    # +-60 degree bonds get eps * cos^2(60) = eps/4. With eps above r_cut - 1 every x
    # bond breaks at the same evaluation, the others stay intact.
    atoms = lsm.lattice.triangular(12, 12, pbc=True)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0, r_cut=1.02),
                                   lsm.effects.Repulsion(k=1.0)])
    atoms.set_momenta(np.zeros((len(atoms), 3)))
    atoms.get_forces()
    t = atoms.calc.bonds
    d = atoms.positions[t.j] - atoms.positions[t.i]
    d[:, 0] -= atoms.cell[0, 0] * np.rint(d[:, 0] / atoms.cell[0, 0])
    d[:, 1] -= atoms.cell[1, 1] * np.rint(d[:, 1] / atoms.cell[1, 1])
    x_bond = np.abs(d[:, 1]) < 1e-9
    atoms.set_cell(atoms.cell * [1.03, 1, 1], scale_atoms=True)
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.05)
    dyn.run(1)
    assert np.array_equal(~t.intact, x_bond)
    assert x_bond.sum() == 144
    assert np.all(t.break_step[x_bond] == t.break_step[x_bond][0])
    # squeeze back: the broken family never re-forms, repulsion is all that acts there
    atoms.set_cell(atoms.cell * [1 / 1.03, 1, 1], scale_atoms=True)
    dyn.run(5)
    assert t.n_broken == 144


def test_particle_leaving_open_domain_is_kept_and_counted():
    atoms = lsm.lattice.fcc(2, 2, 2)
    atoms.calc = lsm.LatticeSolid([lsm.effects.Repulsion(k=1.0)])
    p = np.zeros((len(atoms), 3))
    p[0] = [-1e3, 0, 0]         # flies 5000 units away in 100 steps
    atoms.set_momenta(p)
    # guard off: it would (rightly) refuse 50 radii per step as a tunnelling risk;
    # this test is about the open domain: nothing lost, no dense grid
    lsm.md.LSMVerlet(atoms, timestep=0.05, guard=False).run(100)
    assert len(atoms) == 32
    assert atoms.positions[0, 0] < -4000
    # the list was rebuilt as it flew (half-skin rule) and, over a domain 5000 wide,
    # still holds exactly the brute-force pairs of the block left behind
    nl = atoms.calc.nlist
    assert nl.nbuilds > 10
    x, r = atoms.positions, atoms.arrays["radius"]
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    brute = set(zip(*np.nonzero(np.triu(d < r[:, None] + r[None] + nl.skin, 1))))
    nl.build(x, r, atoms.calc.box, atoms.calc.per)
    assert set(zip(nl.pi[:nl.npairs].tolist(), nl.pj[:nl.npairs].tolist())) == \
        {(int(a), int(b)) for a, b in brute}
    # (that the cell grid stays ~2N cells over such a domain is tested in
    # tests/kernels/test_neighbors.py::test_sparse_open_domain_does_not_allocate_dense_grid)


def test_stiff_and_soft_bonds_side_by_side_at_the_provable_bound():
    # k = 1e6 and k = 1 bonds in one chain-bonded lattice (per-bond stiffness in the
    # bond table): the Gershgorin bound follows the stiffest bond and lightest
    # particle, and a run at 0.5 x that bound conserves energy (VV error ~ (w dt)^2/4)
    atoms = lsm.lattice.triangular(8, 8)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)])
    atoms.get_forces()
    t = atoms.calc.bonds
    stiff = (atoms.positions[t.i, 1] == atoms.positions[t.j, 1])   # the x bonds
    t.k[stiff] = 1e6
    rng = np.random.default_rng(5)
    p = rng.normal(0, 1e-3, (len(atoms), 3))
    p[:, 2] = 0
    atoms.set_momenta(p)
    dt = atoms.calc.critical_timestep(atoms)
    # exact bound for the stiffest pair alone is 2 / sqrt(2e6) = 1.41e-3; Gershgorin
    # counts two stiff bonds per interior particle
    assert dt == pytest.approx(2 / np.sqrt(2e6 * 2 + 4 * 2), rel=1e-3)
    e0 = atoms.get_potential_energy() + atoms.get_kinetic_energy()
    es = []
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.5 * dt)
    dyn.attach(lambda: es.append(atoms.get_potential_energy()
                                 + atoms.get_kinetic_energy()), interval=100)
    dyn.run(20000)
    assert np.abs(np.array(es) - e0).max() < 0.1 * e0
