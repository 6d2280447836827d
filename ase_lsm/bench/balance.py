"""What load balancing buys on scenes whose particles are not spread evenly.

``python -m ase_lsm.bench balance [--scenes half stream] [--ranks 2] [--rounds 3]
[--steps N] [--out docs/benchmarks.md]``

Each scene runs on ``--ranks`` MPI ranks with ``distribute(balance=...)`` set to
None (equal slabs), ``"count"``, ``"work"`` and ``"time"``, the modes alternating
within a round (the machine is shared: compare the modes of one table):

* ``half``: the 2D bonded triangular lattice of 256 x 256 (ElasticBond, LSMVerlet,
  thermal speeds 0.002, dt 0.05) in a periodic cell twice its width, cut along x:
  with equal slabs one rank holds every particle;
* ``stream``: 9,000 polydisperse discs (radii 0.3-0.45, on a unit grid of 60 x 150,
  periodic y) streaming right at speeds 0.4-0.8 (Friction, a body force along x,
  dt 0.05), cut along x: the particles move from one slab to the other during the
  run;
* ``gouge``: 20,000 discs on a unit square grid of 200 x 100 (periodic y, Friction,
  thermal speeds 0.01, dt 0.05), cut along x: the left half (radius 0.52) touch
  their four neighbours, the right half (radius 0.45) touch none. Equal counts are
  unequal work: the left half's contacts cost more than its particles.

The table gives the median wall time of the rounds, its ratio to equal slabs', the
particles per rank at the end and the rebalances.

``python -m ase_lsm.bench balance --costs [--cost-scenes ...]`` measures instead,
on one process, what ``balance="work"`` weighs a particle by: per particle-step,
the step's cost outside the pair and bond loops (a particle's own); per pair-list
entry, the pair list's upkeep (rebuilds) and the contact loop's distance test; per
touching contact, the loop's second pass; per intact bond, the bond loop. The
contact loop is split by timing it twice: on the scene, and on the same particles
with radii 2% smaller (most contacts open; the skin grows by 4% of R_max, so the
pair list keeps every entry it had), each with its own entries and contacts
counted, and solving ``t = a entries + b contacts`` for the two. The figures it
printed are the constants of ``ParallelLatticeSolid.particle_ns`` / ``pair_ns``
and the runtimes' ``touch_ns`` / ``bond_ns``.

``--one-core`` runs every job with all its ranks on one core (``taskset``,
MPICH's heavy yield) and adds the ranks' CPU seconds of the timed steps, max /
min: the imbalance, measured on one core for all ranks, without the host's
core-to-core noise (the wall times are then the ranks' sum).
"""
import cProfile
import json
import pstats
import time

import numpy as np

from .lammps import run_mpi_code

SCENES = {"half": "2D bonded triangular 256 x 256 in a periodic cell twice as wide",
          "stream": "2D discs streaming across the box (Friction)",
          "gouge": "2D discs, one half touching, one half not (Friction)"}
STEPS = {"half": 500, "stream": 1000, "gouge": 300}
MODES = ("none", "count", "work", "time")
WARMUP = 20


def build(scene):
    """(atoms, effects, grid) of a scene (every rank builds the same)."""
    import ase_lsm as lsm
    rng = np.random.default_rng(0)
    if scene == "half":
        a = lsm.lattice.triangular(256, 256)
        a.set_cell([2.0 * (a.positions[:, 0].max() + 1.0),
                    a.positions[:, 1].max() + 1.0, 1.0])
        a.pbc = (True, False, False)
        p = rng.normal(0.0, 0.002, (len(a), 3))
        p[:, 2] = 0.0
        a.set_momenta(p)
        return a, [lsm.effects.ElasticBond(k=1.0, r_cut=1.05)], (2, 1, 1)
    if scene == "gouge":
        return gouge(rng)
    gx, gy = np.meshgrid(np.arange(60.0), np.arange(150.0), indexing="ij")
    x = np.zeros((gx.size, 3))
    x[:, 0] = gx.ravel() + rng.uniform(-0.05, 0.05, gx.size)
    x[:, 1] = gy.ravel() + rng.uniform(-0.05, 0.05, gx.size)
    n = len(x)
    a = lsm.lattice.make_particles(x, rng.uniform(0.3, 0.45, n), 1.0,
                                   cell=(300.0, 150.0, 1.0), pbc=(False, True, False),
                                   dim=2)
    p = rng.normal(0.0, 0.05, (n, 3))
    p[:, 0] += 0.4 + 0.4 * rng.random(n)
    p[:, 2] = 0.0
    a.set_momenta(p)
    return a, [lsm.effects.Friction(k_n=1.0, k_s=0.4, mu_s=0.5, mu_d=0.4),
               lsm.effects.Gravity(g=(0.002, 0.0, 0.0))], (2, 1, 1)


