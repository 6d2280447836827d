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
import numpy as np  # noqa: E402

from ase_lsm.verification import wave_test  # noqa: E402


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
    print("receiver distance  P arrival  S arrival")
    for d, tp, ts in zip(r["distances"], r["t_p"], r["t_s"]):
        print(f"{d:17.1f}  {tp:9.2f}  {ts:9.2f}")
    for w in ("p", "s"):
        v, th = r[f"v_{w}"], r[f"v_{w}_theory"]
        print(f"v_{w} = {v:.4f}   theory {th:.4f}   ratio {v / th:.3f}")
    print("(paper: v_p = 1.04 +- 0.02, v_s = 0.59 +- 0.02; ESyS-Particle: 1.0336, 0.5984)")

    snap = r["snapshot"]
    x, u = snap["positions"], snap["displacement"]
    fig, ax = plt.subplots(1, 2, figsize=(11, 5))
    for a, comp, name in ((ax[0], 0, "u_x (P along x)"), (ax[1], 1, "u_y (S along x)")):
        lim = np.abs(u[:, comp]).max()
        sc = a.scatter(x[:, 0], x[:, 1], c=u[:, comp], s=6, cmap="seismic",
                       vmin=-lim, vmax=lim)
        a.plot(x[r["receivers"], 0], x[r["receivers"], 1], "k^", ms=6)
        a.set_aspect("equal")
        a.set_title(f"{name} at t = {snap['time']:.0f}")
        fig.colorbar(sc, ax=a, shrink=0.8)
    fig.suptitle(f"v_p = {r['v_p']:.3f} (theory {r['v_p_theory']:.3f}),  "
                 f"v_s = {r['v_s']:.3f} (theory {r['v_s_theory']:.3f})")
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")
    return r


if __name__ == "__main__":
    main()
