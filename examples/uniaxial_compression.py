"""Uniaxial compression of a bonded sample between two walls, to failure.

The bottom and top particle layers are tied to two walls (``BondedWall`` with
``k_shear = 0``, so the sample can expand sideways); the top wall moves down at a
constant strain rate; broken bonds turn into frictional contacts. Prints Young's
modulus from the initial slope (compared with lattice theory for a regular lattice),
the peak strength and the broken-bond fraction; writes the stress-strain curve and a
map of broken bonds.

Lattice theory (lsm-physics.md 4.1, 4.2, 4.7), nearest-neighbour springs k, spacing a:
2D triangular E = 2k / sqrt(3) = 1.155 k (force per length, isotropic), compressive
strength along y 2 sqrt(3) k eps_b = 3.46 k eps_b (the x bonds fail in tension through
the Poisson expansion, eps_b = r_cut - 1); 3D FCC along [100] E = 0.943 k / a.

    python examples/uniaxial_compression.py [--sample regular|random] [--dim 2|3]
                                            [--smoke] [--out compression.png]
"""
import argparse
import os
import time

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import ase_lsm as lsm  # noqa: E402
from ase_lsm.loading import WallMover  # noqa: E402

K, R_CUT = 1.0, 1.01


def build(sample, dim, smoke):
    if sample == "regular" and dim == 2:
        nx, ny = (12, 24) if smoke else (20, 40)
        atoms = lsm.lattice.triangular(nx, ny)
        theory = {"E": 2 * K / np.sqrt(3), "peak": 2 * np.sqrt(3) * K * (R_CUT - 1)}
    elif sample == "regular":
        n = (3, 3, 6) if smoke else (4, 4, 8)
        atoms = lsm.lattice.fcc(*n)
        theory = {"E": np.sqrt(8.0 / 9.0) * K, "peak": None}   # E100 = 0.9428 k/a
    else:
        size = ((14.0, 28.0) if smoke else (24.0, 48.0)) if dim == 2 else \
            ((7.0, 7.0, 14.0) if smoke else (10.0, 10.0, 20.0))
        atoms = lsm.lattice.random_packing(size, 0.4, 0.6, dim=dim, seed=1, mass=1.0)
        theory = {"E": None, "peak": None}
    ax = dim - 1                                   # loading axis: y in 2D, z in 3D
    h = atoms.positions[:, ax]
    band = 0.3 if sample == "regular" else 0.6
    tags = np.zeros(len(atoms), dtype=int)
    tags[h < h.min() + band] = 1
    tags[h > h.max() - band] = 2
    atoms.set_tags(tags)
    return atoms, theory, ax


