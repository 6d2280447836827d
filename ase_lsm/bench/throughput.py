"""Throughput: particle-steps per second and bytes per particle.

Cases: 2D bonded triangular lattices (256 x 256, 512 x 512) and a 3D bonded FCC block
of ~100k particles, each with bonds only, with Repulsion, and with Friction (the
Lattice Solid Model's frictional contacts between particles whose bond broke, eq. 3
of Abe, Place & Mora; a pair list of every bonded pair, so that a freed pair touches
at once); driven by plain ASE
``VelocityVerlet`` and by ``ase_lsm.md.LSMVerlet`` (the fastest path). Particles get
small random thermal velocities so the neighbour list sees real motion. Bytes per
particle is the peak of traced allocations (numpy registers with tracemalloc) while the
scene is built and stepped, divided by N: it includes ASE's own arrays and copies.
"""
import time
import tracemalloc

import numpy as np

CASES = {
    "tri256": ("2D triangular 256x256", lambda lsm: lsm.lattice.triangular(256, 256)),
    "tri512": ("2D triangular 512x512", lambda lsm: lsm.lattice.triangular(512, 512)),
    "fcc100k": ("3D FCC 29x29x30 cells", lambda lsm: lsm.lattice.fcc(29, 29, 30)),
}


#: the unbonded contact law of a scene: none, Repulsion, Friction
CONTACTS = ("-", "Repulsion", "Friction")


def contact_effect(lsm, contact):
    if contact == "Repulsion":
        return [lsm.effects.Repulsion(k=1.0)]
    if contact == "Friction":
        return [lsm.effects.Friction(k_n=1.0, k_s=0.3, mu_s=0.6, mu_d=0.5)]
    return []


def make_scene(lsm, case, contact, seed=0):
    atoms = CASES[case][1](lsm)
    eff = [lsm.effects.ElasticBond(k=1.0, r_cut=1.05)] + contact_effect(lsm, contact)
    atoms.calc = lsm.LatticeSolid(eff)
    rng = np.random.default_rng(seed)
    p = rng.normal(0, 0.002, (len(atoms), 3))
    if atoms.info.get("lsm_dim") == 2:
        p[:, 2] = 0
    atoms.set_momenta(p)
    atoms.get_forces()
    return atoms


def run_case(case, contact, driver, steps, dt=0.05):
    import ase_lsm as lsm
    from ase.md.verlet import VelocityVerlet
    tracemalloc.start()
    atoms = make_scene(lsm, case, contact)
    dyn_cls = VelocityVerlet if driver == "ase" else lsm.md.LSMVerlet
    dyn = dyn_cls(atoms, timestep=dt)
    dyn.run(2)   # warm-up (numba compiled already by the caller)
    t0 = time.perf_counter()
    dyn.run(steps)
    wall = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    n = len(atoms)
    calc = atoms.calc
    return {"case": case, "contact": contact, "driver": driver, "n": n,
            "steps": steps, "wall": wall, "pss": n * steps / wall,
            "bytes_per_particle": peak / n,
            "state_per_particle": state_bytes(atoms) / n,
            "rebuilds": calc.nlist.nbuilds if calc.nlist is not None else 0,
            "broken": calc.bonds.n_broken}


def state_bytes(atoms):
    """Bytes held between steps: atoms.arrays plus the calculator's arrays."""
    return sum(a.nbytes for a in atoms.arrays.values()) + atoms.calc.nbytes


def warm():
    import ase_lsm as lsm
    from ase.md.verlet import VelocityVerlet
    for contact in CONTACTS:
        a = lsm.lattice.triangular(8, 8)
        eff = [lsm.effects.ElasticBond(k=1.0, r_cut=1.05)] + contact_effect(lsm, contact)
        a.calc = lsm.LatticeSolid(eff)
        lsm.md.LSMVerlet(a, timestep=0.05).run(3)
        VelocityVerlet(a, timestep=0.05).run(3)


def table(rows):
    out = ["| scene | N | contact law | driver | steps | wall [s] | particle-steps/s "
           "| peak bytes/particle | held bytes/particle | rebuilds |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {CASES[r['case']][0]} | {r['n']} | {r['contact']}"
                   f" | {'ASE VelocityVerlet' if r['driver'] == 'ase' else 'LSMVerlet'}"
                   f" | {r['steps']} | {r['wall']:.2f} | {r['pss']:.3g} "
                   f"| {r['bytes_per_particle']:.0f} | {r['state_per_particle']:.0f} "
                   f"| {r['rebuilds']} |")
    return "\n".join(out)


def run(args):
    warm()
    rows = []
    for case in args.cases:
        for contact in CONTACTS:
            for driver in args.drivers:
                r = run_case(case, contact, driver, args.steps)
                rows.append(r)
                print(f"{case:8s} {contact:9s} {driver:4s} N={r['n']:7d} "
                      f"{r['pss']:.3g} particle-steps/s  {r['bytes_per_particle']:.0f} B/particle",
                      flush=True)
    print()
    tab = table(rows)
    print(tab)
    if args.out:
        from .report import machine_line, write_section
        text = ("## Throughput\n\n" + machine_line(
                    f"python -m ase_lsm.bench throughput --steps {args.steps} --out "
                    f"{args.out}") +
                " Bond breaking at r_cut = 1.05, thermal speeds 0.002, dt = 0.05. "
                "Peak bytes per particle: peak traced allocation / N while building "
                "and stepping (ASE arrays, calculator state, ASE's copies, build-time "
                "temporaries); held bytes: what stays allocated between steps "
                "(atoms.arrays + calculator arrays).\n\n" + tab)
        write_section(args.out, "throughput", text)
        print(f"wrote section 'throughput' of {args.out}")
    return 0


def add_parser(sub):
    p = sub.add_parser("throughput", help="particle-steps per second, bytes per particle")
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    p.add_argument("--drivers", nargs="+", default=["ase", "lsm"], choices=["ase", "lsm"])
    p.add_argument("--out", default=None,
                   help="write the table into this markdown file's 'throughput' section")
    p.set_defaults(func=run)
