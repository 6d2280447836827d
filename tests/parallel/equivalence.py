"""Serial-versus-parallel equivalence cases, run under mpiexec by test_mpi.py.

    mpiexec -n 2 python tests/parallel/equivalence.py CASE

Every rank builds and runs the serial reference itself (small systems), then the
distributed run; rank 0 compares by global id and prints one ``RESULT CASE ...`` line.
A failed check raises, which (abort hook) ends the whole job with a non-zero code.
``python tests/parallel/equivalence.py warm`` (one process, no mpiexec) compiles the
numba kernels before ranks start, so that two ranks never cold-compile at once.
"""
import json
import sys

import numpy as np
from ase.md.verlet import VelocityVerlet

import ase_lsm as lsm
from ase_lsm.loading import WallMover, WallServo
from ase_lsm.parallel import (distribute, gather_atoms, gather_bonds, gather_forces,
                              world)
from ase_lsm.parallel.gather import _gather_rows

#: serial and parallel sum every particle's forces in the same order (bonds by id,
#: contacts in the pair list's canonical order by id): equal bit for bit. Only sums
#: over ranks (energies, stress, wall forces: Allreduce) keep a rounding tolerance.
FORCE_TOL = 0.0


def thermal(atoms, sigma, seed, dim=2):
    n = atoms.get_global_number_of_atoms() if hasattr(atoms, "parallel") else len(atoms)
    rng = np.random.default_rng(seed)
    p = rng.normal(0.0, sigma, (n, 3))
    if dim == 2:
        p[:, 2] = 0.0
    atoms.set_momenta(p[atoms.arrays["lsm_id"]])


def perturb(atoms, amp, seed, dim=2):
    n = atoms.get_global_number_of_atoms() if hasattr(atoms, "parallel") else len(atoms)
    rng = np.random.default_rng(seed)
    d = rng.uniform(-amp, amp, (n, 3))
    if dim == 2:
        d[:, 2] = 0.0
    atoms.positions = atoms.positions + d[atoms.arrays["lsm_id"]]