def gouge(rng, nx=200, ny=100):
    """The ``gouge`` scene: (atoms, effects, grid)."""
    import ase_lsm as lsm
    gx, gy = np.meshgrid(np.arange(nx, dtype=float), np.arange(ny, dtype=float),
                         indexing="ij")
    x = np.zeros((gx.size, 3))
    x[:, 0] = gx.ravel() + 0.5
    x[:, 1] = gy.ravel() + 0.5
    r = np.where(x[:, 0] < 0.5 * nx, 0.52, 0.45)
    a = lsm.lattice.make_particles(x, r, 1.0, cell=(float(nx), float(ny), 1.0),
                                   pbc=(False, True, False), dim=2)
    p = rng.normal(0.0, 0.01, (len(a), 3))
    p[:, 2] = 0.0
    a.set_momenta(p)
    return a, [lsm.effects.Friction(k_n=1.0, k_s=0.4, mu_s=0.5, mu_d=0.4)], (2, 1, 1)


def _worker(scene, steps, mode):
    """One rank of a job: distribute, warm up, time ``steps`` steps; rank 0 prints."""
    import ase_lsm as lsm
    from ase_lsm.parallel import distribute, world
    comm = world()
    atoms, effects, grid = build(scene)
    atoms = distribute(atoms, comm=comm, grid=grid,
                       balance=None if mode == "none" else mode)
    atoms.calc = lsm.LatticeSolid(effects)
    atoms.get_forces()
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.05)
    dyn.run(WARMUP)
    comm.Barrier()
    c0, t0 = time.process_time(), time.perf_counter()
    dyn.run(steps)
    cpu = time.process_time() - c0      # (the timed steps only)
    comm.Barrier()
    wall = time.perf_counter() - t0
    cpu = comm.gather(cpu, root=0)
    per = comm.gather(len(atoms), root=0)
    if comm.Get_rank() == 0:
        print("BALANCERESULT " + json.dumps({"wall": wall, "per_rank": per, "cpu": cpu,
                                             "rebalances": atoms.calc.nrebalances}),
              flush=True)


def run_job(scene, steps, mode, ranks, timeout=1800, one_core=False):
    code = ("from ase_lsm.bench.balance import _worker; "
            f"_worker({scene!r}, {int(steps)}, {mode!r})")
    return run_mpi_code(code, ranks, "BALANCERESULT",
                        f"the balance bench on {scene} ({mode})", timeout,
                        one_core=one_core)


COST_SCENES = ("granular", "rotating", "hertz", "poly2d", "poly2d_rot", "tri2d",
               "fcc3d", "bpm_rot")


def _profiled(fn):
    """(wall seconds, cProfile stats) of ``fn()``."""
    pr = cProfile.Profile()
    t0 = time.perf_counter()
    pr.enable()
    fn()
    pr.disable()
    return time.perf_counter() - t0, pstats.Stats(pr).stats


def _seconds(stats, path_end, name, cumulative=False):
    """Time in the functions ``name`` of the files ending in ``path_end``."""
    return sum(v[3 if cumulative else 2] for k, v in stats.items()
               if k[0].endswith(path_end) and k[2] == name)


def _contacts(calc):
    return sum(rt.table.n_active for rt in calc.runtimes
               if hasattr(getattr(rt, "table", None), "n_active"))


