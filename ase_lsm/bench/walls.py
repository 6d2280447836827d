"""What a loader moving a wall between steps costs: a wall-driven step against a step
of the same scene with the walls at rest.

``python -m ase_lsm.bench walls [--size 120] [--steps 300] [--rounds 3] [--out F]``

The scene is the LSM's standard test: a bonded 2D random packing (radii 0.4-0.6,
``ElasticBond`` k = 1 breaking at 1.01 r0, ``Friction`` between the broken
fragments) between two ``BondedWall`` s, with viscous damping, in uniaxial
compression under ``LSMVerlet`` at dt = 0.1. In the driven run a ``WallMover``
moves the top wall after every step (strain rate 1e-4); the other run is the
same scene, the same steps, the walls at rest. A moved wall changes an input of
the next evaluation; the calculator then evaluates the walls again and keeps the
bond and pair forces of the step (``LatticeSolid._reuse_interactions``): one full
evaluation per step, as with the walls at rest (before, two). The driven sample also
deforms, so its particles cross half the skin and its pair list is rebuilt (the
table counts the rebuilds): part of the time ratio is that physics. Rounds alternate the order of the two runs; the table gives the median of each and
the median (range) of the rounds' ratios.
"""
import sys
import time

import numpy as np


def scene(size, rotating=False, damping=True, regular=False):
    """(atoms, height) of the compression sample in a ``size`` x 2 ``size`` box
    (``regular``: the triangular lattice of ``size`` x 2 ``size`` particles instead
    of a random packing; ``rotating``: RotationalFriction and rotating grains, no
    damping; ``damping`` False: none, e.g. for plain ASE dynamics)."""
    import ase_lsm as lsm
    atoms = (lsm.lattice.triangular(size, 2 * size) if regular else
             lsm.lattice.random_packing((float(size), 2.0 * size), 0.4, 0.6, dim=2,
                                        seed=1, mass=1.0))
    if rotating:
        lsm.lattice.add_rotation(atoms)
    h = atoms.positions[:, 1]
    lo, hi = h.min(), h.max()
    tags = np.zeros(len(atoms), dtype=int)
    tags[h < lo + 0.6] = 1
    tags[h > hi - 0.6] = 2
    atoms.set_tags(tags)
    e = lsm.effects
    fric = e.RotationalFriction if rotating else e.Friction
    eff = [e.ElasticBond(k=1.0, r_cut=1.01),
           fric(k_n=1.0, k_s=0.5, mu_s=0.6, mu_d=0.5),
           e.BondedWall("bottom", origin=(0, lo, 0), normal=(0, 1, 0), k=10.0,
                        tags=(1,), k_shear=0.0),
           e.BondedWall("top", origin=(0, hi, 0), normal=(0, -1, 0), k=10.0,
                        tags=(2,), k_shear=0.0)]
    if damping and not rotating:
        eff.append(e.ViscousDamping(nu=0.02))
    # (a random packing's bonds reach neighbours within a 30% gap: a rigid network)
    atoms.calc = lsm.LatticeSolid(eff, bond_tol=0.01 if regular else 0.3)
    atoms.set_momenta(np.zeros((len(atoms), 3)))
    return atoms, hi - lo


def run_one(size, steps, driven):
    """ms per step of one run (after 20 untimed steps)."""
    import ase_lsm as lsm
    from ase_lsm.loading import WallMover
    atoms, height = scene(size)
    atoms.get_forces()
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.1)
    if driven:
        dyn.attach(WallMover(dyn, "top", velocity=(0, -1e-4 * height, 0), ramp=20),
                   interval=1)
    dyn.run(20)
    calc = atoms.calc
    e0, r0, b0 = calc.nevaluations, calc.nreused, calc.nlist.nbuilds
    t0 = time.perf_counter()
    dyn.run(steps)
    wall = time.perf_counter() - t0
    return {"n": len(atoms), "ms": 1e3 * wall / steps,
            "full": (calc.nevaluations - e0 - (calc.nreused - r0)) / steps,
            "kept": (calc.nreused - r0) / steps, "rebuilds": calc.nlist.nbuilds - b0}


def run(args):
    rows = {True: [], False: []}
    for k in range(args.rounds):
        for driven in ((True, False) if k % 2 == 0 else (False, True)):
            rows[driven].append(run_one(args.size, args.steps, driven))
        print(f"round {k + 1}/{args.rounds}: driven {rows[True][-1]['ms']:.3f} ms/step,"
              f" walls at rest {rows[False][-1]['ms']:.3f} ms/step", flush=True)
    ratios = sorted(d["ms"] / s["ms"] for d, s in zip(rows[True], rows[False]))
    med = {kind: float(np.median([r["ms"] for r in rows[kind]])) for kind in rows}
    n = rows[True][0]["n"]
    rng = f" ({ratios[0]:.2f}-{ratios[-1]:.2f})" if len(ratios) > 1 else ""
    d, s = rows[True][0], rows[False][0]
    tab = ("| scene | N | steps | walls at rest [ms/step] | WallMover every step "
           "[ms/step] | driven / at rest | full evaluations per step (driven, at "
           "rest) | walls-only per step (driven) | list rebuilds (driven, at rest) |\n"
           "|---|---|---|---|---|---|---|---|---|\n"
           f"| bonded 2D packing in compression, Friction, 2 BondedWalls, damping | "
           f"{n} | {args.steps} | {med[False]:.3f} | {med[True]:.3f} | "
           f"{float(np.median(ratios)):.2f}{rng} | {d['full']:.2f}, {s['full']:.2f} | "
           f"{d['kept']:.2f} | {d['rebuilds']}, {s['rebuilds']} |")
    print()
    print(tab)
    if args.out:
        from .report import machine_line, write_section
        cmd = (f"python -m ase_lsm.bench walls --size {args.size} --steps "
               f"{args.steps} --rounds {args.rounds}")
        write_section(args.out, "walls", "## A wall moved every step\n\n"
                      + machine_line(cmd) + " Scene: `ase_lsm/bench/walls.py`.\n\n"
                      + tab)
        print(f"wrote section 'walls' of {args.out}")
    return 0


def add_parser(sub):
    p = sub.add_parser("walls", help="a wall-driven step against one with the walls "
                       "at rest (the cost of moving walls)")
    p.add_argument("--size", type=int, default=120,
                   help="box width (height 2x; default 120: ~37,000 particles)")
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--out", default=None)
    p.set_defaults(func=run)


if __name__ == "__main__":
    sys.exit(run(__import__("argparse").Namespace(size=120, steps=300, rounds=3,
                                                  out=None)))
