"""Weak-scaling benchmark of the parallel backend (the paper's 256 x 256 per processor).

    python -m ase_lsm.parallel.bench [--per-rank 256 256] [--ranks 1 2] [--steps 40]
    python -m ase_lsm.parallel.bench --moving --repeat 3      # moving particles

For every rank count n the driver starts ``mpiexec -n n python -m
ase_lsm.parallel.bench --worker ...`` (the venv's MPICH), which builds a triangular
lattice of (n * nx) x ny particles (bonds only, k = 1, as the paper's wave benchmark),
cut into n slabs along x, gives it a seeded velocity field and times ``steps``
LSMVerlet steps after a warm-up. Two scenes:

* default: a small velocity field (sigma 1e-3, dt 0.05, unbreakable bonds), a
  wave-like state in which no rebuild is triggered;
* ``--moving`` (issue 12): velocities of sigma 0.03 at dt 0.1, ``ElasticBond(k=1,
  r_cut=1.5)`` (nothing breaks): particles pass half the skin every few steps, so
  every few steps all ranks migrate particles (with their bond rows) and rebuild
  their ghosts.

Reported per n: seconds per step (slowest rank, between two barriers), E = T_1 / T_n
with T_1 the *serial* LatticeSolid (no distribute) on one rank's problem, the
point-to-point bytes each rank sends per step, ghosts per rank, rebuilds, and the
cost of one rebuild split into migration (particles + effect state rows; counted on
every rank, including ranks that had nothing to move) and decoration (halo, ghost
exchange, ``rows_changed``), slowest rank. ``--repeat R`` runs the serial, 1-rank and
n-rank jobs R times, interleaved (serial, 1, 2, serial, 1, 2, ...), and prints the
ranges and the ratios per round: on a shared machine compare within a round.

``--json FILE`` writes the rows for docs. The lead's ``python -m ase_lsm.bench
weak-scaling`` can call :func:`main`.
"""
import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np


def _scene(args, size, lsm):
    """The benchmark scene on ``size`` slabs: (Atoms, effects, dt)."""
    nx, ny = args.per_rank
    atoms = lsm.lattice.triangular(nx * size, ny, pbc=args.pbc)
    rng = np.random.default_rng(1)
    sigma, dt, r_cut = (0.03, 0.1, 1.5) if args.moving else (1e-3, 0.05, None)
    v = rng.normal(0.0, sigma, (len(atoms), 3))
    v[:, 2] = 0.0
    v[:, 0] += args.drift      # a uniform drift: particles cross the rank boundaries
    return atoms, v, [lsm.effects.ElasticBond(k=1.0, r_cut=r_cut)], dt


