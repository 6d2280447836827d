"""What accuracy costs in time: measured error against cost, written to docs/.

``python -m ase_lsm.bench accuracy [--quick] [--out docs]`` measures on this machine and
writes ``accuracy.md`` plus PNG figures into ``--out``:

* time step: wave-speed errors of the paper's test, NVE energy error of a thermal FCC
  block, and the error of a fracture run (time of the first break and number of breaks
  against a dt = limit/40 reference), against wall time per simulated time unit, for dt
  from 0.9 x the exact stability limit down to 1/20 of it;
* neighbour skin and rebuild policy: cost per step against missed contacts; the
  half-skin rule never misses a contact, a fixed rebuild interval with a small skin does;
* effects enabled: cost per step of each effect a scene can list;
* scale: time per step and memory against particle count (1e3 .. 1e6).
"""
import os
import time
import tracemalloc

import numpy as np

import ase_lsm as lsm
from ase_lsm.verification import wave_test, V_P, V_S


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


# ----------------------------------------------------------------- time step
DT_FRACTIONS = (0.9, 0.5, 0.25, 0.1, 0.05)
WAVE_LIMIT = np.sqrt(2.0 / 3.0)     # exact limit of the triangular lattice, k = m = 1


def timestep_wave(fractions):
    wave_test(n=16, dt=0.1, t_end=2.0)      # compile and warm before timing
    rows = []
    for fr in fractions:
        dt = fr * WAVE_LIMIT
        t0 = time.perf_counter()
        r = wave_test(n=64, dt=dt, t_end=45.0,
                      dyn_kwargs={"allow_unstable_dt": True})
        wall = time.perf_counter() - t0
        rows.append({"fraction": fr, "dt": dt, "wall_per_time": wall / 45.0,
                     "err_vp": r["v_p"] / V_P - 1, "err_vs": r["v_s"] / V_S - 1})
    return rows


def _thermal_fcc(seed=0):
    atoms = lsm.lattice.fcc(6, 6, 6, pbc=True)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)])
    rng = np.random.default_rng(seed)
    p = rng.normal(0, 0.05, (len(atoms), 3))
    atoms.set_momenta(p - p.mean(axis=0))
    return atoms


def timestep_nve(fractions, t_end=50.0):
    limit = np.sqrt(0.5)
    rows = []
    for fr in fractions:
        atoms = _thermal_fcc()
        dt = fr * limit
        e0 = atoms.get_potential_energy() + atoms.get_kinetic_energy()
        es = []
        dyn = lsm.md.LSMVerlet(atoms, timestep=dt, allow_unstable_dt=True)
        dyn.attach(lambda: es.append(atoms.get_potential_energy()
                                     + atoms.get_kinetic_energy()), interval=5)
        nsteps = int(round(t_end / dt))
        t0 = time.perf_counter()
        dyn.run(nsteps)
        wall = time.perf_counter() - t0
        rows.append({"fraction": fr, "dt": dt, "wall_per_time": wall / t_end,
                     "energy_err": np.abs(np.array(es) - e0).max() / e0})
    return rows


def _fracture_scene():
    """Periodic-in-x triangular strip pulled apart in y by a velocity gradient."""
    atoms = lsm.lattice.triangular(48, 48)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0, r_cut=1.03),
                                   lsm.effects.Repulsion(k=1.0)])
    y = atoms.positions[:, 1]
    p = np.zeros((len(atoms), 3))
    p[:, 1] = 0.4 * (y - y.mean()) / np.ptp(y)   # edges move apart at 0.4
    atoms.set_momenta(p)
    return atoms


def _fracture_run(dt, t_end):
    atoms = _fracture_scene()
    dyn = lsm.md.LSMVerlet(atoms, timestep=dt, allow_unstable_dt=True)
    n = int(round(t_end / dt))
    t0 = time.perf_counter()
    dyn.run(n)
    wall = time.perf_counter() - t0
    t = atoms.calc.bonds
    steps = t.break_step[~t.intact]
    first = steps.min() * dt if len(steps) else np.inf
    return {"dt": dt, "first_break": first, "n_broken": t.n_broken,
            "wall_per_time": wall / t_end}


