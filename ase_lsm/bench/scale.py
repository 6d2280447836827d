"""Scale curve: build, first evaluation, step cost and memory from 1e3 to 1e7 particles.

``python -m ase_lsm.bench scale [--max 1e7] [--out docs/benchmarks.md]
[--figure docs/figures/scale.png]``

Each size runs in a fresh interpreter (so one size's memory cannot hide in another's
peak): build the sample, make the calculator's first evaluation (bond creation by
touching pairs + the neighbour list when the scene has one), run LSMVerlet steps
(about 2e7 particle-steps, at least 5), and report

* build [s], first evaluation [s], and the bond search alone
  (``state.neighbors.touching_pairs``) [s];
* ns per particle-step of LSMVerlet (RotationalVerlet for the rotating rock);
* peak traced bytes per particle: ``tracemalloc`` peak over build + first evaluation
  + steps / N (numpy registers its buffers with tracemalloc, so this counts every
  array, ASE's and the calculator's, and the temporaries of the build and the bond
  search; not the interpreter, numba's code or allocator slack);
* RSS bytes per particle: growth of the process' maximum resident set
  (``ru_maxrss``) over the same span / N (includes allocator slack; at small N it
  is dominated by page granularity and numba's compiled code).

Scenes: ``tri`` 2D bonded triangular lattice (ElasticBond k = 1, breaking at
r_cut = 1.05, thermal speeds 0.002, dt = 0.05, as ``bench throughput``), ``fcc`` 3D
bonded FCC, ``pack`` 3D random packing (radii [0.4, 0.8], build only: its
first evaluation is a contact scene's), ``grains`` the contact scene of ``bench
lammps``' ``granular`` (spheres of diameters U[0.85, 0.95] on a cubic grid of
spacing 0.9, Friction, gravity, a floor; dt 0.002): its first evaluation builds the
pair list and the contact history, and its steps compact the grains (contacts made
and lost, lists rebuilt); ``rock`` the FCC lattice with ElasticBond + Friction (every
touching pair, bonded ones included, is in the contact list: the Lattice Solid Model's
rock) and ``rock_rot`` with RotationalBond + RotationalFriction under RotationalVerlet
(ESyS-Particle's rotating rock), both at thermal speeds 0.002, dt 0.05.
"""
import json
import os
import subprocess
import sys
import time

SIZES = {   # nominal N -> builder arguments
    "tri": {1e3: (32, 32), 1e4: (100, 100), 1e5: (316, 316), 1e6: (1000, 1000),
            1e7: (3163, 3163)},
    "fcc": {1e3: (6, 6, 7), 1e4: (14, 14, 14), 1e5: (29, 29, 29),
            1e6: (63, 63, 63), 1e7: (136, 136, 136)},
    "pack": {1e3: (12.0,), 1e4: (26.0,), 1e5: (55.0,), 1e6: (118.0,)},
    "grains": {1e3: (10,), 1e4: (22,), 1e5: (46,), 1e6: (100,), 1e7: (215,)},
}
#: the bonded rocks: the FCC lattice's sizes to 1e6 (at 1e7 a rock needs 13-28 GB)
ROCKS = ("rock", "rock_rot")
for _rock in ROCKS:
    SIZES[_rock] = {k: v for k, v in SIZES["fcc"].items() if k <= 1e6}
LABELS = {"tri": "2D triangular, bonded", "fcc": "3D FCC, bonded",
          "pack": "3D random packing (build)",
          "grains": "3D grains, Friction (contacts)",
          "rock": "3D rock: FCC, ElasticBond + Friction",
          "rock_rot": "3D rock, rotating: RotationalBond + RotationalFriction"}
#: the 3D scenes (``--max-3d``)
SCENES_3D = ("fcc", "pack", "grains", "rock", "rock_rot")


def _effects(scene):
    """The bonded scenes' effects: ElasticBond (k = 1, breaking at r_cut = 1.05) for
    the lattices; a rock adds frictional contacts between every touching pair (its
    bonded ones too: a pair becomes a contact where its bond breaks), the rotating
    rock ESyS-Particle's RotationalBond + RotationalFriction (unbreakable bonds)."""
    import ase_lsm as lsm
    E = lsm.effects
    if scene == "rock_rot":
        return [E.RotationalBond(kn=1.0, ks=0.4, kb=0.05, kt=0.05),
                E.RotationalFriction(k_n=1.0, k_s=0.3, mu_s=0.5, mu_d=0.5)]
    eff = [E.ElasticBond(k=1.0, r_cut=1.05)]
    if scene == "rock":
        eff.append(E.Friction(k_n=1.0, k_s=0.3, mu_s=0.5, mu_d=0.5))
    return eff