def compare(name, make_atoms, make_effects, steps=100, dt=0.05, amp=0.02, sigma=0.0,
            dyn="lsm", grid=None, setup=None, calc_kw=None, expect_broken=None,
            expect_migration=False, pos_tol=0.0, expect_cross=False, dim=None,
            expect_dissipation=False, perturb_fn=None, loaders=None,
            expect_held_migration=False):
    """...; ``loaders(dyn)`` attaches wall loaders (WallMover, WallServo): then the
    history of every wall (force, energy, work, origin after each step) is recorded
    on every rank and must be the same on all ranks (bitwise) and match serial."""
    comm = world()
    rank = comm.Get_rank()
    calc_kw = calc_kw or {}
    runs = {}
    for mode in ("serial", "parallel"):
        atoms = make_atoms()
        dim = int(atoms.info.get("lsm_dim", 3)) if dim is None else dim
        if mode == "parallel":
            atoms = distribute(atoms, grid=grid)
        atoms.calc = lsm.LatticeSolid(make_effects(), **calc_kw)
        atoms.get_forces()                   # bonds are made at the lattice positions
        (perturb_fn or perturb)(atoms, amp, 1, dim)
        f0 = atoms.get_forces()
        e0 = atoms.get_potential_energy()
        s0 = atoms.get_stress()
        if sigma:
            thermal(atoms, sigma, 2, dim)
        else:
            atoms.set_momenta(np.zeros((len(atoms), 3)))
        if setup is not None:
            setup(atoms)
        ids0 = atoms.arrays["lsm_id"].copy()
        if mode == "parallel":
            fg = gather_forces(atoms)
        else:
            fg = (ids0, f0)
        rot = "lsm_quat" in atoms.arrays
        if rot:
            tg = torques_by_id(atoms, mode)
        if dyn == "rot":
            d = lsm.md.RotationalVerlet(atoms, timestep=dt)
        elif dyn == "lsm":
            d = lsm.md.LSMVerlet(atoms, timestep=dt)
        else:
            d = VelocityVerlet(atoms, timestep=dt)
        hist = []
        if loaders is not None:
            loaders(d)
            calc = atoms.calc

            def record():
                hist.append([np.concatenate([w.force, [w.energy, w.work], w.origin])
                             for w in calc.walls.values()])
            d.attach(record, interval=1)
        d.run(steps)
        hist = np.array(hist)
        e1 = atoms.get_potential_energy() + atoms.get_kinetic_energy()
        erot = budget = None
        if rot:   # global values (collective): rotational kinetic energy, budget total
            b = atoms.calc.energy_budget(atoms)
            erot, budget = b["kinetic_rotational"], b["total"]
            tg = (tg, torques_by_id(atoms, mode))    # first evaluation, last step
        if mode == "parallel":
            final = gather_atoms(atoms)
            bonds = gather_bonds(atoms.calc) if atoms.calc.bonds is not None else None
            moved = np.setdiff1d(atoms.arrays["lsm_id"], ids0).size
            moved = int(comm.allreduce(moved))     # setup-free summary, after the run
            came = ~np.isin(atoms.arrays["lsm_id"], ids0)
            moved_held = int(comm.allreduce(int((came & (atoms.get_tags() != 0)).sum())))
            hists = comm.gather(hist)
            if rank == 0:
                for r, h in enumerate(hists):
                    assert np.array_equal(h, hist), \
                        f"{name}: wall history of rank {r} differs from rank 0's"
            runs[mode] = dict(f=fg, e0=e0, s0=s0, e1=e1, atoms=final, bonds=bonds,
                              moved=moved, nrebuilds=atoms.calc.nrebuilds,
                              nbroken=atoms.calc.get_number_of_broken_bonds(),
                              n_local=len(atoms), n_ghost=atoms.calc.n_ghost,
                              grid=tuple(int(g) for g in atoms.domain.grid),
                              domain=atoms.domain,
                              released=atoms.calc.energy_released,
                              dissipated=atoms.calc.energy_dissipated,
                              hist=hist, moved_held=moved_held, t=tg if rot else None,
                              erot=erot, budget=budget)
        else:
            b = atoms.calc.bonds
            runs[mode] = dict(f=fg, e0=e0, s0=s0, e1=e1, atoms=atoms,
                              bonds=b.as_dict() if b is not None else None,
                              nbroken=b.n_broken if b is not None else 0,
                              released=atoms.calc.energy_released,
                              dissipated=atoms.calc.energy_dissipated, hist=hist,
                              t=tg if rot else None, erot=erot, budget=budget)
    counts = comm.gather((runs["parallel"]["n_local"], runs["parallel"]["n_ghost"]))
    if rank != 0:
        return
    s, p = runs["serial"], runs["parallel"]
    ids, fp = p["f"]
    fs = s["f"][1]
    scale = np.abs(fs).max()
    assert scale > 0, "the test needs non-zero forces"
    ferr = np.abs(fp - fs[ids]).max() / scale
    assert len(ids) == len(fs) and np.array_equal(ids, np.arange(len(fs)))
    assert ferr <= FORCE_TOL, f"{name}: first-step forces differ by {ferr:.3g} (rel)"
    eerr = abs(p["e0"] - s["e0"]) / max(abs(s["e0"]), 1e-300)
    assert eerr <= 1e-12, f"{name}: energy differs by {eerr:.3g}"
    serr = np.abs(p["s0"] - s["s0"]).max() / max(np.abs(s["s0"]).max(), 1e-300)
    assert serr <= 1e-12, f"{name}: stress differs by {serr:.3g}"
    sa, pa = s["atoms"], p["atoms"]
    xerr = np.abs(pa.positions - sa.positions).max()
    perr = np.abs(pa.get_momenta() - sa.get_momenta()).max()
    assert xerr <= pos_tol and perr <= pos_tol, \
        f"{name}: after {steps} steps positions differ by {xerr:.3g}, momenta {perr:.3g}"
    rot_msg = ""
    if s["t"] is not None:
        terrs = []
        for ts, tp in zip(s["t"], p["t"]):
            tscale = np.abs(ts).max()
            terrs.append(np.abs(tp - ts).max() / tscale if tscale > 0
                         else float(np.abs(tp).max()))
        terr, terr_n = terrs
        # (a fresh friction contact has no shear spring: torques may start at zero)
        assert np.abs(s["t"][1]).max() > 0, f"{name}: the test needs non-zero torques"
        assert terr <= FORCE_TOL and terr_n <= FORCE_TOL, \
            f"{name}: torques differ by {terr:.3g} (first) {terr_n:.3g} (last step)"
        qerr = np.abs(pa.arrays["lsm_quat"] - sa.arrays["lsm_quat"]).max()
        werr = np.abs(pa.arrays["lsm_omega"] - sa.arrays["lsm_omega"]).max()
        assert qerr <= pos_tol and werr <= pos_tol, \
            f"{name}: after {steps} steps quaternions differ by {qerr:.3g}, omega {werr:.3g}"
        assert np.abs(sa.arrays["lsm_omega"]).max() > 0, f"{name}: nothing rotated"
        rerr = abs(p["erot"] - s["erot"]) / max(abs(s["erot"]), 1e-300)
        berr = abs(p["budget"] - s["budget"]) / max(abs(s["budget"]), 1e-300)
        assert rerr <= 1e-10 and berr <= 1e-10, \
            f"{name}: rotational kinetic energy differs by {rerr:.3g}, budget {berr:.3g}"
        rot_msg = (f" torque_err={terr:.3g} torque_err_last={terr_n:.3g} quat_err={qerr:.3g} omega_err={werr:.3g}"
                   f" erot_err={rerr:.3g} budget_err={berr:.3g}")
    nb = 0
    if s["bonds"] is not None:
        sb, pb = s["bonds"], p["bonds"]
        for c in ("id_i", "id_j", "intact", "break_step", "r0"):
            assert np.array_equal(sb[c], pb[c]), f"{name}: bond column {c} differs"
        nb = int((~sb["intact"]).sum())
        assert p["nbroken"] == nb, (p["nbroken"], nb)
        rel = abs(p["released"] - s["released"]) / max(s["released"], 1e-300)
        assert rel <= 1e-12, f"{name}: energy_released differs by {rel:.3g}"
    if expect_broken is not None:
        lo, hi = expect_broken
        assert lo <= nb <= hi, f"{name}: {nb} broken bonds, expected {lo}..{hi}"
        steps_seen = np.unique(sb["break_step"][~sb["intact"]])
        assert len(steps_seen) >= 3, f"{name}: bonds broke at steps {steps_seen}"
    if expect_cross:
        # every broken bond joins particles that started on different ranks
        x0 = make_atoms().positions
        own = p["domain"].owner(x0)
        br = ~sb["intact"]
        cross = own[sb["id_i"][br]] != own[sb["id_j"][br]]
        assert cross.all() and br.any(), f"{name}: broken bonds not on the rank boundary"
    if expect_migration:
        assert p["moved"] > 0, f"{name}: no particle migrated"
    derr = abs(p["dissipated"] - s["dissipated"]) / max(abs(s["dissipated"]), 1e-300)
    assert derr <= 1e-10, f"{name}: energy_dissipated differs by {derr:.3g}"
    if expect_dissipation:
        assert s["dissipated"] > 0, f"{name}: nothing was dissipated"
    eerr1 = abs(p["e1"] - s["e1"]) / max(abs(s["e1"]), 1e-300)
    assert eerr1 <= 1e-10, f"{name}: final energy differs by {eerr1:.3g}"
    walls = ""
    if loaders is not None:
        hs, hp = s["hist"], p["hist"]
        assert hs.shape == hp.shape and len(hs) >= steps, (hs.shape, hp.shape)
        fs_w, fp_w = hs[..., :3], hp[..., :3]
        ws, wp = hs[..., 4], hp[..., 4]
        fw_err = np.abs(fp_w - fs_w).max() / max(np.abs(fs_w).max(), 1e-300)
        ww_err = np.abs(wp - ws).max() / max(np.abs(ws).max(), 1e-300)
        ow_err = np.abs(hp[..., 5:] - hs[..., 5:]).max()
        assert np.abs(fs_w).max() > 0 and np.abs(ws).max() > 0, \
            f"{name}: the walls did no work"
        # (a servo moves its wall by the force summed over ranks: rounding)
        assert fw_err <= 1e-9 and ww_err <= 1e-9 and ow_err <= 1e-9, \
            f"{name}: wall force history differs by {fw_err:.3g}, work {ww_err:.3g}, " \
            f"origin {ow_err:.3g}"
        walls = (f" wall_force_err={fw_err:.3g} wall_work_err={ww_err:.3g} "
                 f"wall_origin_err={ow_err:.3g} moved_held={p['moved_held']} "
                 f"final_wall_force={json.dumps(hs[-1, :, :3].tolist())} "
                 f"wall_work={json.dumps(hs[-1, :, 4].tolist())}").replace(", ", ",")
    if expect_held_migration:
        assert p["moved_held"] > 0, f"{name}: no held (tagged) particle migrated"
    print(f"RESULT {name} ranks={comm.Get_size()} grid={p['grid']} "
          f"N={len(fs)} force_err={ferr:.3g} energy_err={eerr:.3g} stress_err={serr:.3g}"
          f" steps={steps} pos_err={xerr:.3g} broken={nb} migrated={p['moved']} "
          f"dissipated={s['dissipated']:.4g} "
          f"rebuilds={p['nrebuilds']} local_ghost={counts}{walls}{rot_msg}", flush=True)