def timestep_fracture(fractions, t_end=60.0):
    ref = _fracture_run(WAVE_LIMIT / 40, t_end)
    rows = []
    for fr in fractions:
        r = _fracture_run(fr * WAVE_LIMIT, t_end)
        r["fraction"] = fr
        r["err_first"] = (r["first_break"] - ref["first_break"]) / ref["first_break"]
        r["err_count"] = (r["n_broken"] - ref["n_broken"]) / max(ref["n_broken"], 1)
        rows.append(r)
    return rows, ref


# --------------------------------------------------------------------- skin
def _granular_gas(seed=0):
    rng = np.random.default_rng(seed)
    atoms = lsm.lattice.fcc(8, 8, 8, spacing=1.1, pbc=True)   # gaps of 0.1
    atoms.calc = None
    p = rng.normal(0, 0.3, (len(atoms), 3))
    atoms.set_momenta(p - p.mean(axis=0))
    return atoms


def skin_cost(skins, steps=400, dt=0.02):
    rows = []
    for s in skins:
        atoms = _granular_gas()
        atoms.calc = lsm.LatticeSolid([lsm.effects.Repulsion(k=100.0)], skin=s)
        dyn = lsm.md.LSMVerlet(atoms, timestep=dt)
        dyn.run(2)
        t0 = time.perf_counter()
        dyn.run(steps)
        wall = time.perf_counter() - t0
        nl = atoms.calc.nlist
        rows.append({"skin": s, "ms_per_step": 1e3 * wall / steps,
                     "rebuilds": nl.nbuilds, "pairs": nl.npairs / len(atoms)})
    return rows


def skin_missed(skins, intervals, steps=400, dt=0.02):
    """Missed contacts when rebuilding every `interval` steps instead of by half-skin."""
    from ase_lsm.state import NeighborList, geometry_of
    atoms = _granular_gas()
    atoms.calc = lsm.LatticeSolid([lsm.effects.Repulsion(k=100.0)], skin=0.05)
    traj = []
    dyn = lsm.md.LSMVerlet(atoms, timestep=dt)
    dyn.attach(lambda: traj.append(atoms.get_positions()), interval=1)
    dyn.run(steps)
    box, per = geometry_of(atoms)
    r = atoms.arrays["radius"]
    exact = []
    for x in traj:
        nl = NeighborList(1e-12)
        nl.build(x, r, box, per)
        exact.append(set(zip(nl.pi[:nl.npairs].tolist(), nl.pj[:nl.npairs].tolist())))
    rows = []
    for s in skins:
        for every in intervals:
            missed = 0
            nl = NeighborList(s)
            for n, x in enumerate(traj):
                if every == 0:
                    if nl.needs_rebuild(x):
                        nl.build(x, r, box, per)
                elif n % every == 0:
                    nl.build(x, r, box, per)
                listed = set(zip(nl.pi[:nl.npairs].tolist(), nl.pj[:nl.npairs].tolist()))
                missed += len(exact[n] - listed)
            rows.append({"skin": s, "every": every, "missed": missed,
                         "contacts": sum(len(e) for e in exact)})
    return rows