def _child(scene, nominal):
    """Runs in the subprocess: one size, one scene; prints a JSON line."""
    import resource
    import tracemalloc
    import numpy as np
    import ase_lsm as lsm
    from ase_lsm.state.neighbors import touching_pairs
    if os.environ.get("ASE_LSM_BENCH_PROPOSED_SEARCH") == "1":
        # what the calculator will do once it calls state.neighbors.touching_pairs
        import ase_lsm.calculator as calculator
        calculator.touching_pairs = touching_pairs
    # warm numba on a tiny scene so compilation is not timed
    w = lsm.lattice.fcc(2, 2, 2) if scene in ("fcc",) + ROCKS \
        else lsm.lattice.triangular(6, 6)
    if scene == "rock_rot":
        lsm.lattice.add_rotation(w)
    w.calc = lsm.LatticeSolid(_effects(scene))
    _dynamics(scene, w).run(2)
    from ase_lsm.state.neighbors import geometry_of
    touching_pairs(w.positions, w.arrays["radius"], *geometry_of(w), 0.01)
    if scene == "pack":
        lsm.lattice.random_packing((6.0, 6.0, 6.0), 0.4, 0.8, dim=3)
    from . import lammps as scenes
    if scene == "grains":
        w, dt, _ = scenes.build("granular", 3)
        lsm.md.LSMVerlet(w, timestep=dt).run(2)
    args = SIZES[scene][nominal]
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    tracemalloc.start()
    t0 = time.perf_counter()
    if scene == "tri":
        atoms = lsm.lattice.triangular(*args)
    elif scene in ("fcc",) + ROCKS:
        atoms = lsm.lattice.fcc(*args)
        if scene == "rock_rot":
            lsm.lattice.add_rotation(atoms)
    elif scene == "grains":
        atoms, dt, _ = scenes.build("granular", args[0])
    else:
        L = args[0]
        atoms = lsm.lattice.random_packing((L, L, L), 0.4, 0.8, dim=3, seed=0)
    t_build = time.perf_counter() - t0
    n = len(atoms)
    out = {"scene": scene, "nominal": nominal, "n": n, "build": t_build}
    if scene == "grains":
        t0 = time.perf_counter()
        atoms.get_forces()
        out["first_eval"] = time.perf_counter() - t0
        out["steps"], out["ns_per_particle_step"] = _steps(lsm.md.LSMVerlet(
            atoms, timestep=dt), n)
    elif scene != "pack":
        from ase_lsm.state.neighbors import geometry_of
        box, per = geometry_of(atoms)
        t0 = time.perf_counter()
        pairs = touching_pairs(atoms.positions, atoms.arrays["radius"], box, per, 0.01)
        out["bond_search"] = time.perf_counter() - t0
        out["pairs"] = len(pairs)
        del pairs
        atoms.calc = lsm.LatticeSolid(_effects(scene))
        p = np.random.default_rng(0).normal(0.0, 0.002, (n, 3))
        if scene == "tri":
            p[:, 2] = 0.0
        atoms.set_momenta(p)
        t0 = time.perf_counter()
        atoms.get_forces()
        out["first_eval"] = time.perf_counter() - t0
        out["steps"], out["ns_per_particle_step"] = _steps(_dynamics(scene, atoms),
                                                            n)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    out["traced_bytes_per_particle"] = peak / n
    out["rss_bytes_per_particle"] = (rss - rss0) / n
    print("RESULT " + json.dumps(out), flush=True)


def _dynamics(scene, atoms):
    """The scene's integrator at dt 0.05 (RotationalVerlet for the rotating rock)."""
    import ase_lsm as lsm
    cls = lsm.md.RotationalVerlet if scene == "rock_rot" else lsm.md.LSMVerlet
    return cls(atoms, timestep=0.05)


