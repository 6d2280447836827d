"""What the particles' order in memory costs.

``python -m ase_lsm.bench order [--sizes 30 45 70] [--steps 100] [--rounds 3]
[--out F]``

The polydisperse scenes of ``bench lammps`` (``poly``: Friction, gravity, a floor;
``poly_rot``: rotating grains) on periodic packings of edge ``L`` (radii 0.2-1.0),
the same particles in two orders:

* insertion: the order ``random_packing(order="insertion")`` places them in, random
  in space (as a file written by another tool may be);
* spatial: the same particles in ``lattice.spatial_order`` (what ``random_packing``
  returns by default, and ``lattice.spatially_sorted`` makes of any sample).

The ids follow the rows in both, so each run's contact rows are ordered by its own
rows. Each round runs the two orders back to back (alternating which goes first);
the table gives the median ms per step and the median (range) of the rounds'
ratios insertion / spatial.
"""
import sys
import time
import warnings

import numpy as np

from .lammps import WARMUP, poly_packing, poly_scene
from .report import median_range, publish


def samples(L):
    """{order: (positions, radii)}: the ``poly`` scene's packing of edge ``L`` in
    insertion order, and the same grains in ``lattice.spatial_order``."""
    import ase_lsm as lsm
    pos, r = poly_packing(L, "insertion")
    s = lsm.lattice.spatial_order(pos)
    return {"insertion": (pos, r), "spatial": (pos[s], r[s])}


def run_one(scene, L, sample, steps):
    """ms per step of ``steps`` steps (after the warm-up) of one sample."""
    import ase_lsm as lsm
    atoms, dt, kind = poly_scene(scene, L, *sample)
    cls = lsm.md.RotationalVerlet if kind == "rot" else lsm.md.LSMVerlet
    dyn = cls(atoms, timestep=dt)
    with warnings.catch_warnings():
        # (the insertion order is scattered on purpose: the calculator says so)
        warnings.simplefilter("ignore", lsm.LSMPerformanceWarning)
        dyn.run(WARMUP)
    t0 = time.perf_counter()
    dyn.run(steps)
    return 1e3 * (time.perf_counter() - t0) / steps, len(atoms)


def run(args):
    from .throughput import warm
    warm()
    out = ["| scene | L | N | steps | insertion order [ms/step] | spatial order "
           "[ms/step] | insertion / spatial |", "|---|---|---|---|---|---|---|"]
    for L in args.sizes:
        data = samples(float(L))
        for scene in args.scenes:
            ms = {"insertion": [], "spatial": []}
            for k in range(args.rounds):
                for order in (("insertion", "spatial") if k % 2 == 0
                              else ("spatial", "insertion")):
                    t, n = run_one(scene, float(L), data[order], args.steps)
                    ms[order].append(t)
                print(f"{scene:8s} L={L} N={n} round {k + 1}/{args.rounds}: "
                      f"insertion {ms['insertion'][-1]:.2f}, spatial "
                      f"{ms['spatial'][-1]:.2f} ms/step", flush=True)
            ratio = median_range(a / b for a, b in zip(ms["insertion"],
                                                      ms["spatial"]))
            out.append(f"| {scene} | {L} | {n} | {args.steps} | "
                       f"{np.median(ms['insertion']):.2f} | "
                       f"{np.median(ms['spatial']):.2f} | {ratio} |")
    cmd = ("python -m ase_lsm.bench order --sizes "
           + " ".join(str(s) for s in args.sizes) + " --scenes "
           + " ".join(args.scenes) + f" --steps {args.steps} --rounds {args.rounds}")
    publish(args.out, "order", "The particles' order in memory", cmd,
            "The same polydisperse packing (radii 0.2-1.0) in insertion order and in "
            "`lattice.spatial_order`, `ase_lsm/bench/order.py`.", "\n".join(out))
    return 0


def add_parser(sub):
    p = sub.add_parser("order", help="the polydisperse scenes in insertion order "
                       "and in spatial order")
    p.add_argument("--sizes", type=int, nargs="+", default=[30, 45, 70],
                   help="packing box edges (default 30 45 70: ~15,000, ~52,000 and "
                   "~195,000 particles)")
    p.add_argument("--scenes", nargs="+", default=["poly", "poly_rot"],
                   choices=["poly", "poly_rot"])
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--out", default=None)
    p.set_defaults(func=run)


if __name__ == "__main__":
    sys.exit(run(__import__("argparse").Namespace(sizes=[30, 45, 70],
                                                  scenes=["poly", "poly_rot"],
                                                  steps=100, rounds=3, out=None)))
