"""The paper's verification test: P and S waves from a point source (Abe, Place & Mora 2004).

A 64 x 64 triangular lattice (spacing 1, k = m = 1); the centre particle is displaced
by a Gaussian pulse; receivers on the +x axis pick the P (|u_x|) and S (|u_y|) peaks.
Prints the measured speeds against lattice theory and writes a snapshot of the
displacement field at t = 29 like the paper's Figure 4.

    python examples/wave_propagation.py [--out wave.png]
"""
import argparse
import time

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ase_lsm.verification import wave_test, print_report, draw_displacement  # noqa: E402,E501


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="wave_snapshot.png", help="PNG to write")
    ap.add_argument("--dt", type=float, default=0.05)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    r = wave_test(n=64, dt=args.dt, t_end=45.0)
    wall = time.perf_counter() - t0
    print(f"64 x 64 triangular lattice, dt = {args.dt}, {len(r['atoms'])} particles, "
          f"{len(r['times']) - 1} steps in {wall:.2f} s")
    print_report(r)
    print("(paper: v_p = 1.04 +- 0.02, v_s = 0.59 +- 0.02; ESyS-Particle: 1.0336, 0.5984)")

    fig, ax = plt.subplots(1, 2, figsize=(11, 5))
    draw_displacement(fig, ax, r)
    fig.suptitle(f"v_p = {r['v_p']:.3f} (theory {r['v_p_theory']:.3f}),  "
                 f"v_s = {r['v_s']:.3f} (theory {r['v_s_theory']:.3f})")
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")
    return r


if __name__ == "__main__":
    main()
