"""Triaxial compression of a 3D rock sample with rotational bonds, to failure.

A polydisperse random packing (``lattice.random_packing``) of rotational spheres is
cemented by ``RotationalBond`` (normal, shear, bending and torsion stiffness; breaks
by the Wang et al. 2006 criterion) and touches by ``RotationalFriction`` once bonds
break. Six ``ElasticWall`` s enclose it: the four side walls are servo-controlled
(``WallServo``) to hold a confining stress, the top wall moves down at a constant
speed (``WallMover``), the bottom wall stays. Output:

* ``rock.h5md``  H5MD trajectory (MDAnalysis opens it as it is), with bond state,
  bond loads and break modes, walls, orientations, torques;
* ``rock.gsd``   GSD frames for OVITO (bonds drawn: cracks are missing bonds);
* ``rock.pvd``   + ``rock_*.vtu``: ParaView;
* ``rock_walls.csv``  force, position and work of every wall (``WallLog``);
* ``rock_compression.png``  stress-strain and broken bonds against strain, computed
  from ``rock.h5md`` with MDAnalysis (the post-processing section below).

The same script runs serially and in parallel, unchanged::

    python examples/rock_compression_3d.py [--smoke] [--out DIR]
    mpiexec -n 2 python examples/rock_compression_3d.py [--smoke] [--out DIR]

``distribute()`` is a no-op split on one rank; every writer takes the communicator
from the atoms, rank 0 writes the files and draws the figure. Units are the model's
(lengths in particle-radius units, densities 1, stiffness 1): see docs/io.md.
"""
import argparse
import os
import time

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import ase_lsm as lsm  # noqa: E402
from ase_lsm.io import (BreakEventLog, GSDWriter, H5MDWriter, Progress,  # noqa: E402
                        VTKWriter, WallLog)
from ase_lsm.lattice import add_rotation  # noqa: E402
from ase_lsm.loading import WallMover, WallServo  # noqa: E402

DT = 0.05
SIGMA_3 = 0.002            # confining stress [force / length^2]
STRAIN_RATE = {True: 5e-4, False: 2.5e-4}   # axial strain per unit time (smoke?)
MAX_STRAIN = 0.05


def build(smoke):
    """The sample between six walls: (atoms, box lo, box hi)."""
    size = (5.0, 5.0, 10.0) if smoke else (10.0, 10.0, 20.0)
    atoms = lsm.lattice.random_packing(size, 0.4, 0.6, dim=3, seed=1)
    add_rotation(atoms)
    x, r = atoms.positions, atoms.arrays["radius"]
    lo, hi = (x - r[:, None]).min(axis=0), (x + r[:, None]).max(axis=0)
    e = lsm.effects
    walls = e.ElasticWall.box(lo, hi, k=10.0)       # "x-", "x+", ..., "z+"
    atoms.calc = lsm.LatticeSolid([
        # cement: breaks in tension or shear (bending/torsion unlimited)
        e.RotationalBond(kn=1.0, ks=0.4, kb=0.05, kt=0.05, fn_max=0.01,
                         fs_max=0.01),
        e.RotationalFriction(k_n=1.0, k_s=0.4, mu_s=0.6, mu_d=0.5),
        *walls,
        e.ViscousDamping(nu=0.05)],          # quasi-static loading
        bond_tol=0.2)                        # bond neighbours within a 20% gap
    return atoms, lo, hi


