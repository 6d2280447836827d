"""What a loader moving a wall between steps costs.

``python -m ase_lsm.bench walls [--size 120] [--steps 300] [--rounds 3] [--out F]``

The scene is the LSM's standard test: a bonded 2D random packing (radii 0.4-0.6,
``ElasticBond`` k = 1 breaking at 1.01 r0, ``Friction`` between the broken
fragments) between two ``BondedWall`` s, with viscous damping, in uniaxial
compression under ``LSMVerlet`` at dt = 0.1. Three runs of the same steps:

* driven: a ``WallMover`` moves the top wall after every step (strain rate 1e-4).
  The next evaluation then evaluates the walls again and keeps the bond and pair
  forces of the step (``LatticeSolid.keep_interactions``): one full evaluation per
  step;
* driven, full: the same with ``keep_interactions = False``, every evaluation
  computing bonds and contacts (bit for bit the same run): two per step;
* at rest: no loader. The driven sample deforms, so its particles cross half the
  skin and its pair list is rebuilt (the table counts the rebuilds): that part of
  the difference to the run at rest is physics.

Rounds alternate the order of the runs; the table gives the median of each and the
median (range) of the rounds' ratios.
"""
import sys
import time

import numpy as np

from .report import alternating_rounds, median_range, publish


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


#: the runs of a round: (driven, keep_interactions)
RUNS = {"driven": (True, True), "driven, full": (True, False), "at rest": (False, True)}


def run_one(size, steps, driven, keep=True):
    """ms per step of one run (after 20 untimed steps), with the full and walls-only
    evaluations per step and the list rebuilds."""
    import ase_lsm as lsm
    from ase_lsm.loading import WallMover
    atoms, height = scene(size)
    calc = atoms.calc
    calc.keep_interactions = keep
    atoms.get_forces()
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.1)
    if driven:
        dyn.attach(WallMover(dyn, "top", velocity=(0, -1e-4 * height, 0), ramp=20),
                   interval=1)
    dyn.run(20)
    e0, r0, b0 = calc.nevaluations, calc.nreused, calc.nlist.nbuilds
    t0 = time.perf_counter()
    dyn.run(steps)
    wall = time.perf_counter() - t0
    return {"n": len(atoms), "ms": 1e3 * wall / steps,
            "full": (calc.nevaluations - e0 - (calc.nreused - r0)) / steps,
            "kept": (calc.nreused - r0) / steps, "rebuilds": calc.nlist.nbuilds - b0}


def _ratio(num, den):
    return median_range(a["ms"] / b["ms"] for a, b in zip(num, den))


def run(args):
    rows = alternating_rounds(
        RUNS, args.rounds, lambda name: run_one(args.size, args.steps, *RUNS[name]),
        fmt=".3f")
    med = {name: float(np.median([r["ms"] for r in rows[name]])) for name in RUNS}
    first = {name: rows[name][0] for name in RUNS}
    out = ["| run | N | steps | ms/step (median) | full evaluations per step | "
           "walls-only per step | list rebuilds |", "|---|---|---|---|---|---|---|"]
    for name in RUNS:
        r = first[name]
        out.append(f"| {name} | {r['n']} | {args.steps} | {med[name]:.3f} | "
                   f"{r['full']:.2f} | {r['kept']:.2f} | {r['rebuilds']} |")
    out.append("")
    out.append("driven / driven, full: "
               f"{_ratio(rows['driven'], rows['driven, full'])}; driven / at rest: "
               f"{_ratio(rows['driven'], rows['at rest'])} (medians and ranges of the "
               "rounds' paired ratios)")
    publish(args.out, "walls", "A wall moved every step",
            f"python -m ase_lsm.bench walls --size {args.size} --steps {args.steps} "
            f"--rounds {args.rounds}",
            "Scene: a bonded 2D packing in compression (Friction, 2 BondedWalls, "
            "damping), `ase_lsm/bench/walls.py`.", "\n".join(out))
    return 0


def add_parser(sub):
    p = sub.add_parser("walls", help="a wall-driven step, with the bond and pair "
                       "forces kept and without, and at rest")
    p.add_argument("--size", type=int, default=120,
                   help="box width (height 2x; default 120: ~37,000 particles)")
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--out", default=None)
    p.set_defaults(func=run)


if __name__ == "__main__":
    sys.exit(run(__import__("argparse").Namespace(size=120, steps=300, rounds=3,
                                                  out=None)))
