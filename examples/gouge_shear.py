"""A frictional gouge layer sheared between two rough bonded plates (stick-slip).

2D, periodic along the shear direction x. A polydisperse random packing is split into
a lower plate, a gouge layer of unbonded grains and an upper plate; each plate is bonded
internally (rough at the grain scale where it meets the gouge). The bottom layer of the
lower plate is held by a fixed ``BondedWall``; the top layer of the upper plate is held by
a wall that a servo pushes down with a constant normal force and a mover drags along x
at a constant velocity (Mora & Place 1994, 1998; Latham, Abe & Mora 2006). Prints the
macroscopic friction coefficient mu = F_shear / F_normal on the driven wall (mean,
standard deviation, slip events) and the energy budget; writes mu(t) and a snapshot.
Grain friction mu_p = 0.3 as in Latham, Abe & Mora (2005), who report a macroscopic
E[mu] ~ 0.6 for non-rotational 2D gouge (their geometry and loading differ in detail).

    python examples/gouge_shear.py [--smoke] [--out gouge.png]
"""
import argparse
import os
import time

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import ase_lsm as lsm  # noqa: E402
from ase_lsm.loading import WallMover, WallServo  # noqa: E402

LOWER, UPPER, GOUGE, BOTTOM, TOP = 1, 2, 3, 4, 5
DROP = 0.1      # a slip event: mu falls by more than this below its running maximum


def count_slips(mu, drop):
    """Number of drops of ``mu`` by more than ``drop`` below its running maximum
    (the maximum restarts after each event)."""
    events, top = 0, -np.inf
    for v in mu:
        if not np.isfinite(v):
            continue
        top = max(top, v)
        if v < top - drop:
            events += 1
            top = v
    return events


def build(smoke):
    lx, ly = (24.0, 18.0) if smoke else (40.0, 24.0)
    atoms = lsm.lattice.random_packing((lx, ly), 0.4, 0.6, dim=2, seed=3, mass=1.0)
    atoms.pbc = (True, False, False)          # walls of the packing at x = 0, lx touch
    y = atoms.positions[:, 1]
    third = ly / 3
    tags = np.full(len(atoms), GOUGE)
    tags[y < third] = LOWER
    tags[y > 2 * third] = UPPER
    tags[y < 1.0] = BOTTOM
    tags[y > ly - 1.0] = TOP
    atoms.set_tags(tags)
    return atoms, lx, ly


def run(smoke=False, out="gouge.png", quiet=False):
    atoms, lx, ly = build(smoke)
    e = lsm.effects
    sigma_n = 0.01                              # normal stress [force / length]
    f_normal = sigma_n * lx
    atoms.calc = lsm.LatticeSolid([
        e.ElasticBond(k=1.0, within=((LOWER, BOTTOM), (UPPER, TOP))),
        e.Friction(k_n=1.0, k_s=0.5, mu_s=0.35, mu_d=0.3),
        e.BondedWall("bottom", origin=(0, 0, 0), normal=(0, 1, 0), k=5.0,
                     tags=(BOTTOM,)),
        e.BondedWall("top", origin=(0, ly, 0), normal=(0, -1, 0), k=5.0, tags=(TOP,)),
        e.ViscousDamping(nu=0.01)], bond_tol=0.3)
    atoms.set_momenta(np.zeros((len(atoms), 3)))
    atoms.get_forces()
    dt = 0.1
    dyn = lsm.md.LSMVerlet(atoms, timestep=dt)
    servo = WallServo(dyn, "top", target=f_normal, gain=0.02, max_speed=0.02)
    dyn.attach(servo, interval=1)
    v_shear = 0.01
    t_settle = 100.0
    steps_settle = int(t_settle / dt)
    dyn.run(steps_settle)                        # apply the normal load first
    dyn.attach(WallMover(dyn, "top", velocity=(v_shear, 0, 0), ramp=200), interval=1)
    top = atoms.calc.walls["top"]
    calc = atoms.calc
    t, mu, ek, gap = [], [], [], []
    b0 = calc.energy_budget(atoms)

    def record():
        t.append(dyn.get_time())
        fn = -top.force @ top.normal             # particles push the wall up
        mu.append(-top.force[0] / fn if fn > 0 else np.nan)   # resists the drag
        ek.append(atoms.get_kinetic_energy())
        gap.append(top.origin[1])
    dyn.attach(record, interval=10)
    shear = 4.0 if smoke else 12.0               # shear displacement of the top wall
    t0 = time.perf_counter()
    dyn.run(int(shear / v_shear / dt))
    wall = time.perf_counter() - t0
    t, mu, ek, gap = map(np.array, (t, mu, ek, gap))
    steady = t > t[0] + 0.3 * (t[-1] - t[0])
    m = mu[steady]
    events = count_slips(m, DROP)
    b = calc.energy_budget(atoms)
    res = {"mu_mean": float(np.nanmean(m)), "mu_std": float(np.nanstd(m)),
           "events": events, "n": len(atoms), "wall": wall, "budget": b,
           "budget_start": b0, "broken": calc.bonds.n_broken,
           "dilatancy": float(gap[-1] - gap[0])}
    if not quiet:
        print(f"{len(atoms)} particles ({np.sum(atoms.get_tags() == GOUGE)} gouge), "
              f"{len(calc.bonds)} bonds; sheared {shear} at v = {v_shear} in {wall:.1f} s")
        print(f"friction coefficient mu = F_shear / F_normal: mean {res['mu_mean']:.3f}, "
              f"std {res['mu_std']:.3f}, {events} slip events (drops of mu > {DROP})")
        print(f"normal force held at {-top.force @ top.normal:.4f} (target {f_normal:.4f});"
              f" plate separation change {res['dilatancy']:+.4f}")
        print("energy budget since shear start: wall work "
              f"{b['wall_work'] - b0['wall_work']:.5f} = kinetic "
              f"{b['kinetic'] - b0['kinetic']:+.5f} + potential "
              f"{b['potential'] - b0['potential']:+.5f} + dissipated "
              f"{b['dissipated'] - b0['dissipated']:.5f} + released "
              f"{b['released'] - b0['released']:.5f}  (residual "
              f"{(b['total'] - b0['total']):+.2e})")
    fig, axs = plt.subplots(2, 1, figsize=(10, 8))
    axs[0].plot(t, mu, lw=0.8)
    axs[0].set_xlabel("time")
    axs[0].set_ylabel("mu = F_shear / F_normal")
    axs[0].set_title(f"gouge shear: mean mu = {res['mu_mean']:.3f}, {events} slip events")
    ax2 = axs[0].twinx()
    ax2.plot(t, ek, "r-", lw=0.5, alpha=0.6)
    ax2.set_ylabel("kinetic energy", color="r")
    x = atoms.positions
    tg = atoms.get_tags()
    colours = {LOWER: "tab:blue", BOTTOM: "navy", UPPER: "tab:green", TOP: "darkgreen",
               GOUGE: "tab:orange"}
    for tag, c in colours.items():
        s = tg == tag
        axs[1].scatter(x[s, 0] % lx, x[s, 1], s=12, c=c)
    axs[1].set_aspect("equal")
    axs[1].set_title("final configuration (orange: gouge)")
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    if not quiet:
        print(f"wrote {out}")
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true",
                    default=bool(os.environ.get("ASE_LSM_SMOKE")))
    ap.add_argument("--out", default="gouge.png")
    a = ap.parse_args(argv)
    return run(a.smoke, a.out)


if __name__ == "__main__":
    main()