def _paired_worker(args):
    """Serial and parallel in one job, in alternating blocks of steps.

    Every rank runs the serial LatticeSolid on one rank's problem (all ranks at once,
    so the machine is as loaded as during the parallel blocks) and its share of the
    n-rank parallel run, ``--block`` steps at a time, ``--blocks`` times each,
    alternating; the ratio is taken block by block (the same minute of a shared
    machine)."""
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    import ase_lsm as lsm
    from mpi4py import MPI
    from ase_lsm.parallel import distribute
    comm = MPI.COMM_WORLD
    size, rank = comm.Get_size(), comm.Get_rank()
    runs = {}
    for mode in ("serial", "parallel"):
        atoms, v, effects, dt = _scene(args, 1 if mode == "serial" else size, lsm)
        if mode == "parallel":
            atoms = distribute(atoms, grid=(size, 1, 1))
        atoms.set_momenta(v[atoms.arrays["lsm_id"]])
        atoms.calc = lsm.LatticeSolid(effects)
        if mode == "parallel" and args.general:
            atoms.calc.solo_shortcut = False
        if mode == "parallel" and args.split_wait:
            atoms.calc.time_barrier = True
        if mode == "parallel":
            atoms.calc.get_forces(atoms)    # (prepared: its exchanger exists)
        dyn = lsm.md.LSMVerlet(atoms, timestep=dt)
        dyn.run(args.warmup)
        runs[mode] = (atoms, dyn)
    calc = runs["parallel"][0].calc
    ex = calc.exchanger
    def counters():
        return tuple(getattr(calc, k, 0) for k in (
            "nrebuilds", "nmigrations", "t_migrate", "t_decorate", "t_comm",
            "t_rebuild_wait")) + (
            ex.bytes_sent if ex else 0, ex.messages_sent if ex else 0)
    c0 = counters()
    times = {"serial": [], "parallel": []}
    for _ in range(args.blocks):
        for mode in ("serial", "parallel"):
            dyn = runs[mode][1]
            comm.Barrier()
            t0 = time.perf_counter()
            dyn.run(args.block)
            t = (time.perf_counter() - t0) / args.block
            times[mode].append(comm.allreduce(t, op=MPI.MAX))
    nsteps = args.blocks * args.block
    c1 = counters()
    d = [b - a for a, b in zip(c0, c1)]
    nreb = max(d[0], 1)
    mine = {"rebuilds": d[0], "migrations": d[1],
            "migrate_ms_per_rebuild": 1e3 * d[2] / nreb,
            "decorate_ms_per_rebuild": 1e3 * d[3] / nreb,
            "comm_ms_per_step": 1e3 * d[4] / nsteps,
            "wait_ms_per_rebuild": 1e3 * d[5] / nreb,
            "bytes_per_step": d[6] / nsteps, "messages_per_step": d[7] / nsteps,
            "n_ghost": calc.n_ghost, "n_local": len(runs["parallel"][0])}
    n_global = runs["parallel"][0].get_global_number_of_atoms()    # (collective)
    allr = comm.gather(mine, root=0)
    if rank == 0:
        row = {"ranks": size, "serial": times["serial"], "parallel": times["parallel"],
               "n_global": int(n_global)}
        for k in mine:
            row[k] = max(r[k] for r in allr)
        print("PAIRED " + json.dumps(row), flush=True)


def _worker(args):
    if args.mode == "paired":
        return _paired_worker(args)
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    import ase_lsm as lsm
    nx, ny = args.per_rank
    if args.mode == "serial":
        size, rank = 1, 0
        comm = None
    else:
        from mpi4py import MPI
        comm = MPI.COMM_WORLD
        size, rank = comm.Get_size(), comm.Get_rank()
    atoms = lsm.lattice.triangular(nx * size, ny, pbc=args.pbc)
    n_global = len(atoms)
    rng = np.random.default_rng(1)
    sigma, dt, r_cut = (0.03, 0.1, 1.5) if args.moving else (1e-3, 0.05, None)
    v = rng.normal(0.0, sigma, (n_global, 3))
    v[:, 2] = 0.0
    v[:, 0] += args.drift
    if args.mode != "serial":
        from ase_lsm.parallel import distribute
        atoms = distribute(atoms, grid=(size, 1, 1))
    atoms.set_momenta(v[atoms.arrays["lsm_id"]])
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0, r_cut=r_cut)])
    if args.general and args.mode != "serial":
        atoms.calc.solo_shortcut = False     # one rank: the rebuild path all the same
    dyn = lsm.md.LSMVerlet(atoms, timestep=dt)
    dyn.run(args.warmup)
    calc = atoms.calc
    ex = getattr(calc, "exchanger", None)
    b0 = ex.bytes_sent if ex else 0
    m0 = ex.messages_sent if ex else 0
    r0 = getattr(calc, "nrebuilds", 0)
    c0 = getattr(calc, "t_comm", 0.0)
    tm0 = getattr(calc, "t_migrate", 0.0)
    td0 = getattr(calc, "t_decorate", 0.0)
    nm0 = getattr(calc, "nmigrations", 0)
    if comm is not None:
        comm.Barrier()
    t0 = time.perf_counter()
    dyn.run(args.steps)
    if comm is not None:
        comm.Barrier()
    dt = (time.perf_counter() - t0) / args.steps
    row = {"mode": args.mode, "ranks": size, "rank": rank, "n_global": n_global,
           "n_local": len(atoms), "s_per_step": dt,
           "bytes_per_step": ((ex.bytes_sent - b0) / args.steps) if ex else 0.0,
           "messages_per_step": ((ex.messages_sent - m0) / args.steps) if ex else 0.0,
           "comm_s_per_step": (getattr(calc, "t_comm", 0.0) - c0) / args.steps,
           "n_ghost": getattr(calc, "n_ghost", 0),
           "rebuilds": getattr(calc, "nrebuilds", 0) - r0,
           "migrations": getattr(calc, "nmigrations", 0) - nm0,
           "t_migrate": getattr(calc, "t_migrate", 0.0) - tm0,
           "t_decorate": getattr(calc, "t_decorate", 0.0) - td0,
           "neighbours": len(atoms.domain.neighbours) if hasattr(atoms, "domain") else 0}
    rows = [row] if comm is None else comm.gather(row, root=0)
    if rank == 0:
        print("BENCH " + json.dumps(rows), flush=True)