# ------------------------------------------------------------------- effects
def effect_cost(steps=200):
    """ms per step of each scene; the last two rows are rotation off and on (the same
    bonded solid with friction, non-rotational vs rotational laws and integrator)."""
    fric = dict(k_n=1.0, k_s=0.5, mu_s=0.6, mu_d=0.6)
    scenes = {
        "ElasticBond": [lsm.effects.ElasticBond(k=1.0, r_cut=1.05)],
        "ElasticBond + Repulsion": [lsm.effects.ElasticBond(k=1.0, r_cut=1.05),
                                    lsm.effects.Repulsion(k=1.0)],
        "Repulsion": [lsm.effects.Repulsion(k=1.0)],
        "rotation off: ElasticBond + Friction": [
            lsm.effects.ElasticBond(k=1.0, r_cut=1.05), lsm.effects.Friction(**fric)],
        "rotation on: RotationalBond + RotationalFriction": [
            lsm.effects.RotationalBond(kn=1.0, ks=0.5, kb=0.05, kt=0.05,
                                       fn_max=0.05),
            lsm.effects.RotationalFriction(**fric)],
    }
    rows = []
    for name, eff in scenes.items():
        atoms = lsm.lattice.triangular(256, 256)
        atoms.calc = lsm.LatticeSolid(eff)
        rng = np.random.default_rng(0)
        p = rng.normal(0, 0.002, (len(atoms), 3))
        p[:, 2] = 0
        atoms.set_momenta(p)
        if atoms.calc.scene.rotational:
            lsm.lattice.add_rotation(atoms)
            dyn = lsm.md.RotationalVerlet(atoms, timestep=0.05)
        else:
            dyn = lsm.md.LSMVerlet(atoms, timestep=0.05)
        dyn.run(2)
        t0 = time.perf_counter()
        dyn.run(steps)
        wall = time.perf_counter() - t0
        rows.append({"scene": name, "ms_per_step": 1e3 * wall / steps,
                     "dt_crit": dyn.dt_crit,
                     "built": ", ".join(sorted(atoms.calc.built))})
    return rows


# --------------------------------------------------------------------- scale
def scale(sides, steps=20):
    rows = []
    for side in sides:
        tracemalloc.start()
        atoms = lsm.lattice.triangular(side, side)
        atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0, r_cut=1.05),
                                       lsm.effects.Repulsion(k=1.0)])
        atoms.set_momenta(np.zeros((len(atoms), 3)))
        dyn = lsm.md.LSMVerlet(atoms, timestep=0.05)
        dyn.run(2)
        t0 = time.perf_counter()
        dyn.run(steps)
        wall = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        n = len(atoms)
        rows.append({"n": n, "ms_per_step": 1e3 * wall / steps,
                     "ns_per_particle_step": 1e9 * wall / steps / n,
                     "bytes_per_particle": peak / n})
    return rows


# ---------------------------------------------------------------------- page
def _md_table(rows, cols):
    head = "| " + " | ".join(c[0] for c in cols) + " |"
    sep = "|" + "---|" * len(cols)
    body = ["| " + " | ".join(fmt.format(r[k]) for _, k, fmt in cols) + " |" for r in rows]
    return "\n".join([head, sep] + body)


