"""Write, checkpoint and analyse a fracturing run: H5MD + break events -> MDAnalysis -> PNGs.

Spallation: the left and right edges of a triangular lattice are kicked outward with
speed v0, sending tensile P pulses of strain ~ v0 / v_p inward; each alone stays below
the 2 % breaking strain, but where they cross, at the centre, the strain doubles and a
crack opens parallel to the edges (bonds break beyond r_cut = 1.02). The run writes
an H5MD trajectory with every break event, an extxyz file for ``ase gui`` and a
checkpoint, then opens the trajectory with ``ase_lsm.analysis.universe`` and draws:

* ``fracture.png``: where and when bonds broke;
* ``kinetic_energy.png``: kinetic energy with the bursts picked as slip events;
* ``shear_strain.png``: the per-particle shear strain at the last frame;
* ``receivers.png``: displacement traces at receivers along x, with arrival picks.

    python examples/fracture_analysis.py [--n 96] [--steps 1000] [--out DIR]

``ASE_LSM_SMOKE=1`` runs a tiny version (CI).
"""
import argparse
import os
import time

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import ase_lsm as lsm  # noqa: E402
import ase_lsm.verification  # noqa: E402,F401
from ase_lsm.analysis import (BrokenBonds, Displacement, KineticEnergy,  # noqa: E402
                              WaveArrivals, universe)
from ase_lsm.io import (BreakEventLog, ExtXYZWriter, H5MDWriter,  # noqa: E402
                        Progress, write_checkpoint)


def main(argv=None):
    smoke = os.environ.get("ASE_LSM_SMOKE") == "1"
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=24 if smoke else 96)
    ap.add_argument("--steps", type=int, default=300 if smoke else 1000)
    ap.add_argument("--v0", type=float, default=0.02, help="edge kick [length/time]")
    ap.add_argument("--out", default=".")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    out = lambda name: os.path.join(args.out, name)   # noqa: E731

    atoms = lsm.lattice.triangular(args.n, args.n)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0, r_cut=1.02),
                                   lsm.effects.Repulsion(k=1.0)])
    x = atoms.positions[:, 0]
    v = np.zeros((len(atoms), 3))
    v[x < x.min() + 2.5, 0] = -args.v0
    v[x > x.max() - 2.5, 0] = args.v0
    atoms.set_velocities(v)
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.1)
    events = BreakEventLog(atoms)
    dyn.attach(events, interval=1)
    every = max(args.steps // 100, 1)
    traj = H5MDWriter(out("fracture.h5md"), atoms, dyn=dyn, events=events, overwrite=True)
    dyn.attach(traj, interval=every)
    dyn.attach(ExtXYZWriter(out("fracture.xyz"), atoms, dyn=dyn, overwrite=True),
               interval=10 * every)
    dyn.attach(Progress(args.steps, dyn=dyn), interval=max(args.steps // 5, 1))
    t0 = time.perf_counter()
    dyn.run(args.steps)
    traj.close()
    write_checkpoint(out("fracture.ckpt.h5"), atoms, dyn=dyn, overwrite=True)
    print(f"{len(atoms)} particles, {args.steps} steps in "
          f"{time.perf_counter() - t0:.1f} s: {atoms.calc.bonds.n_broken} of "
          f"{len(atoms.calc.bonds)} bonds broken, released energy "
          f"{atoms.calc.energy_released:.4g}")

    u = universe(out("fracture.h5md"))
    bb = BrokenBonds(u).run()
    ax = bb.plot()
    ax.figure.savefig(out("fracture.png"), dpi=120)
    ke = KineticEnergy(u.atoms).run()
    ax = ke.plot()
    ax.figure.savefig(out("kinetic_energy.png"), dpi=120)
    ev = ke.slip_events()
    print(f"{len(ev['start'])} kinetic-energy bursts above {ev['threshold']:.3g}")
    d = Displacement(u, strain=True, start=None).run()
    fig, ax = plt.subplots()
    u.trajectory[-1]
    sc = ax.scatter(*u.atoms.positions[:, :2].T, c=d.results.shear[-1], s=3,
                    cmap="magma")
    fig.colorbar(sc, ax=ax, label="von Mises shear strain")
    ax.set_aspect("equal")
    fig.savefig(out("shear_strain.png"), dpi=120)
    # receivers on the middle row, from the left kicked strip to the centre
    x0 = u.trajectory[0].positions.astype(float)
    ids = u.atoms.ids
    row = np.flatnonzero(np.abs(x0[:, 1] - np.median(x0[:, 1])) < 0.5)
    xl = x0[:, 0].min() + 2.5
    row = row[(x0[row, 0] > xl + 3) & (x0[row, 0] < x0[:, 0].mean() - 3)]
    rec = row[np.argsort(x0[row, 0])][:: max(len(row) // 6, 1)]
    wa = WaveArrivals(u, rec, component=0, threshold=0.2).run()
    dist = x0[rec, 0] - xl
    print(f"P wave speed from onset picks {wa.speed(dist, pick='onset'):.3f} "
          f"(lattice theory {lsm.verification.V_P:.3f})")
    ax = wa.plot(distance=dist)
    ax.figure.savefig(out("receivers.png"), dpi=120)
    print("wrote", ", ".join(out(n) for n in ("fracture.png", "kinetic_energy.png",
                                            "shear_strain.png", "receivers.png")),
          f"({len(ids)} particles, {u.trajectory.n_frames} frames)")


if __name__ == "__main__":
    main()