def torques_by_id(atoms, mode):
    """Torques of the last evaluation in global id order (on rank 0 under MPI)."""
    t = atoms.calc.results["torques"]
    ids = atoms.arrays["lsm_id"]
    if mode != "parallel":
        return t[np.argsort(ids)].copy()
    got = _gather_rows(world(), {"t": t, "lsm_id": ids})
    return None if got is None else got["t"][np.argsort(got["lsm_id"])]


def bonds_only(r_cut=None):
    return lambda: [lsm.effects.ElasticBond(k=1.0, r_cut=r_cut)]


def bonds_rep(r_cut=1.02):
    return lambda: [lsm.effects.ElasticBond(k=1.0, r_cut=r_cut),
                    lsm.effects.Repulsion(k=1.0)]


def random_gas():
    rng = np.random.default_rng(5)
    n, box = 500, np.array([30.0, 30.0, 1.0])
    pos = rng.uniform(0, 1, (n, 3)) * box
    pos[:, 2] = 0.0
    rad = rng.uniform(0.3, 0.6, n)
    return lsm.lattice.make_particles(pos, rad, 1.0, cell=box, pbc=(True, True, False),
                                      dim=2)


def block(atoms):
    """A moving block: everything drifts at +x through the periodic rank boundaries,
    the particles with x < 8 faster (the lattice shears)."""
    ids = atoms.arrays["lsm_id"]
    x0 = lsm.lattice.triangular(32, 16, pbc=True).positions[ids]
    p = atoms.get_momenta()
    p[:, 0] += 0.6
    p[x0[:, 0] < 8.0, 0] += 0.4
    atoms.set_momenta(p)