def face_counts(nx=256, ny=256, halo=None):
    """Ghost rows a rank exports per x face, y face and corner (2D, 256 x 256 per rank).

    Pure geometry on a 3 x 3 periodic block of subdomains (no MPI): the centre rank's
    export lists, with the halo the calculator uses for an unbreakable bond-only
    lattice (longest bond + skin, plus skin: 1 + 0.15 + 0.15 for spacing 1).
    """
    from ..lattice import triangular
    from .decomposition import decomposition_for
    atoms = triangular(3 * nx, 3 * ny, pbc=True)
    if halo is None:
        skin = 0.3 * 0.5
        halo = 1.0 + 2 * skin
    dom = decomposition_for(atoms, 9, 4, grid=(3, 3, 1))
    x = atoms.positions
    own = dom.owner(x)
    xw = dom.wrap(x[own == 4])
    out = {}
    for q in dom.neighbours:
        dc = dom.coords_of(q) - dom.coords
        kind = "corner" if (dc[0] != 0 and dc[1] != 0) else ("x" if dc[0] else "y")
        out.setdefault(kind, []).append(int((dom.distance2_to(q, xw) < halo ** 2).sum()))
    return {k: max(v) for k, v in out.items()}, halo


def model(t1, tcalc, grids=((4, 2), (9, 3), (8, 8), (12, 9)), nx=256, ny=256,
          nets=(("InfiniBand (EDR/HDR)", 2e-6, 10e9),
                ("switched 10 GbE", 20e-6, 1.1e9)), reductions=3,
          t_rebuild=0.0, rebuild_every=None, rebuild_row_bytes=56):
    """The paper's eqs. 16-18 with this code's measured per-step volume.

    t_r = t_calc + max(C_total / B_global, n_max (alpha + C_pair / B_proc)) [+ the
    Allreduce latency 2 ceil(log2 P) alpha per reduction, which the paper's model
    omits]; switched network: B_global = P B_proc. C_pair: bytes one rank sends over
    one boundary per step (24 B per ghost row + 8 B count-free refresh).

    Moving particles add the rebuild, amortised over ``rebuild_every`` steps:
    ``t_rebuild`` (the measured compute of one migration + decoration on a rank,
    its messages excluded) plus its messages: one Allreduce, a count round and the
    ghost rows (``rebuild_row_bytes`` per row: id, mass, position, radius, tag) to
    each of the n_max neighbours (a rows round for migrants is charged too).
    """
    counts, halo = face_counts(nx, ny)
    rows = []
    for gx, gy in grids:
        P = gx * gy
        fx, fy = min(gx - 1, 2), min(gy - 1, 2)
        nmax = fx + fy + fx * fy
        c_rank = 24 * (fx * counts["x"] + fy * counts["y"] + fx * fy * counts["corner"])
        c_pair = 24 * max(counts["x"], counts["y"])
        boundaries = gx * (gy - 1) + (gx - 1) * gy           # eq. 17 (faces only)
        c_total = c_pair * boundaries
        # bonds with a ghost end are evaluated twice: ~3 per row across an x face,
        # 2 per particle across a y face, of 3 bonds per particle
        dup = (fx * 3 * ny + fy * 2 * nx) / (3.0 * nx * ny)
        tc = tcalc * (1.0 + dup)
        for name, alpha, bw in nets:
            t_p2p = max(c_total / (P * bw), nmax * (alpha + c_pair / bw))   # eq. 18
            t_red = reductions * 2 * int(np.ceil(np.log2(P))) * alpha
            t_reb = 0.0
            if rebuild_every:
                c_reb = rebuild_row_bytes * max(counts["x"], counts["y"])
                t_reb_msgs = (2 * int(np.ceil(np.log2(P))) * alpha
                              + nmax * (3 * alpha + c_reb / bw))
                t_reb = (t_rebuild + t_reb_msgs) / rebuild_every
            rows.append({"P": P, "grid": (gx, gy), "net": name, "n_max": nmax,
                         "bytes_rank": c_rank, "t_p2p": t_p2p, "t_red": t_red,
                         "t_rebuild_per_step": t_reb,
                         "dup": dup, "E_paper": t1 / (tc + t_p2p),
                         "E_with_reductions": t1 / (tc + t_p2p + t_red),
                         "E_moving": t1 / (tc + t_p2p + t_red + t_reb)})
    return rows, counts, halo