def measure_costs(scene, steps=100):
    """Nanoseconds per particle-step, per pair-list entry, per touching contact and
    per intact bond of ``bench lammps``' scene ``scene`` (one process)."""
    import ase_lsm as lsm
    from . import lammps as bl
    drivers = {"lsm": lsm.md.LSMVerlet, "rot": lsm.md.RotationalVerlet}
    atoms, dt, kind = bl.build(scene)
    calc = atoms.calc
    dyn = drivers[kind](atoms, timestep=dt)
    dyn.run(bl.WARMUP)
    wall, st = _profiled(lambda: dyn.run(steps))
    loop = _seconds(st, "law_loop.py", "loop")
    bonds = (_seconds(st, "bond_loop.py", "loop")
             + _seconds(st, "bond_loop.py", "rot_bond_loop"))
    upkeep = _seconds(st, "calculator.py", "_pair_list", cumulative=True)
    n = len(atoms)
    out = {"scene": scene, "n": n, "P": 0, "C": 0, "B": 0}
    per = 1e9 / steps
    out["particle_ns"] = (wall - loop - bonds - upkeep) * per / n
    nl = calc.nlist
    if nl is not None:
        out["P"] = P = int(nl.npairs)
        out["upkeep_ns"] = upkeep * per / P
    if calc.bonds is not None and len(calc.bonds):
        out["B"] = B = int(np.count_nonzero(calc.bonds.intact))
        out["bond_ns"] = bonds * per / B
    if loop and scene in bl.GRAINS:
        # the same particles with radii 2% smaller and a skin 4% of R_max wider:
        # the pair list keeps every entry (and gains a few), most contacts open
        out["C"] = C = _contacts(calc)
        a2 = atoms.copy()
        a2.arrays["radius"] = a2.arrays["radius"] * 0.98
        a2.set_momenta(atoms.get_momenta())
        r_max = float(atoms.arrays["radius"].max())
        a2.calc = c2 = lsm.LatticeSolid(list(calc.scene.effects),
                                        skin=bl.SKIN + 0.04 * r_max)
        d2 = drivers[kind](a2, timestep=dt)
        d2.run(2)
        _, st2 = _profiled(lambda: d2.run(10))
        P2, C2 = int(c2.nlist.npairs), _contacts(c2)
        t1, t2 = loop / steps, _seconds(st2, "law_loop.py", "loop") / 10
        out["C_smaller"] = C2
        # t = a P + b C at both: solve for a (per entry) and b (per contact), when
        # the two differ enough in contacts per entry to tell them apart
        if C > 0 and C2 / P2 < 0.5 * C / P:
            a, b = np.linalg.solve([[P, C], [P2, C2]], [t1, t2])
            if a > 0 and b > 0:
                out.update(loop_pair_ns=a * 1e9, touch_ns=b * 1e9)
    return out