def pull_apart(atoms):
    """Left half moves -x, right half +x: the bonds across x = 16 (the cut) break."""
    ids = atoms.arrays["lsm_id"]
    x0 = lsm.lattice.triangular(32, 8).positions[ids]
    p = np.zeros((len(atoms), 3))
    p[:, 0] = np.where(x0[:, 0] < 16.0, -0.1, 0.1)
    atoms.set_momenta(p)


CASES = {
    "bonded2d": lambda: compare("bonded2d", lambda: lsm.lattice.triangular(32, 24),
                                bonds_only(), steps=100),
    "bonded3d": lambda: compare("bonded3d", lambda: lsm.lattice.fcc(6, 4, 4),
                                bonds_only(1.05), steps=60, dt=0.05, amp=0.01),
    "periodic3d": lambda: compare("periodic3d",
                                  lambda: lsm.lattice.fcc(6, 4, 4, pbc=True),
                                  bonds_rep(1.03), steps=80, dt=0.05, amp=0.004,
                                  sigma=0.03, dim=3, expect_broken=(5, 3000)),
    "repulsion": lambda: compare("repulsion", random_gas,
                                 lambda: [lsm.effects.Repulsion(k=1.0)], steps=150,
                                 amp=0.0, sigma=0.1, expect_migration=True),
    "periodic": lambda: compare("periodic",
                                lambda: lsm.lattice.triangular(32, 24, pbc=True),
                                bonds_rep(1.02), steps=150, sigma=0.02, dyn="ase",
                                amp=0.004, expect_broken=(5, 1000)),
    "migration": lambda: compare("migration",
                                 lambda: lsm.lattice.triangular(32, 16, pbc=True),
                                 bonds_rep(None), steps=120, amp=0.005, setup=block,
                                 expect_migration=True),
    "boundary_break": lambda: compare("boundary_break",
                                      lambda: lsm.lattice.triangular(32, 8),
                                      bonds_rep(1.05), steps=150, amp=0.005,
                                      setup=pull_apart, grid=(2, 1, 1),
                                      expect_broken=(8, 40), expect_cross=True),
    # a sample only 4 columns wide on 2 ranks (subdomains 1.75 wide): the halo with
    # the no-pair default skin 0.6 R_min (1.5 + 0.3) would not fit, with 0.3 R_min
    # (1.65) it does, and the calculator falls back to it
    "narrow": lambda: compare("narrow", lambda: lsm.lattice.triangular(4, 12),
                              bonds_only(1.5), steps=60, amp=0.01, grid=(2, 1, 1)),
    "friction": lambda: compare(
        "friction", random_gas,
        lambda: [lsm.effects.Friction(k_n=1.0, k_s=0.8, mu_s=0.6, mu_d=0.5),
                 lsm.effects.Gravity(g=(0.0, -0.02, 0.0))],
        steps=150, amp=0.0, sigma=0.1, expect_migration=True,
        expect_dissipation=True),
    "damping": lambda: compare(
        "damping", lambda: lsm.lattice.triangular(32, 16, pbc=True),
        lambda: [lsm.effects.ElasticBond(k=1.0, r_cut=1.03),
                 lsm.effects.Repulsion(k=1.0),
                 lsm.effects.LocalDamping(alpha=0.05),
                 lsm.effects.ViscousDamping(nu=0.02)],
        steps=120, amp=0.005, setup=block, expect_migration=True,
        expect_dissipation=True),
    # particles exactly on the periodic cell face (x = 0) and on the subdomain
    # boundary (x = L/2 = 16) at the first evaluation (hard case: cell and subdomain
    # boundaries, lsm-physics.md 5.3)
    "on_boundary": lambda: compare("on_boundary", on_boundary_lattice, bonds_rep(1.02),
                                   steps=100, amp=0.01, sigma=0.02, grid=(2, 1, 1),
                                   perturb_fn=perturb_y, expect_broken=(1, 1000)),
    "grid2x2": lambda: compare("grid2x2",
                               lambda: lsm.lattice.triangular(32, 36, pbc=True),
                               bonds_rep(1.02), steps=80, sigma=0.02, amp=0.004,
                               grid=(2, 2, 1), expect_broken=(5, 2000)),
}