def print_model(args):
    rows, counts, halo = model(args.t1, args.tcalc,
                               t_rebuild=args.rebuild_ms * 1e-3,
                               rebuild_every=args.rebuild_every)
    print(f"ghost rows exported per step (halo {halo:.3g}): x face {counts['x']}, "
          f"y face {counts['y']}, corner {counts['corner']} (24 B each)")
    print(f"T_1 = {1e3 * args.t1:.3f} ms (serial), t_calc = {1e3 * args.tcalc:.3f} ms"
          + (f", rebuild {args.rebuild_ms:.3g} ms every {args.rebuild_every:g} steps"
             if args.rebuild_every else ""))
    print(f"{'P':>4s} {'grid':>8s} {'network':22s} {'n_max':>5s} {'kB/step/rank':>12s} "
          f"{'dup %':>5s} {'t_p2p us':>9s} {'t_red us':>9s} {'t_reb us':>9s} "
          f"{'E eq.16-18':>10s} {'E +reductions':>13s} {'E +rebuilds':>11s}")
    for r in rows:
        print(f"{r['P']:4d} {str(r['grid']):>8s} {r['net']:22s} {r['n_max']:5d} "
              f"{r['bytes_rank'] / 1e3:12.1f} {100 * r['dup']:5.2f} "
              f"{1e6 * r['t_p2p']:9.1f} "
              f"{1e6 * r['t_red']:9.1f} {1e6 * r['t_rebuild_per_step']:9.1f} "
              f"{r['E_paper']:10.3f} "
              f"{r['E_with_reductions']:13.3f} {r['E_moving']:11.3f}")
    return rows