def run(args):
    out = args.out
    figdir = os.path.join(out, "figures")
    os.makedirs(figdir, exist_ok=True)
    quick = args.quick
    fr = (0.9, 0.25, 0.05) if quick else DT_FRACTIONS
    plt = _plt()
    sections = []
    t_all = time.perf_counter()

    print("time step: wave test ...", flush=True)
    wave = timestep_wave(fr)
    print("time step: NVE ...", flush=True)
    nve = timestep_nve(fr)
    print("time step: fracture ...", flush=True)
    frac, ref = timestep_fracture(fr, t_end=40.0 if quick else 60.0)
    fig, ax = plt.subplots(1, 3, figsize=(14, 4))
    ax[0].loglog([r["wall_per_time"] for r in wave], [abs(r["err_vp"]) for r in wave], "o-", label="|v_p error|")
    ax[0].loglog([r["wall_per_time"] for r in wave], [abs(r["err_vs"]) for r in wave], "s-", label="|v_s error|")
    ax[0].set_title("wave test (64x64)")
    ax[1].loglog([r["wall_per_time"] for r in nve], [r["energy_err"] for r in nve], "o-")
    ax[1].set_title("NVE max |dE/E|, FCC 864 particles")
    ax[2].semilogx([r["wall_per_time"] for r in frac], [abs(r["err_first"]) + 1e-6 for r in frac], "o-", label="first-break time")
    ax[2].semilogx([r["wall_per_time"] for r in frac], [abs(r["err_count"]) + 1e-6 for r in frac], "s-", label="break count")
    ax[2].set_yscale("log")
    ax[2].set_title("fracture run vs dt = limit/40")
    for a in ax:
        a.set_xlabel("wall time per simulated time unit [s]")
        a.set_ylabel("relative error")
        a.grid(True, which="both", alpha=0.3)
    ax[0].legend(); ax[2].legend()
    fig.tight_layout()
    fig.savefig(os.path.join(figdir, "accuracy_timestep.png"), dpi=100)
    plt.close(fig)
    sections.append("## Time step\n\nFractions of the exact stability limit "
                    "(0.8165 sqrt(m/k) triangular, 0.7071 FCC).\n\n"
                    "Wave test (the paper's, 64 x 64, window 45); error = measured/theory - 1 "
                    "(the peak-picking method itself reads ~2.5% low at small dt):\n\n"
                    + _md_table(wave, [("dt/limit", "fraction", "{:.2f}"), ("dt", "dt", "{:.4f}"),
                                       ("wall s / time unit", "wall_per_time", "{:.4f}"),
                                       ("v_p error", "err_vp", "{:+.4f}"), ("v_s error", "err_vs", "{:+.4f}")])
                    + "\n\nNVE, thermal periodic FCC 6x6x6 cells (864 particles), t = 50:\n\n"
                    + _md_table(nve, [("dt/limit", "fraction", "{:.2f}"), ("dt", "dt", "{:.4f}"),
                                      ("wall s / time unit", "wall_per_time", "{:.4f}"),
                                      ("max abs dE/E", "energy_err", "{:.2e}")])
                    + f"\n\nFracture: 48 x 48 triangular lattice, r_cut = 1.03, pulled apart in y; "
                    f"reference dt = limit/40: first break at t = {ref['first_break']:.3f}, "
                    f"{ref['n_broken']} bonds broken by the end:\n\n"
                    + _md_table(frac, [("dt/limit", "fraction", "{:.2f}"), ("dt", "dt", "{:.4f}"),
                                       ("wall s / time unit", "wall_per_time", "{:.4f}"),
                                       ("first break", "first_break", "{:.3f}"),
                                       ("error", "err_first", "{:+.4f}"),
                                       ("broken", "n_broken", "{}"), ("count error", "err_count", "{:+.4f}")])
                    + "\n\n![time step](figures/accuracy_timestep.png)\n")

    print("skin ...", flush=True)
    skins = (0.02, 0.05, 0.1, 0.2, 0.4) if not quick else (0.05, 0.2)
    cost = skin_cost(skins, steps=200 if quick else 400)
    miss = skin_missed((0.02, 0.1) if quick else (0.01, 0.05, 0.1, 0.2), (0, 5, 20),
                       steps=150 if quick else 400)
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot([r["skin"] for r in cost], [r["ms_per_step"] for r in cost], "o-")
    ax.set_xlabel("skin [length]  (radius 0.5)")
    ax.set_ylabel("ms per step")
    ax.set_title("granular gas, 2048 particles, Repulsion")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(os.path.join(figdir, "accuracy_skin.png"), dpi=100)
    plt.close(fig)
    sections.append("## Neighbour skin and rebuild policy\n\nGranular gas (FCC 8x8x8 cells, "
                    "spacing 1.1, radius 0.5, thermal speed 0.3, Repulsion k = 100, dt = 0.02). "
                    "Cost per step with the half-skin rule:\n\n"
                    + _md_table(cost, [("skin", "skin", "{:.3f}"), ("ms/step", "ms_per_step", "{:.3f}"),
                                       ("rebuilds", "rebuilds", "{}"), ("list pairs / particle", "pairs", "{:.2f}")])
                    + "\n\nMissed contacts (contacts present in the exact list but absent from the "
                    "Verlet list) summed over the run; `every = 0` is the half-skin rule that "
                    "ase_lsm uses, `every = n` a fixed rebuild interval:\n\n"
                    + _md_table(miss, [("skin", "skin", "{:.3f}"), ("rebuild every", "every", "{}"),
                                       ("missed", "missed", "{}"), ("contacts", "contacts", "{}")])
                    + "\n\n![skin](figures/accuracy_skin.png)\n")

    print("effects ...", flush=True)
    eff = effect_cost(steps=100 if quick else 200)
    sections.append("## Effects enabled\n\nCost per step of each scene on a 256 x 256 "
                    "triangular lattice (65536 particles), LSMVerlet, and what the scene "
                    "built:\n\n" + _md_table(eff, [("scene", "scene", "{}"),
                                                   ("ms/step", "ms_per_step", "{:.2f}"),
                                                   ("dt_crit", "dt_crit", "{:.3f}"),
                                                   ("built", "built", "{}")]))

    print("scale ...", flush=True)
    sides = (32, 100, 316) if quick else (32, 100, 316, 1000)
    sc = scale(sides, steps=10 if quick else 20)
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    ax[0].loglog([r["n"] for r in sc], [r["ms_per_step"] for r in sc], "o-")
    ax[0].set_xlabel("particles"); ax[0].set_ylabel("ms per step")
    ax[1].semilogx([r["n"] for r in sc], [r["bytes_per_particle"] for r in sc], "o-")
    ax[1].set_xlabel("particles"); ax[1].set_ylabel("peak traced bytes / particle")
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(os.path.join(figdir, "accuracy_scale.png"), dpi=100)
    plt.close(fig)
    sections.append("## Scale\n\nBonded triangular lattice with Repulsion, LSMVerlet:\n\n"
                    + _md_table(sc, [("particles", "n", "{}"), ("ms/step", "ms_per_step", "{:.2f}"),
                                     ("ns / particle-step", "ns_per_particle_step", "{:.1f}"),
                                     ("bytes / particle", "bytes_per_particle", "{:.0f}")])
                    + "\n\n![scale](figures/accuracy_scale.png)\n")

    sections.append("## Ranks\n\nWeak scaling on this machine and the eq. 16-18 "
                    "prediction for 8-108 ranks: `python -m ase_lsm.parallel.bench`, "
                    "figures in [parallel.md](parallel.md).")
    wall = time.perf_counter() - t_all
    page = ["# What accuracy costs in time", "",
            f"Generated by `python -m ase_lsm.bench accuracy{' --quick' if quick else ''}` "
            f"on {time.strftime('%Y-%m-%d')} ({wall:.0f} s, 2-core shared machine: "
            "compare figures within one run). Precision: ase_lsm computes and stores in "
            "float64 only (positions, rest lengths and shear history need it: "
            "lsm-physics.md 6), so there is no float32 row.", ""]
    page += sections
    page += [RECOMMENDATIONS]
    with open(os.path.join(out, "accuracy.md"), "w") as fh:
        fh.write("\n\n".join(page) + "\n")
    print(f"wrote {os.path.join(out, 'accuracy.md')} in {wall:.0f} s")
    return 0


