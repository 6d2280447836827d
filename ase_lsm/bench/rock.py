"""What each effect of an ESyS-Particle rock test costs per step.

``python -m ase_lsm.bench rock [--size 25] [--steps 300] [--rounds 3] [--out F]``

The scene is the triaxial test of ``examples/rock_compression_3d.py`` (ESyS-
Particle's standard rock test), at bench size: a polydisperse random packing
(radii 0.4-0.6) in a ``size`` x ``size`` x 2 ``size`` box, rotational spheres under
``RotationalVerlet`` at dt = 0.05, built up one effect at a time; each row adds to
the one above:

* bonds: ``RotationalBond`` cement (breaking in tension and shear);
* + friction: ``RotationalFriction`` between touching grains (a Verlet list);
* + 6 walls: six ``ElasticWall`` s enclosing the sample, at rest;
* + damping: ``ViscousDamping``;
* + loaders, log: the test itself: ``WallMover`` drives the top wall down,
  four ``WallServo`` s hold the confining stress on the sides (each moves its wall
  after every step, so the walls are evaluated again before the next step:
  ``LatticeSolid.keep_interactions``), and a ``BreakEventLog`` records every break.

A scene computes only the effects it lists, so each row's increment is that
effect's price. Every run starts from the same packing (built once) and runs
20 untimed steps first; rounds alternate the order of the runs, the table gives
the median per run and, as each row's increment, the median over rounds of its
difference from the row above in the same round.
"""
import sys
import time

import numpy as np

from .report import alternating_rounds, publish

#: the rows: (label, number of the cumulative steps of :func:`scene`)
RUNS = ("bonds", "+ friction", "+ 6 walls", "+ damping", "+ loaders, log")
SIGMA_3 = 0.002          # confining stress, as the example
STRAIN_RATE = 2.5e-4     # axial strain per unit time, as the example


_PACKINGS = {}      # box edge -> the packing (built once per process)


def packing(size):
    """The sample's packing (random_packing, seed 1), built once per size."""
    import ase_lsm as lsm
    key = float(size)
    if key not in _PACKINGS:
        _PACKINGS[key] = lsm.lattice.random_packing((key, key, 2.0 * key), 0.4, 0.6,
                                                    dim=3, seed=1)
    return _PACKINGS[key].copy()



def scene(size, level):
    """(atoms, walls' box lo, hi) with the first ``level + 1`` rows' effects."""
    import ase_lsm as lsm
    e = lsm.effects
    atoms = packing(size)
    lsm.lattice.add_rotation(atoms)
    x, r = atoms.positions, atoms.arrays["radius"]
    lo, hi = (x - r[:, None]).min(axis=0), (x + r[:, None]).max(axis=0)
    eff = [e.RotationalBond(kn=1.0, ks=0.4, kb=0.05, kt=0.05, fn_max=0.01,
                            fs_max=0.01)]
    if level >= 1:
        eff.append(e.RotationalFriction(k_n=1.0, k_s=0.4, mu_s=0.6, mu_d=0.5))
    if level >= 2:
        eff += e.ElasticWall.box(lo, hi, k=10.0)
    if level >= 3:
        eff.append(e.ViscousDamping(nu=0.05))
    atoms.calc = lsm.LatticeSolid(eff, bond_tol=0.2)
    return atoms, lo, hi


def run_one(size, steps, level):
    """ms per step of one run (after 20 untimed steps) and its counts."""
    import ase_lsm as lsm
    from ase_lsm.io import BreakEventLog
    from ase_lsm.loading import WallMover, WallServo
    atoms, lo, hi = scene(size, level)
    calc = atoms.calc
    atoms.get_forces()
    dyn = lsm.md.RotationalVerlet(atoms, timestep=0.05)
    if level >= 4:
        height = hi[2] - lo[2]
        for name, ax in (("x", 0), ("y", 1)):
            side = height * (hi[1 - ax] - lo[1 - ax])
            for s in "-+":
                dyn.attach(WallServo(dyn, name + s, target=SIGMA_3 * side, gain=0.02,
                                     max_speed=0.01), interval=1)
        dyn.attach(WallMover(dyn, "z+", velocity=(0, 0, -STRAIN_RATE * height),
                             ramp=20), interval=1)
        dyn.attach(BreakEventLog(atoms), interval=1)
    dyn.run(20)
    b0 = calc.bonds.n_broken
    nl0 = calc.nlist.nbuilds if calc.nlist is not None else 0
    t0 = time.perf_counter()
    dyn.run(steps)
    wall = time.perf_counter() - t0
    return {"n": len(atoms), "ms": 1e3 * wall / steps,
            "ns": 1e9 * wall / (steps * len(atoms)),
            "broken": calc.bonds.n_broken - b0, "bonds": len(calc.bonds),
            "rebuilds": (calc.nlist.nbuilds - nl0) if calc.nlist is not None else 0}


def run(args):
    rows = alternating_rounds(
        RUNS, args.rounds,
        lambda name: run_one(args.size, args.steps, RUNS.index(name)))
    med = {name: float(np.median([r["ms"] for r in rows[name]])) for name in RUNS}
    out = ["| effects | N | bonds | steps | ms/step (median) | ns / particle-step | "
           "+ ms/step over the row above (median of rounds) | bonds broken | "
           "list rebuilds |",
           "|---|---|---|---|---|---|---|---|---|"]
    prev = None
    for name in RUNS:
        r = rows[name][0]
        # (the increment: the median of the rounds' paired differences, each
        # round's runs back to back: a shared machine drifts between rounds)
        inc = "-" if prev is None else "{:+.2f}".format(float(np.median(
            [a["ms"] - b["ms"] for a, b in zip(rows[name], rows[prev])])))
        out.append(f"| {name} | {r['n']} | {r['bonds']} | {args.steps} | "
                   f"{med[name]:.2f} | {1e6 * med[name] / r['n']:.0f} | {inc} | "
                   f"{r['broken']} | {r['rebuilds']} |")
        prev = name
    publish(args.out, "rock", "What each effect of a rock test costs",
            f"python -m ase_lsm.bench rock --size {args.size} --steps {args.steps} "
            f"--rounds {args.rounds}",
            "Scene: the triaxial test of `examples/rock_compression_3d.py`, one "
            "effect added per row (`ase_lsm/bench/rock.py`).", "\n".join(out))
    return 0


def add_parser(sub):
    p = sub.add_parser("rock", help="an ESyS-Particle rock test, one effect at a "
                       "time: what each costs per step")
    p.add_argument("--size", type=float, default=25.0,
                   help="box edge (height 2x; default 25: ~32,000 particles)")
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--out", default=None)
    p.set_defaults(func=run)


if __name__ == "__main__":
    sys.exit(run(__import__("argparse").Namespace(size=25.0, steps=300, rounds=3,
                                                  out=None)))