def mpi_env(env, ranks):
    """``env`` for a job of ``ranks`` MPI ranks, the same for both codes: one thread
    per rank, and MPICH's heavy yield only when the ranks outnumber the cores.

    Heavy yield (``MPIR_CVAR_ENABLE_HEAVY_YIELD=1``) sleeps in every wait: measured
    here, one small ``Allreduce`` on 2 ranks takes 3.3 us without it and 325 us with
    it. It pays only when ranks share a core (busy-waiting ranks would starve
    each other), so it is set then and cleared otherwise."""
    env = dict(env, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1")
    env["MPIR_CVAR_ENABLE_HEAVY_YIELD"] = "1" if ranks > (os.cpu_count() or 1) else "0"
    return env


def _launch(mode, n, args):
    exe = sys.executable
    bindir = os.path.dirname(exe)
    cmd = [exe, "-m", "ase_lsm.parallel.bench", "--worker", "--mode", mode,
           "--per-rank", str(args.per_rank[0]), str(args.per_rank[1]),
           "--steps", str(args.steps), "--warmup", str(args.warmup),
           "--block", str(args.block), "--blocks", str(args.blocks)]
    if args.pbc:
        cmd.append("--pbc")
    if args.moving:
        cmd.append("--moving")
    if args.general:
        cmd.append("--general")
    if args.drift:
        cmd += ["--drift", str(args.drift)]
    if args.split_wait:
        cmd.append("--split-wait")
    if mode != "serial":
        cmd = ["timeout", str(args.timeout), os.path.join(bindir, "mpiexec"), "-n",
               str(n)] + cmd
    env = mpi_env(os.environ, 1 if mode == "serial" else n)
    env["PATH"] = bindir + os.pathsep + env.get("PATH", "")
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    key = "PAIRED " if mode == "paired" else "BENCH "
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith(key)]
    if p.returncode or not lines:
        raise RuntimeError(f"benchmark run failed ({' '.join(cmd)}):\n"
                           f"{p.stdout[-2000:]}\n{p.stderr[-3000:]}")
    return json.loads(lines[0][len(key):])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-rank", type=int, nargs=2, default=(256, 256),
                    metavar=("NX", "NY"), help="lattice particles per rank")
    ap.add_argument("--ranks", type=int, nargs="+", default=(1, 2))
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--pbc", action="store_true", help="periodic x and y")
    ap.add_argument("--moving", action="store_true",
                    help="moving particles: v sigma 0.03 at dt 0.1, r_cut 1.5 "
                    "(rebuilds every few steps)")
    ap.add_argument("--drift", type=float, default=0.0,
                    help="add this x velocity to every particle (a moving block: "
                    "particles migrate at every rebuild)")
    ap.add_argument("--general", action="store_true",
                    help="one rank: take the rebuild path (migration + decoration at "
                    "every half-skin) as with neighbours, to time it")
    ap.add_argument("--split-wait", action="store_true",
                    help="--paired: a barrier before each rebuild, so that the "
                    "migrate / decorate figures exclude the ranks' arrival skew "
                    "(timed apart as 'wait')")
    ap.add_argument("--paired", action="store_true",
                    help="serial and parallel in one job, alternating blocks of steps "
                    "(robust ratios on a shared machine)")
    ap.add_argument("--block", type=int, default=20, help="--paired: steps per block")
    ap.add_argument("--blocks", type=int, default=6, help="--paired: blocks per mode")
    ap.add_argument("--repeat", type=int, default=1,
                    help="rounds of serial / 1 rank / n ranks, interleaved")
    ap.add_argument("--timeout", type=int, default=600)
    ap.add_argument("--json", default=None, help="write the rows to this file")
    ap.add_argument("--model", action="store_true",
                    help="print the eqs. 16-18 prediction for 8, 27, 64, 108 ranks "
                    "from --t1 and --tcalc (seconds per step) instead of running")
    ap.add_argument("--t1", type=float, default=None)
    ap.add_argument("--rebuild-ms", type=float, default=0.0,
                    help="--model: compute of one rebuild on a rank [ms]")
    ap.add_argument("--rebuild-every", type=float, default=None,
                    help="--model: steps between rebuilds (moving particles)")
    ap.add_argument("--tcalc", type=float, default=None)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--mode", default="parallel", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        return _worker(args)
    if args.model:
        if args.t1 is None:
            raise SystemExit("--model needs --t1 (and optionally --tcalc) in s/step")
        if args.tcalc is None:
            args.tcalc = args.t1
        return print_model(args)
    if args.paired:
        return run_paired(args)
    return run_table(args)


