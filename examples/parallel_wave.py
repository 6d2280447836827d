"""The paper's wave test on several MPI ranks (Abe, Place & Mora 2004, Figure 4).

The same 64 x 64 lattice, source and receivers as examples/wave_propagation.py; the
only change to the serial script is ``distribute=ase_lsm.parallel.distribute`` (the
lattice is cut into one subdomain per rank, see docs/parallel.md). Every rank runs the
dynamics on its own particles; rank 0 prints the wave speeds, which are identical to
the serial run's (the forces are bit-identical), and writes the snapshot with the
subdomains coloured, as in the paper's figure.

    mpiexec -n 2 python examples/parallel_wave.py [--out wave_parallel.png]
"""
import argparse
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")   # one thread per rank

import matplotlib  # noqa: E402
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import ase_lsm as lsm  # noqa: E402
from ase_lsm.verification import wave_test, print_report, draw_displacement  # noqa: E402,E501


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="wave_snapshot_parallel.png", help="PNG to write")
    ap.add_argument("--dt", type=float, default=0.05)
    args = ap.parse_args(argv)
    comm = lsm.parallel.world()
    t0 = time.perf_counter()
    r = wave_test(n=64, dt=args.dt, t_end=45.0, distribute=lsm.parallel.distribute)
    wall = time.perf_counter() - t0
    atoms = r["atoms"]
    counts = comm.gather(len(atoms))
    if comm.Get_rank() != 0:
        return r
    grid = tuple(int(g) for g in atoms.domain.grid)
    print(f"64 x 64 triangular lattice, dt = {args.dt}, "
          f"{sum(counts)} particles on "
          f"{comm.Get_size()} ranks (grid {grid}, particles per rank {counts}), "
          f"{len(r['times']) - 1} steps in {wall:.2f} s")
    print_report(r)
    print(f"exact: v_p = {float(r['v_p'])!r} v_s = {float(r['v_s'])!r}")

    snap = r["snapshot"]
    x, u, rank = snap["positions"], snap["displacement"], snap["rank"]
    fig, ax = plt.subplots(1, 3, figsize=(16, 5))
    draw_displacement(fig, ax[:2], r)
    # the paper's Figure 4: each rank's part in its own colour, shaded by |u|
    amp = np.linalg.norm(u[:, :2], axis=1)
    strength = np.sqrt(amp / amp.max())          # pale at rest, saturated in the wave
    rgba = plt.get_cmap("tab10")(rank % 10)
    rgba[:, :3] = 1.0 - (1.0 - rgba[:, :3]) * (0.2 + 0.8 * strength[:, None])
    ax[2].scatter(x[:, 0], x[:, 1], c=rgba, s=6)
    dom = atoms.domain
    for q in range(comm.Get_size()):        # subdomain boundaries on every panel
        lo, hi = dom.box_of(q)
        for d, draw in ((0, "axvline"), (1, "axhline")):
            for edge in (lo[d], hi[d]):
                if np.isfinite(edge):
                    for a in ax:
                        getattr(a, draw)(edge, color="k", lw=0.8, ls="--")
    ax[2].set_aspect("equal")
    ax[2].set_title(f"subdomains of {comm.Get_size()} ranks (grid {grid}), shade = |u|")
    for a in ax:
        for q in range(comm.Get_size()):
            sel = rank == q
            if sel.any():
                a.text(x[sel, 0].mean(), x[sel, 1].max() + 1.0, f"rank {q}",
                       ha="center", fontsize=8)
    fig.suptitle(f"v_p = {r['v_p']:.3f} (theory {r['v_p_theory']:.3f}),  "
                 f"v_s = {r['v_s']:.3f} (theory {r['v_s_theory']:.3f})")
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")
    return r


if __name__ == "__main__":
    main()