def run(smoke=False, out=".", quiet=False):
    os.makedirs(out, exist_ok=True)

    def path(name):
        return os.path.join(out, name)

    atoms, lo, hi = build(smoke)
    atoms = lsm.parallel.distribute(atoms)   # one rank: keeps every particle
    root = atoms.comm.rank == 0
    height0 = hi[2] - lo[2]
    dyn = lsm.md.RotationalVerlet(atoms, timestep=DT)
    rate = STRAIN_RATE[bool(smoke)]
    n_steps = int(round(MAX_STRAIN / rate / DT))
    every = n_steps // 40                    # 40 frames
    log = BreakEventLog(atoms)
    dyn.attach(log, interval=1)
    h5 = H5MDWriter(path("rock.h5md"), atoms, dyn=dyn, events=log, overwrite=True)
    gsd = GSDWriter(path("rock.gsd"), atoms, dyn=dyn, overwrite=True)
    vtk = VTKWriter(path("rock.pvd"), atoms, dyn=dyn, overwrite=True)
    walls = WallLog(path("rock_walls.csv"), atoms, dyn=dyn, overwrite=True)
    for w, k in ((h5, every), (gsd, 2 * every), (vtk, 4 * every), (walls, every)):
        dyn.attach(w, interval=k)
    if not quiet:
        dyn.attach(Progress(n_steps, dyn=dyn), interval=n_steps // 5)
    for name, ax in (("x", 0), ("y", 1)):
        side = height0 * (hi[1 - ax] - lo[1 - ax])       # wall area
        for s in "-+":
            dyn.attach(WallServo(dyn, name + s, target=SIGMA_3 * side, gain=0.02,
                                 max_speed=0.01), interval=1)
    dyn.attach(WallMover(dyn, "z+", velocity=(0, 0, -rate * height0),
                         ramp=50), interval=1)
    t0 = time.perf_counter()
    dyn.run(n_steps)
    h5.close()
    gsd.close()
    seconds = time.perf_counter() - t0
    res = {"n": atoms.get_global_number_of_atoms(), "steps": dyn.nsteps,
           "seconds": seconds, "root": root}
    if root:
        res.update(post_process(path, quiet))
        if not quiet:
            print(f"{res['n']} particles, {res['n_bonds']} bonds, {dyn.nsteps} steps "
                  f"in {seconds:.1f} s on {atoms.comm.size} rank(s)")
            print(f"peak stress {res['peak']:.5f} at axial strain "
                  f"{res['strain_at_peak']:.4f}; Young's modulus {res['E']:.4f}")
            print(f"broken bonds: {res['n_broken']} ({100 * res['broken_fraction']:.1f}"
                  f"%); modes {res['modes']}")
            print(f"wrote {', '.join(res['files'])}")
    return res


# ------------------------------------------------------------ post-processing
def post_process(path, quiet=True):
    """Stress-strain and broken bonds against strain from rock.h5md (MDAnalysis)."""
    from ase_lsm.analysis import BrokenBonds, universe
    from ase_lsm.io import BREAK_MODES
    u = universe(path("rock.h5md"))      # an MDAnalysis Universe (+ bond state)
    strain, stress = [], []
    for ts in u.trajectory:
        z = ts.data["wall_z+/origin"][2] - ts.data["wall_z-/origin"][2]
        area = ((ts.data["wall_x+/origin"][0] - ts.data["wall_x-/origin"][0])
                * (ts.data["wall_y+/origin"][1] - ts.data["wall_y-/origin"][1]))
        if not strain:
            z0 = z
        strain.append((z0 - z) / z0)
        stress.append(ts.data["wall_z+/force"][2] / area)   # compression > 0
    strain, stress = np.array(strain), np.array(stress)
    bb = BrokenBonds(u).run()
    nb = bb.results.n_broken
    mode = u.lsm.break_mode              # per bond: index into BREAK_MODES, -1 intact
    modes = {m: int(np.count_nonzero(mode == k)) for k, m in enumerate(BREAK_MODES)}
    ipk = int(np.argmax(stress))
    small = (strain > 0.1 * strain[ipk]) & (strain < 0.5 * strain[ipk])
    E = float(np.polyfit(strain[small], stress[small], 1)[0]) if small.sum() > 1 \
        else float("nan")
    fig, axs = plt.subplots(1, 2, figsize=(11, 4.5))
    axs[0].plot(strain, stress, "o-", ms=3)
    axs[0].set_xlabel("axial strain")
    axs[0].set_ylabel("axial stress (top wall force / area)")
    axs[0].set_title(f"confining stress {SIGMA_3}: peak {stress[ipk]:.4f}")
    axs[1].plot(strain, nb, "o-", ms=3, color="C3")
    axs[1].set_xlabel("axial strain")
    axs[1].set_ylabel("broken bonds")
    axs[1].set_title(", ".join(f"{k} {v}" for k, v in modes.items() if v))
    fig.tight_layout()
    png = path("rock_compression.png")
    fig.savefig(png, dpi=100)
    plt.close(fig)
    n_bonds = len(u.lsm.bonds)
    u.trajectory.close()
    return {"strain": strain, "stress": stress, "n_broken_per_frame": nb,
            "peak": float(stress[ipk]), "strain_at_peak": float(strain[ipk]),
            "E": E, "n_bonds": n_bonds, "n_broken": int(nb[-1]),
            "broken_fraction": float(nb[-1]) / max(n_bonds, 1), "modes": modes,
            "files": [os.path.basename(p) for p in (
                path("rock.h5md"), path("rock.gsd"), path("rock.pvd"),
                path("rock_walls.csv"), png)]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true",
                    default=bool(os.environ.get("ASE_LSM_SMOKE")))
    ap.add_argument("--out", default=".")
    a = ap.parse_args(argv)
    return run(a.smoke, a.out)


if __name__ == "__main__":
    main()