def run_paired(args):
    nx, ny = args.per_rank
    scene = ("MOVING particles (v sigma 0.03, dt 0.1, ElasticBond k=1 r_cut=1.5)"
             if args.moving else "near-static (v sigma 1e-3, dt 0.05, unbreakable)")
    print(f"paired: serial LatticeSolid on {nx} x {ny} (on every rank at once) and the "
          f"parallel run on n x {nx} x {ny}, {scene}, in one job, alternating "
          f"{args.blocks} blocks of {args.block} LSMVerlet steps each "
          f"(after {args.warmup} warm-up); ratios per block (same minute); "
          f"load average at start {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    out = []
    print(f"{'ranks':>5s} {'serial ms/step':>22s} {'parallel ms/step':>22s} "
          f"{'ratio T_par/T_ser per block':>30s} {'E':>6s} {'rebuilds':>8s} "
          f"{'migr.':>5s} {'ms/rebuild migrate':>18s} {'decorate':>8s} "
          f"{'wait':>6s} {'comm ms':>7s} {'B/step':>7s} {'ghosts':>6s}")
    for n in args.ranks:
        r = _launch("paired", n, args)
        ratio = [p / q for p, q in zip(r["parallel"], r["serial"])]
        r["ratio"] = ratio
        med = float(np.median(ratio))
        r["E_median"] = 1.0 / med
        print(f"{n:5d} {_rng([1e3 * t for t in r['serial']]):>22s} "
              f"{_rng([1e3 * t for t in r['parallel']]):>22s} "
              f"{_rng(ratio, 3):>30s} {1.0 / med:6.3f} {r['rebuilds']:8d} "
              f"{r['migrations']:5d} {r['migrate_ms_per_rebuild']:18.2f} "
              f"{r['decorate_ms_per_rebuild']:8.2f} "
              f"{r.get('wait_ms_per_rebuild', 0.0):6.2f} {r['comm_ms_per_step']:7.2f} "
              f"{r['bytes_per_step']:7.0f} {r['n_ghost']:6d}")
        out.append(r)
    print(f"load average at end {os.getloadavg()[0]:.2f}; E = 1 / median ratio "
          "(weak-scaling efficiency against the serial code run concurrently); "
          "ms/rebuild: slowest rank, waiting at the rebuild's messages included")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return out


def _parallel_row(n, rows):
    slow = max(r["s_per_step"] for r in rows)
    nreb = max(r["rebuilds"] for r in rows)
    return {"label": f"parallel, {n} rank{'s' if n > 1 else ''}",
            "ranks": n, "n_global": rows[0]["n_global"],
            "n_local": max(r["n_local"] for r in rows),
            "s_per_step": slow,
            "comm_s_per_step": max(r["comm_s_per_step"] for r in rows),
            "bytes_per_step": max(r["bytes_per_step"] for r in rows),
            "messages_per_step": max(r["messages_per_step"] for r in rows),
            "n_ghost": max(r["n_ghost"] for r in rows),
            "rebuilds": nreb,
            "migrations": max(r.get("migrations", 0) for r in rows),
            "migrate_s_per_rebuild": (max(r.get("t_migrate", 0.0) for r in rows)
                                      / nreb if nreb else 0.0),
            "decorate_s_per_rebuild": (max(r.get("t_decorate", 0.0) for r in rows)
                                       / nreb if nreb else 0.0),
            "neighbours": max(r["neighbours"] for r in rows)}


def run_table(args):
    nx, ny = args.per_rank
    scene = ("MOVING particles (v sigma 0.03, dt 0.1, ElasticBond k=1 r_cut=1.5)"
             if args.moving else "near-static (v sigma 1e-3, dt 0.05, unbreakable)")
    print(f"weak scaling: {nx} x {ny} triangular lattice per rank, bonds only, "
          f"{scene}, {'periodic' if args.pbc else 'open'} boundaries, {args.steps} "
          f"LSMVerlet steps after {args.warmup} warm-up, NUMBA_NUM_THREADS=1, "
          f"{args.repeat} round(s) interleaved")
    hdr = (f"{'run':22s} {'ranks':>5s} {'N total':>9s} {'N/rank':>8s} {'ms/step':>8s} "
           f"{'comm ms':>7s} {'E=T1/Tn':>7s} {'B/step/rank':>11s} {'msgs':>4s} "
           f"{'ghosts':>6s} {'rebuilds':>8s} {'migr.':>5s} {'ms/rebuild: migrate':>19s} "
           f"{'decorate':>8s}")
    table = []
    rounds = []
    for rd in range(args.repeat):
        load0 = os.getloadavg()[0]
        serial = _launch("serial", 1, args)[0]
        t1 = serial["s_per_step"]
        rows_rd = [dict(serial, label="serial LatticeSolid", round=rd + 1)]
        for n in args.ranks:
            rows_rd.append(dict(_parallel_row(n, _launch("parallel", n, args)),
                                round=rd + 1))
        print(f"round {rd + 1} (1 min load average at start {load0:.2f} on "
              f"{os.cpu_count()} cores)")
        print(hdr)
        for r in rows_rd:
            r["E"] = t1 / r["s_per_step"]
            r["ratio_to_serial"] = r["s_per_step"] / t1
            print(f"{r['label']:22s} {r['ranks']:5d} {r['n_global']:9d} "
                  f"{r['n_local']:8d} {1e3 * r['s_per_step']:8.2f} "
                  f"{1e3 * r.get('comm_s_per_step', 0):7.2f} {r['E']:7.3f} "
                  f"{r['bytes_per_step']:11.0f} {r['messages_per_step']:4.1f} "
                  f"{r['n_ghost']:6d} {r['rebuilds']:8d} {r.get('migrations', 0):5d} "
                  f"{1e3 * r.get('migrate_s_per_rebuild', 0):19.2f} "
                  f"{1e3 * r.get('decorate_s_per_rebuild', 0):8.2f}")
        rounds.append(rows_rd)
        table.extend(rows_rd)
    print("summary over rounds (min - max; ratios taken within each round):")
    print(f"  serial ms/step: {_rng([r[0]['s_per_step'] * 1e3 for r in rounds])}")
    for k, n in enumerate(args.ranks):
        ts = [r[1 + k]["s_per_step"] * 1e3 for r in rounds]
        es = [r[1 + k]["E"] for r in rounds]
        mg = [r[1 + k]["migrate_s_per_rebuild"] * 1e3 for r in rounds]
        dc = [r[1 + k]["decorate_s_per_rebuild"] * 1e3 for r in rounds]
        what = ("T_par(1 rank) / T_serial" if n == 1
                else f"E = T_serial / T_par({n} ranks)")
        vals = [1.0 / e for e in es] if n == 1 else es
        print(f"  {n} rank(s): ms/step {_rng(ts)}; {what} {_rng(vals, 3)}; "
              f"ms per rebuild: migrate {_rng(mg)}, decorate {_rng(dc)}")
    print("collectives per step besides: 3 Allreduce (1, 3 and 10 float64); 'comm ms' "
          "= time in per-step messages and reductions incl. waiting (slowest rank); "
          "'migr.' = rebuilds at which this rank moved particles or rows")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(table, fh, indent=1)
    return table


def _rng(vals, nd=2):
    vals = list(vals)
    if not vals:
        return "-"
    lo, hi = min(vals), max(vals)
    med = float(np.median(vals))
    return (f"{lo:.{nd}f}" if len(vals) == 1
            else f"{lo:.{nd}f} - {hi:.{nd}f} (median {med:.{nd}f})")


if __name__ == "__main__":
    main()
