"""What load balancing buys on scenes whose particles are not spread evenly.

``python -m ase_lsm.bench balance [--scenes half stream] [--ranks 2] [--rounds 3]
[--steps N] [--out docs/benchmarks.md]``

Each scene runs on ``--ranks`` MPI ranks with ``distribute(balance=...)`` set to
None (equal slabs), ``"count"`` and ``"time"``, the modes alternating within a round
(the machine is shared: compare the modes of one table):

* ``half``: the 2D bonded triangular lattice of 256 x 256 (ElasticBond, LSMVerlet,
  thermal speeds 0.002, dt 0.05) in a periodic cell twice its width, cut along x:
  with equal slabs one rank holds every particle;
* ``stream``: 9,000 polydisperse discs (radii 0.3-0.45, on a unit grid of 60 x 150,
  periodic y) streaming right at speeds 0.4-0.8 (Friction, a body force along x,
  dt 0.05), cut along x: the particles move from one slab to the other during the
  run.

The table gives the median wall time of the rounds, its ratio to equal slabs', the
particles per rank at the end and the rebalances.
"""
import json

import numpy as np

from .lammps import run_mpi_code, timed_run

SCENES = {"half": "2D bonded triangular 256 x 256 in a periodic cell twice as wide",
          "stream": "2D discs streaming across the box (Friction)"}
STEPS = {"half": 500, "stream": 1000}
MODES = ("none", "count", "time")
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
    wall = timed_run(lsm.md.LSMVerlet(atoms, timestep=0.05), steps, comm, WARMUP)
    per = comm.gather(len(atoms), root=0)
    if comm.Get_rank() == 0:
        print("BALANCERESULT " + json.dumps({"wall": wall, "per_rank": per,
                                             "rebalances": atoms.calc.nrebalances}),
              flush=True)


def run_job(scene, steps, mode, ranks, timeout=1800):
    code = ("from ase_lsm.bench.balance import _worker; "
            f"_worker({scene!r}, {int(steps)}, {mode!r})")
    return run_mpi_code(code, ranks, "BALANCERESULT",
                        f"the balance bench on {scene} ({mode})", timeout)


def table(rows):
    out = ["| scene | N | steps | balance | wall [s] (median) | rounds [s] | "
           "/ equal slabs | particles per rank (end) | rebalances |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {SCENES[r['scene']]} | {r['n']} | {r['steps']} | {r['mode']} | "
                   f"{r['wall']:.3f} | {', '.join(f'{w:.2f}' for w in r['walls'])} | "
                   f"{r['rel']:.2f} | {' + '.join(map(str, r['per_rank']))} | "
                   f"{r['rebalances']} |")
    return "\n".join(out)


def run(args):
    rows = []
    for scene in args.scenes:
        steps = args.steps or STEPS[scene]
        got = {m: [] for m in MODES}
        for k in range(args.rounds):
            for mode in (MODES if k % 2 == 0 else MODES[::-1]):
                r = run_job(scene, steps, mode, args.ranks)
                got[mode].append(r)
                print(f"{scene:6s} round {k + 1}/{args.rounds} {mode:5s} "
                      f"{r['wall']:.3f} s, per rank {r['per_rank']}, "
                      f"{r['rebalances']} rebalances", flush=True)
        med = {m: float(np.median([r["wall"] for r in got[m]])) for m in MODES}
        for m in MODES:
            last = got[m][-1]
            rows.append(dict(scene=scene, n=sum(last["per_rank"]), steps=steps, mode=m,
                             wall=med[m], walls=[r["wall"] for r in got[m]],
                             rel=med[m] / med["none"], per_rank=last["per_rank"],
                             rebalances=last["rebalances"]))
    tab = table(rows)
    print()
    print(tab)
    if args.out:
        from .report import machine_line, write_section
        cmd = (f"python -m ase_lsm.bench balance --ranks {args.ranks} --rounds "
               f"{args.rounds}" + (f" --steps {args.steps}" if args.steps else ""))
        text = ("## Load balancing\n\n" + machine_line(cmd)
                + f" {args.ranks} MPI ranks; `distribute(balance=...)` None (equal "
                "slabs), 'count', 'time', alternating within each round "
                "(`ase_lsm/bench/balance.py`). Trajectories are the same in every "
                "mode (tests/parallel/balance_mpi.py).\n\n" + tab)
        write_section(args.out, f"balance-{args.ranks}ranks", text)
        print(f"wrote section 'balance-{args.ranks}ranks' of {args.out}")
    return 0


def add_parser(sub):
    p = sub.add_parser("balance", help="load balancing on uneven scenes (MPI)")
    p.add_argument("--scenes", nargs="+", default=list(SCENES), choices=list(SCENES))
    p.add_argument("--ranks", type=int, default=2)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--steps", type=int, default=None,
                   help="steps per job (default: " + ", ".join(
                       f"{k} {v}" for k, v in STEPS.items()) + ")")
    p.add_argument("--out", default=None,
                   help="write the table into this markdown file's "
                   "'balance-<N>ranks' section")
    p.set_defaults(func=run)