def costs_table(rows):
    def f(r, k):
        return f"{r[k]:.1f}" if k in r else "-"
    out = ["| scene | N | pair-list entries | touching (at 0.98 R) | intact bonds | "
           "particle [ns] | entry: upkeep [ns] | entry: loop [ns] | touching "
           "contact [ns] | bond [ns] |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        c2 = f" ({r['C_smaller']})" if "C_smaller" in r else ""
        out.append(f"| {r['scene']} | {r['n']} | {r['P']} | {r['C']}{c2} | {r['B']} | "
                   f"{f(r, 'particle_ns')} | {f(r, 'upkeep_ns')} | "
                   f"{f(r, 'loop_pair_ns')} | {f(r, 'touch_ns')} | {f(r, 'bond_ns')} |")
    return "\n".join(out)


def run_costs(args):
    rows = []
    for scene in args.cost_scenes:
        rows.append(measure_costs(scene))
        print({k: round(v, 2) if isinstance(v, float) else v
               for k, v in rows[-1].items()}, flush=True)
    tab = costs_table(rows)
    print()
    print(tab)
    if args.out:
        from .report import machine_line, write_section
        text = ("## What a particle weighs under balance=\"work\"\n\n"
                + machine_line("python -m ase_lsm.bench balance --costs")
                + " One process; per particle-step: the step outside the pair and "
                "bond loops; per pair-list entry: the list's upkeep and the contact "
                "loop's distance test; per touching contact: the loop's second pass "
                "(the loop timed again with radii 2% smaller, where nothing touches); "
                "per intact bond: the bond loop (`ase_lsm/bench/balance.py`).\n\n"
                + tab)
        write_section(args.out, "balance-costs", text)
        print(f"wrote section 'balance-costs' of {args.out}")
    return 0


def table(rows):
    out = ["| scene | N | steps | balance | wall [s] (median) | rounds [s] | "
           "/ equal slabs | particles per rank (end) | rebalances | CPU max / min |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {SCENES[r['scene']]} | {r['n']} | {r['steps']} | {r['mode']} | "
                   f"{r['wall']:.3f} | {', '.join(f'{w:.2f}' for w in r['walls'])} | "
                   f"{r['rel']:.2f} | {' + '.join(map(str, r['per_rank']))} | "
                   f"{r['rebalances']} | "
                   + ("-" if r.get("imbalance") is None else f"{r['imbalance']:.2f}")
                   + " |")
    return "\n".join(out)


def run(args):
    if args.costs:
        return run_costs(args)
    rows = []
    for scene in args.scenes:
        steps = args.steps or STEPS[scene]
        got = {m: [] for m in MODES}
        for k in range(args.rounds):
            for mode in (MODES if k % 2 == 0 else MODES[::-1]):
                r = run_job(scene, steps, mode, args.ranks, one_core=args.one_core)
                got[mode].append(r)
                print(f"{scene:6s} round {k + 1}/{args.rounds} {mode:5s} "
                      f"{r['wall']:.3f} s, per rank {r['per_rank']}, CPU "
                      f"{[round(c, 3) for c in r['cpu']]} s, "
                      f"{r['rebalances']} rebalances", flush=True)
        med = {m: float(np.median([r["wall"] for r in got[m]])) for m in MODES}
        for m in MODES:
            last = got[m][-1]
            rows.append(dict(scene=scene, n=sum(last["per_rank"]), steps=steps, mode=m,
                             wall=med[m], walls=[r["wall"] for r in got[m]],
                             rel=med[m] / med["none"], per_rank=last["per_rank"],
                             rebalances=last["rebalances"],
                             imbalance=(float(np.median([max(r["cpu"]) / min(r["cpu"])
                                                         for r in got[m]]))
                                        if args.one_core else None)))
    tab = table(rows)
    print()
    print(tab)
    if args.out:
        from .report import machine_line, write_section
        one = " --one-core" if args.one_core else ""
        cmd = (f"python -m ase_lsm.bench balance --ranks {args.ranks} --rounds "
               f"{args.rounds}" + (f" --steps {args.steps}" if args.steps else "")
               + one)
        where = (" every rank on one core (`taskset`, heavy yield): the wall "
                 "times are the ranks' sum, the CPU times per rank are measured on "
                 "the same core, so their max / min is the imbalance, free of the "
                 "host's core-to-core noise;" if args.one_core else "")
        text = (f"## Load balancing{' (one core)' if args.one_core else ''}\n\n"
                + machine_line(cmd)
                + f" {args.ranks} MPI ranks;{where} `distribute(balance=...)` None "
                "(equal slabs), 'count', 'work', 'time', alternating within each "
                "round (`ase_lsm/bench/balance.py`); CPU max / min (with "
                "--one-core): the ranks' CPU seconds of the timed steps, median over "
                "the rounds (each rank's fixed cost per step included). Trajectories "
                "are the same in every mode (tests/parallel/balance_mpi.py).\n\n" + tab)
        key = f"balance-{args.ranks}ranks" + ("-one-core" if args.one_core else "")
        write_section(args.out, key, text)
        print(f"wrote section '{key}' of {args.out}")
    return 0


def add_parser(sub):
    p = sub.add_parser("balance", help="load balancing on uneven scenes (MPI)")
    p.add_argument("--scenes", nargs="+", default=list(SCENES), choices=list(SCENES))
    p.add_argument("--ranks", type=int, default=2)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--steps", type=int, default=None,
                   help="steps per job (default: " + ", ".join(
                       f"{k} {v}" for k, v in STEPS.items()) + ")")
    p.add_argument("--one-core", action="store_true",
                   help="every rank on one core (taskset): CPU time per rank "
                   "measured on the same core (the imbalance, without the host's "
                   "core-to-core noise)")
    p.add_argument("--costs", action="store_true",
                   help="measure what balance='work' weighs a particle by (one "
                   "process) instead")
    p.add_argument("--cost-scenes", nargs="+", default=list(COST_SCENES),
                   help="bench lammps' scenes for --costs (default: "
                   + " ".join(COST_SCENES) + ")")
    p.add_argument("--out", default=None,
                   help="write the table into this markdown file's "
                   "'balance-<N>ranks' section ('balance-costs' with --costs)")
    p.set_defaults(func=run)