def spin(atoms):
    """Random angular velocities by global id (2D: about z only)."""
    n = atoms.get_global_number_of_atoms() if hasattr(atoms, "parallel") else len(atoms)
    w = np.zeros((n, 3))
    w[:, 2] = np.random.default_rng(3).normal(0.0, 0.05, n)
    atoms.arrays["lsm_omega"][:] = w[atoms.arrays["lsm_id"]]


def pull_apart_spin(atoms):
    pull_apart(atoms)
    spin(atoms)


def block_spin(atoms):
    block(atoms)
    spin(atoms)


def rotational(make):
    return lambda: lsm.lattice.add_rotation(make())


CASES.update({
    # RotationalBond lattice pulled apart across the rank boundary x = 16: boundary
    # bonds (frames, loads, energies travel with the bond rows) break on both ranks
    "rot_boundary_break": lambda: compare(
        "rot_boundary_break", rotational(lambda: lsm.lattice.triangular(32, 8)),
        lambda: [lsm.effects.RotationalBond(kn=1.0, ks=0.5, kb=0.05, kt=0.05,
                                            fn_max=0.05, fs_max=0.1),
                 lsm.effects.Repulsion(k=1.0)],
        steps=150, amp=0.005, setup=pull_apart_spin, grid=(2, 1, 1), dyn="rot",
        expect_broken=(8, 60), expect_cross=True),
    # the whole RotationalBond lattice drifts through the periodic rank boundaries
    # (bond rows with their frames migrate), the faster strip tears off at x = 0
    "rot_migration": lambda: compare(
        "rot_migration", rotational(lambda: lsm.lattice.triangular(32, 16, pbc=True)),
        lambda: [lsm.effects.RotationalBond(kn=1.0, ks=0.5, kb=0.05, kt=0.05,
                                            fn_max=0.03, fs_max=0.1),
                 lsm.effects.Repulsion(k=1.0)],
        steps=120, amp=0.005, setup=block_spin, dyn="rot", expect_migration=True,
        expect_broken=(5, 2000)),
    # RotationalFriction in a migrating gas: ghosts carry orientations and the
    # committed reference orientations; contact history migrates
    "rot_friction": lambda: compare(
        "rot_friction", rotational(random_gas),
        lambda: [lsm.effects.RotationalFriction(k_n=1.0, k_s=0.8, mu_s=0.6, mu_d=0.5),
                 lsm.effects.Gravity(g=(0.0, -0.02, 0.0))],
        steps=100, amp=0.0, sigma=0.1, setup=spin, dyn="rot", expect_migration=True,
        expect_dissipation=True),
})