def run(sample="regular", dim=2, smoke=False, out="compression.png", quiet=False):
    atoms, theory, ax = build(sample, dim, smoke)
    normal = np.zeros(3)
    normal[ax] = 1.0
    h = atoms.positions[:, ax]
    lo, hi = h.min(), h.max()
    e = lsm.effects
    atoms.calc = lsm.LatticeSolid([
        e.ElasticBond(k=K, r_cut=R_CUT),
        e.Friction(k_n=K, k_s=0.5 * K, mu_s=0.6, mu_d=0.5),
        e.BondedWall("bottom", origin=tuple(lo * normal), normal=tuple(normal),
                     k=10 * K, tags=(1,), k_shear=0.0),
        e.BondedWall("top", origin=tuple(hi * normal), normal=tuple(-normal),
                     k=10 * K, tags=(2,), k_shear=0.0),
        e.ViscousDamping(nu=0.02)],
        # a random packing has ~4 (2D) / ~6 (3D) touching neighbours, the isostatic
        # point of central-force networks: bonding neighbours within a 30% gap as well
        # makes the bonded network rigid (rest length = length at bonding: stress-free)
        bond_tol=0.01 if sample == "regular" else 0.3)
    atoms.set_momenta(np.zeros((len(atoms), 3)))
    n_bonds = len(atoms.calc.bonds) if atoms.get_forces() is not None else 0
    height = hi - lo
    cross = np.ptp(atoms.positions[:, 0]) + 2 * atoms.arrays["radius"].mean()
    if dim == 3:
        cross *= np.ptp(atoms.positions[:, 1]) + 2 * atoms.arrays["radius"].mean()
    rate = 2e-5                                 # strain per unit time (quasi-static)
    dt = 0.1
    dyn = lsm.md.LSMVerlet(atoms, timestep=dt)
    top = atoms.calc.walls["top"]
    dyn.attach(WallMover(dyn, "top", velocity=-rate * height * normal, ramp=100),
               interval=1)
    strain, stress, broken = [], [], []

    def record():
        strain.append(-top.displacement[ax] / height)
        stress.append(top.force[ax] / cross)      # compression positive
        broken.append(atoms.calc.bonds.n_broken)
    dyn.attach(record, interval=20)
    max_strain = 0.06 if dim == 2 else 0.05
    t0 = time.perf_counter()
    steps = 0
    while True:
        dyn.run(500)
        steps += 500
        s = np.array(stress)
        if strain[-1] > max_strain or (len(s) > 50 and s.max() > 0 and
                                        s[-1] < 0.5 * s.max() and strain[-1] > 0.01):
            break
    wall = time.perf_counter() - t0
    strain, stress = np.array(strain), np.array(stress)
    ipk = int(np.argmax(stress))
    # initial slope: between 10% and 50% of the strain at peak (after the start-up
    # transient of the wall ramp, before pre-peak bond breaking)
    small = (strain > 0.1 * strain[ipk]) & (strain < 0.5 * strain[ipk])
    E = np.polyfit(strain[small], stress[small], 1)[0]
    res = {"E": E, "peak": stress[ipk], "strain_at_peak": strain[ipk],
           "broken_fraction": atoms.calc.bonds.n_broken / max(n_bonds, 1),
           "n": len(atoms), "steps": steps, "wall": wall, "theory": theory}
    if not quiet:
        print(f"{sample} {dim}D sample, {len(atoms)} particles, {n_bonds} bonds; "
              f"{steps} steps in {wall:.1f} s")
        th = theory["E"]
        print(f"Young's modulus E = {E:.4f}" + (f"   theory {th:.4f}   ratio {E / th:.3f}"
                                                if th else ""))
        thp = theory["peak"]
        print(f"peak strength {stress[ipk]:.5f} at strain {strain[ipk]:.4f}"
              + (f"   theory {thp:.5f}   ratio {stress[ipk] / thp:.3f}" if thp else ""))
        print(f"broken bonds: {atoms.calc.bonds.n_broken} ({100 * res['broken_fraction']:.1f}%)")
    fig, axs = plt.subplots(1, 2, figsize=(11, 5))
    axs[0].plot(strain, stress, "-")
    if theory["E"]:
        xs = np.linspace(0, strain[ipk], 10)
        axs[0].plot(xs, theory["E"] * xs, "k--", lw=0.8, label="lattice theory E")
        axs[0].legend()
    axs[0].set_xlabel("axial strain")
    axs[0].set_ylabel("axial stress" + (" [force/length]" if dim == 2 else ""))
    axs[0].set_title(f"{sample} {dim}D: E = {E:.3f}, peak = {stress[ipk]:.4f}")
    t = atoms.calc.bonds
    b = ~t.intact
    mid = 0.5 * (atoms.positions[t.i[b]] + atoms.positions[t.j[b]])
    x0 = atoms.positions
    axs[1].scatter(x0[:, 0], x0[:, ax], s=2, c="0.8")
    sc = axs[1].scatter(mid[:, 0], mid[:, ax], s=6, c=t.break_step[b] * dt, cmap="viridis")
    fig.colorbar(sc, ax=axs[1], label="time of break")
    axs[1].set_aspect("equal")
    axs[1].set_title("broken bonds (fracture pattern)")
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    if not quiet:
        print(f"wrote {out}")
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sample", choices=["regular", "random"], default="regular")
    ap.add_argument("--dim", type=int, choices=[2, 3], default=2)
    ap.add_argument("--smoke", action="store_true",
                    default=bool(os.environ.get("ASE_LSM_SMOKE")))
    ap.add_argument("--out", default="compression.png")
    a = ap.parse_args(argv)
    return run(a.sample, a.dim, a.smoke, a.out)


if __name__ == "__main__":
    main()