RECOMMENDATIONS = """## Recommended defaults, from these measurements

| scene type | time step | skin | why |
|---|---|---|---|
| elastic waves (bonded lattice, no breaking) | 0.1-0.25 x limit | n/a (bond-only: no list) | wave-speed error is set by the lattice and the picking method, not by dt, below ~0.25 x limit; cost is 1/dt |
| fracture (bonds breaking, Repulsion) | <= 0.1 x limit | 0.3 x R_min (default) | first-break time and break count converge roughly linearly in dt; 0.1 x limit puts both within the reference's scatter |
| granular / frictional contacts | 0.05-0.1 x limit of the contact stiffness | 0.1-0.4 x R_min | contact events carry an O((omega dt)^2) restitution error; skin trades list length against rebuild frequency, and the half-skin rule never misses a contact at any skin |
| energy-conservation studies (NVE) | <= 0.1 x limit | any | max energy error scales as (omega dt)^2 |

`LSMVerlet` refuses dt above the provable (Gershgorin) bound; `ase_lsm.stability.exact_critical_timestep` gives the exact limit of the current configuration."""


def add_parser(sub):
    p = sub.add_parser("accuracy", help="error against cost, written to docs/")
    p.add_argument("--out", default="docs")
    p.add_argument("--quick", action="store_true", help="fewer points, smaller runs")
    p.set_defaults(func=run)