def wall_block():
    """32 x 8 bonded bar; tag 1 = bottom row, tag 2 = top row."""
    a = lsm.lattice.triangular(32, 8)
    y = a.positions[:, 1]
    a.set_tags(np.where(y < 0.1, 1, np.where(y > y.max() - 0.1, 2, 0)))
    return a


def compress_effects():
    """Bonded bar between two elastic walls; the left one is pushed in (WallMover)."""
    return [lsm.effects.ElasticBond(k=1.0, r_cut=1.05), lsm.effects.Repulsion(k=1.0),
            lsm.effects.ElasticWall("left", origin=(-0.5, 0, 0), normal=(1, 0, 0),
                                    k=10.0),
            lsm.effects.ElasticWall("right", origin=(32.0, 0, 0), normal=(-1, 0, 0),
                                    k=10.0)]


def compress_loaders(dyn):
    dyn.attach(WallMover(dyn, "left", velocity=(0.1, 0, 0), ramp=10), interval=1)


def pull_effects():
    """The bottom row is held by a BondedWall dragged along +x (and down) across the
    rank boundary; the top row by a fixed one."""
    return [lsm.effects.ElasticBond(k=1.0), lsm.effects.Repulsion(k=1.0),
            lsm.effects.BondedWall("bottom", (0, 0, 0), (0, 1, 0), k=5.0, k_shear=5.0,
                                   tags=(1,)),
            lsm.effects.BondedWall("top", (0, 6.0, 0), (0, -1, 0), k=5.0, k_shear=1.0,
                                   tags=(2,))]


def pull_loaders(dyn):
    dyn.attach(WallMover(dyn, "bottom", velocity=(0.5, -0.02, 0), ramp=5), interval=1)


def servo_effects():
    """Bar on an elastic floor, squeezed by a servo-controlled elastic lid."""
    return [lsm.effects.ElasticBond(k=1.0), lsm.effects.Repulsion(k=1.0),
            lsm.effects.ElasticWall("floor", (0, -0.5, 0), (0, 1, 0), k=10.0),
            lsm.effects.ElasticWall("lid", (0, 6.5622, 0), (0, -1, 0), k=10.0),
            lsm.effects.ViscousDamping(nu=0.5)]


SERVO_TARGET = 2.0


def servo_loaders(dyn):
    dyn.attach(WallServo(dyn, "lid", target=SERVO_TARGET, gain=0.1, max_speed=0.1),
               interval=1)


CASES.update({
    # rank boundary along y: both walls touch particles of both ranks
    "wall_compress": lambda: compare("wall_compress", wall_block, compress_effects,
                                     steps=100, grid=(1, 2, 1), loaders=compress_loaders),
    "wall_pull": lambda: compare("wall_pull", wall_block, pull_effects, steps=100,
                                 grid=(2, 1, 1), loaders=pull_loaders,
                                 expect_migration=True, expect_held_migration=True),
    # plain ASE VelocityVerlet (auto-commit path; its step starts with a cached force
    # call, which evaluates the moved wall at unchanged positions: exact work booking)
    "wall_pull_ase": lambda: compare("wall_pull_ase", wall_block, pull_effects,
                                     steps=100, grid=(2, 1, 1), loaders=pull_loaders,
                                     dyn="ase", expect_held_migration=True),
    # (the servo moves its wall by the force summed over ranks, Allreduce: the
    # positions may follow it to rounding)
    "wall_servo": lambda: compare("wall_servo", wall_block, servo_effects, steps=400,
                                  grid=(2, 1, 1), loaders=servo_loaders, pos_tol=1e-9),
})


def perturb_y(atoms, amp, seed, dim=2):
    """Like perturb, but y only: x stays exactly on the boundaries."""
    n = atoms.get_global_number_of_atoms() if hasattr(atoms, "parallel") else len(atoms)
    d = np.random.default_rng(seed).uniform(-amp, amp, n)
    pos = atoms.positions
    pos[:, 1] += d[atoms.arrays["lsm_id"]]
    atoms.positions = pos


def on_boundary_lattice():
    a = lsm.lattice.triangular(32, 8, pbc=True)
    a.positions[:, 0] -= 0.25          # sites at x = 0.0, 0.5, ..., 16.0, ...
    assert np.sum(a.positions[:, 0] == 16.0) == 4 and np.sum(a.positions[:, 0] == 0.0) == 4
    return a