def _steps(dyn, n):
    """(steps, ns per particle-step): about 2e7 particle-steps (at least 5) after
    one untimed step."""
    steps = max(5, int(2e7 // n))
    dyn.run(1)
    t0 = time.perf_counter()
    dyn.run(steps)
    return steps, (time.perf_counter() - t0) / (n * steps) * 1e9


def measure(scene, nominal, timeout=1800):
    proc = subprocess.run([sys.executable, "-m", "ase_lsm.bench.scale", "--child",
                           scene, repr(nominal)], capture_output=True, text=True,
                          timeout=timeout)
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(f"{scene} N~{nominal:g} failed:\n{proc.stdout[-3000:]}\n"
                       f"{proc.stderr[-3000:]}")


def _fmt(v, f):
    return "-" if v is None else format(v, f)


def table(rows):
    out = ["| scene | N | build [s] | bond search [s] | first evaluation [s] "
           "| steps | ns / particle-step | peak traced B / particle "
           "| RSS growth B / particle |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {LABELS[r['scene']]} | {r['n']} | {r['build']:.3g} "
                   f"| {_fmt(r.get('bond_search'), '.3g')} "
                   f"| {_fmt(r.get('first_eval'), '.3g')} | {r.get('steps', '-')} "
                   f"| {_fmt(r.get('ns_per_particle_step'), '.1f')} "
                   f"| {r['traced_bytes_per_particle']:.0f} "
                   f"| {r['rss_bytes_per_particle']:.0f} |")
    return "\n".join(out)


def figure(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(10, 4.8))
    for k, (scene, fmt) in enumerate((("tri", "o-"), ("fcc", "s-"), ("pack", "^--"),
                                      ("grains", "d-"), ("rock", "v-"),
                                      ("rock_rot", "x-"))):
        kw = dict(color=f"C{k}", label=LABELS[scene])   # one colour per scene
        rs = [r for r in rows if r["scene"] == scene]
        if not rs:
            continue
        n = [r["n"] for r in rs]
        if scene != "pack":
            ax[0].loglog(n, [r["ns_per_particle_step"] for r in rs], fmt, **kw)
        ax[1].semilogx(n, [r["traced_bytes_per_particle"] for r in rs], fmt, **kw)
    ax[0].set_xlabel("particles N")
    ax[0].set_ylabel("ns per particle-step")
    ax[0].axhline(60, color="grey", lw=0.8, ls=":")
    ax[1].set_xlabel("particles N")
    ax[1].set_ylabel("peak traced bytes per particle")
    ax[1].axhline(1000, color="grey", lw=0.8, ls=":")
    ax[1].set_ylim(bottom=0)
    # one legend for both panels, below them (inside, it hid the curves)
    handles, labels = ax[1].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=8,
               frameon=False)
    fig.suptitle("ase_lsm scale curve (one core of a shared machine)", fontsize=10)
    fig.tight_layout(rect=(0, 0.14, 1, 1))
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    fig.savefig(path, dpi=120)


def run(args):
    if args.proposed_bond_search:
        os.environ["ASE_LSM_BENCH_PROPOSED_SEARCH"] = "1"
    rows = []
    for scene in args.scenes:
        for nominal in sorted(SIZES[scene]):
            if nominal > args.max or (scene in SCENES_3D
                                      and nominal > args.max_3d):
                continue
            r = measure(scene, nominal)
            rows.append(r)
            print(f"{scene:4s} N={r['n']:9d} build {r['build']:.3g} s  "
                  f"first eval {_fmt(r.get('first_eval'), '.3g')} s  "
                  f"{_fmt(r.get('ns_per_particle_step'), '.1f')} ns/particle-step  "
                  f"{r['traced_bytes_per_particle']:.0f} B/particle traced, "
                  f"{r['rss_bytes_per_particle']:.0f} RSS", flush=True)
    tab = table(rows)
    print()
    print(tab)
    if args.figure:
        figure(rows, args.figure)
        print(f"wrote {args.figure}")
    if args.out:
        from .report import machine_line, write_section
        out_dir = os.path.dirname(args.out)
        cmd = (f"python -m ase_lsm.bench scale --max {args.max:g} --max-3d "
               f"{args.max_3d:g}" + (" --proposed-bond-search"
                                     if args.proposed_bond_search else ""))
        text = ("## Scale: 1e3 to 1e7 particles\n\n" + machine_line(cmd) +
                " Each size in a fresh process; definitions of the columns in "
                "`ase_lsm/bench/scale.py`. The first evaluation is the calculator's "
                "as it stands (bond creation + table); 'bond search' is "
                "`state.neighbors.touching_pairs` alone on the same sample.\n\n" + tab +
                (f"\n\n![scale curve]({os.path.relpath(args.figure, out_dir)})"
                 if args.figure else ""))
        write_section(args.out, "scale", text)
        print(f"wrote section 'scale' of {args.out}")
    return 0


def add_parser(sub):
    p = sub.add_parser("scale", help="build / first evaluation / step / memory vs N")
    p.add_argument("--scenes", nargs="+",
                   default=["tri", "fcc", "pack", "grains", "rock", "rock_rot"],
                   choices=list(SIZES))
    p.add_argument("--max", type=float, default=1e7, help="largest nominal N")
    p.add_argument("--max-3d", type=float, default=1e7,
                   help="largest nominal N of the 3D scenes (FCC and the grains "
                   "have sizes up to 1e7: ~8-9 GB; the random packing and the "
                   "rocks up to 1e6)")
    p.add_argument("--proposed-bond-search", action="store_true",
                   help="make the calculator use state.neighbors.touching_pairs "
                   "(the change proposed for calculator.py) in the measured runs")
    p.add_argument("--out", default=None)
    p.add_argument("--figure", default=None)
    p.set_defaults(func=run)


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--child":
        _child(sys.argv[2], float(sys.argv[3]))
    else:
        import argparse
        ap = argparse.ArgumentParser()
        sub = ap.add_subparsers(dest="cmd", required=True)
        add_parser(sub)
        a = ap.parse_args(["scale"] + sys.argv[1:])
        sys.exit(a.func(a))