def guard_case(rescue):
    """An unstable run under MPI: every rank stops with the same LSMError, one rescue
    checkpoint is written (rank 0) and reads back."""
    atoms = distribute(lsm.lattice.triangular(16, 8, pbc=True))
    atoms.calc = lsm.LatticeSolid(bonds_only()())
    thermal(atoms, 0.01, 4)
    dyn = lsm.md.LSMVerlet(atoms, timestep=1.05 * np.sqrt(2 / 3), allow_unstable_dt=True,
                           rescue=rescue)
    try:
        dyn.run(2000)
    except lsm.LSMError as err:
        msg = str(err)
    else:
        msg = "NOT_CAUGHT"
    caught = float("unstable at step" in msg)
    every = comm_sum(caught)
    if world().Get_rank() == 0:
        from ase_lsm.io import read_checkpoint
        r = read_checkpoint(rescue)
        print(f"RESULT guard caught_on={int(every)} nsteps={r.atoms.calc.nsteps} "
              f"n={len(r.atoms)}", flush=True)


def comm_sum(v):
    return float(world().allreduce(v))


def abort_case():
    """Rank 1 raises while rank 0 waits in a collective: the job must end, not hang."""
    atoms = distribute(lsm.lattice.triangular(16, 8))
    atoms.calc = lsm.LatticeSolid(bonds_only()())
    if world().Get_rank() == 1:
        raise RuntimeError("deliberate failure on rank 1")
    atoms.get_forces()
    print("RESULT abort NOT_ABORTED", flush=True)


def halo_case():
    """A halo wider than a subdomain is refused with a clear error."""
    atoms = distribute(lsm.lattice.triangular(6, 6), grid=(2, 1, 1))
    atoms.calc = lsm.LatticeSolid(bonds_only(3.0)())
    atoms.get_forces()
    print("RESULT halo NOT_REFUSED", flush=True)


def mismatch_case():
    """An array set on one rank only is refused (it could not migrate consistently)."""
    atoms = distribute(lsm.lattice.triangular(16, 8))
    atoms.calc = lsm.LatticeSolid(bonds_only()())
    if world().Get_rank() == 0:
        atoms.set_array("tag", np.zeros(len(atoms)))
    atoms.get_forces()
    print("RESULT mismatch NOT_REFUSED", flush=True)


def wall_mismatch_case():
    """A wall moved on one rank only is refused (the ranks would disagree on it)."""
    atoms = distribute(wall_block(), grid=(2, 1, 1))
    atoms.calc = lsm.LatticeSolid(compress_effects())
    atoms.get_forces()
    if world().Get_rank() == 0:
        atoms.calc.walls["left"].move_by([0.1, 0.0, 0.0])
    atoms.get_forces()
    print("RESULT wall_mismatch NOT_REFUSED", flush=True)


def warm():
    """Compile every kernel once, serially (no MPI launcher needed)."""
    a = lsm.lattice.triangular(8, 8, pbc=True)
    a = distribute(a)
    a.calc = lsm.LatticeSolid(bonds_rep(1.02)())
    a.get_forces()
    a.get_stress()
    lsm.md.LSMVerlet(a, timestep=0.05).run(2)
    VelocityVerlet(a, timestep=0.05).run(2)
    for eff in ([lsm.effects.RotationalBond(kn=1.0, ks=0.5, kb=0.05, kt=0.05,
                                            fn_max=0.05), lsm.effects.Repulsion(k=1.0)],
                [lsm.effects.RotationalFriction(k_n=1.0, k_s=0.8, mu_s=0.6, mu_d=0.5)]):
        a = distribute(lsm.lattice.add_rotation(lsm.lattice.triangular(8, 8, pbc=True)))
        a.calc = lsm.LatticeSolid(eff)
        a.get_forces()
        lsm.md.RotationalVerlet(a, timestep=0.05).run(2)
    print("RESULT warm ok")


if __name__ == "__main__":
    case = sys.argv[1]
    if case == "warm":
        warm()
    elif case == "abort":
        abort_case()
    elif case == "halo":
        halo_case()
    elif case == "mismatch":
        mismatch_case()
    elif case == "wall_mismatch":
        wall_mismatch_case()
    elif case == "guard":
        guard_case(sys.argv[2])
    else:
        CASES[case]()
