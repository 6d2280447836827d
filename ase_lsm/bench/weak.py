"""Weak scaling of ase_lsm and LAMMPS on the same machine, in the same minutes.

``python -m ase_lsm.bench weak [--scenes tri2d fcc3d] [--ranks 2] [--speed 0.03]
[--rounds 2] [--out docs/benchmarks.md]``

Each code runs the bonded scene of ``bench lammps`` serially (one core) on the
problem of one rank, and on ``--ranks`` MPI ranks on that problem repeated along x
(2D: 256 x 256 per rank; 3D: 29^3 FCC cells per rank), with thermal speeds
``--speed`` (0.03 at dt = 0.1, the issue's moving particles: they cross half the
neighbour skin and rebuild and migrate every ~50 steps). The efficiency is

    E = (particle-steps/s on n ranks) / (n x particle-steps/s serially)

per code and round; a round runs the jobs back to back (LAMMPS serial and
parallel, then ase_lsm's), so both codes' E are measured under the same load from the
machine's other jobs. LAMMPS' E is the reference: what the machine allows a
distributed code whose ranks share its cores and memory bandwidth.

The host's own ceiling, per code: ``E_host``, the same serial job run as
``--ranks`` independent copies at once (no MPI, no communication), each copy's
throughput over the lone runs' (the round's serial run and one more right after
the copies, averaged). Cores that share memory bandwidth, caches and a
power budget slow each other down; a distributed code cannot beat that, so
``E / E_host`` is what is left to its parallel layer (halos, migration,
reductions, imbalance).
"""
import json
import subprocess
import sys

from .lammps import SCENES, announce, run_ase_lsm, run_ase_lsm_mpi, run_lammps

#: cells of one rank's problem per scene (the serial problem)
PER_RANK = {"tri2d": (256, 256), "fcc3d": (29, 29, 29)}
STEPS = {"tri2d": 1000, "fcc3d": 400}


def problem(cells, ranks):
    """Cells of the problem of ``ranks`` ranks: one rank's ``cells`` repeated
    along x."""
    return (cells[0] * ranks,) + tuple(cells[1:])


def one_round(scene, ranks, steps, speed, with_lammps, cells=None, timeout=3600,
              balance="work"):
    """{code: (serial figures, parallel figures)} of one round (``cells``: one
    rank's problem, default :data:`PER_RANK`; ``timeout``: seconds per MPI job;
    ``balance``: load balancing in both codes, see ``bench lammps --balance``)."""
    out = {}
    cells = cells or PER_RANK[scene]
    small, big = problem(cells, 1), problem(cells, ranks)
    if with_lammps:
        out["LAMMPS"] = (run_lammps(scene, steps, size=small, speed=speed),
                         run_lammps(scene, steps, size=big, ranks=ranks, speed=speed,
                                    timeout=timeout, balance=balance))
    out["ase_lsm"] = (run_ase_lsm(scene, steps, size=small, speed=speed),
                      run_ase_lsm_mpi(scene, steps, ranks, size=big, speed=speed,
                                      timeout=timeout, balance=balance))
    return out


def efficiency(serial, parallel, ranks):
    return parallel["pss"] / (ranks * serial["pss"])


#: each code's serial run (``lammps.run_ase_lsm`` / ``run_lammps``)
SERIAL = {"ase_lsm": run_ase_lsm, "LAMMPS": run_lammps}


def concurrent_copies(code, scene, steps, cells, speed, copies, timeout=3600):
    """The figures of ``copies`` serial runs of ``code`` ("ase_lsm" or
    "LAMMPS") on the same problem, started together in separate processes (one
    thread each), as a list (one dict per copy)."""
    import os
    from ..parallel.bench import mpi_env
    fn = SERIAL[code].__name__
    prog = ("import json; from ase_lsm.bench.lammps import " + fn + "; print('COPY ' "
            f"+ json.dumps({fn}({scene!r}, {int(steps)}, size={tuple(cells)!r}, "
            f"speed={speed!r})))")
    env = mpi_env(os.environ, 1)
    procs = [subprocess.Popen([sys.executable, "-c", prog], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, env=env)
             for _ in range(copies)]
    out = []
    try:
        for p in procs:
            so, se = p.communicate(timeout=timeout)
            lines = [ln for ln in so.splitlines() if ln.startswith("COPY ")]
            if p.returncode != 0 or len(lines) != 1:
                raise RuntimeError(f"a concurrent copy of {code} on {scene} failed:"
                                   f"\n{so[-2000:]}{se[-3000:]}")
            out.append(json.loads(lines[0].split(" ", 1)[1]))
    finally:
        for p in procs:             # (a failed or timed-out copy: stop the others)
            if p.poll() is None:
                p.kill()
                p.wait()
    return out


def host_efficiency(lone, copies):
    """E_host: the copies' mean throughput over the mean of the ``lone`` serial
    runs' (before and after the copies: a slow minute on either side weighs
    half)."""
    base = sum(r["pss"] for r in lone) / len(lone)
    return sum(c["pss"] for c in copies) / (len(copies) * base)


def host_ceiling(code, serial, scene, steps, speed, copies):
    """E_host of ``code`` in a round: its copies, then one more lone run,
    measured against that run and the round's ``serial`` one."""
    cells = PER_RANK[scene]
    together = concurrent_copies(code, scene, steps, cells, speed, copies)
    after = SERIAL[code](scene, steps, size=cells, speed=speed)
    return host_efficiency([serial, after], together)


def table(rows, ranks):
    out = [f"| scene | round | code | N serial | serial particle-steps/s | N on {ranks} "
           f"ranks | particle-steps/s on {ranks} ranks | E | E / E(LAMMPS) | E_host "
           f"({ranks} serial copies at once) | E / E_host |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        host = r.get("E_host")
        out.append(f"| {SCENES[r['scene']]} | {r['round']} | {r['code']} | "
                   f"{r['serial']['n']} | {r['serial']['pss']:.3g} | "
                   f"{r['parallel']['n']} | {r['parallel']['pss']:.3g} | "
                   f"{r['E']:.2f} | {r['rel']} | "
                   + (f"{host:.2f} | {r['E'] / host:.2f} |" if host else "- | - |"))
    return "\n".join(out)


def run(args):
    version = announce()
    rows = []
    balance = getattr(args, "balance", "work")
    balance = None if balance == "none" else balance
    for scene in args.scenes:
        steps = args.steps or STEPS[scene]
        for k in range(1, args.rounds + 1):
            got = one_round(scene, args.ranks, steps, args.speed, bool(version),
                            balance=balance)
            e = {code: efficiency(s, p, args.ranks) for code, (s, p) in got.items()}
            for code, (s, p) in got.items():
                rel = (f"{e[code] / e['LAMMPS']:.2f}" if "LAMMPS" in e else "-")
                host = host_ceiling(code, s, scene, steps, args.speed, args.ranks) \
                    if getattr(args, "host", True) else None
                rows.append(dict(scene=scene, round=k, code=code, serial=s,
                                 parallel=p, E=e[code], rel=rel, E_host=host))
                per = p.get("per_rank")
                print(f"{scene:6s} round {k} {code:8s} serial N={s['n']} "
                      f"{s['pss']:.3g} /s; {args.ranks} ranks N={p['n']}"
                      + (f" ({'+'.join(map(str, per))})" if per else "")
                      + f" {p['pss']:.3g} /s; E = {e[code]:.2f}"
                      + (f"; E_host = {host:.2f}" if host else ""), flush=True)
    tab = table(rows, args.ranks)
    print()
    print(tab)
    if args.out:
        from .report import machine_line, write_section
        cmd = (f"python -m ase_lsm.bench weak --ranks {args.ranks} --speed "
               f"{args.speed:g} --rounds {args.rounds} --balance {balance or 'none'}"
               + (f" --steps {args.steps}" if args.steps else ""))
        text = ("## Weak scaling against LAMMPS\n\n" + machine_line(cmd)
                + " Each round runs LAMMPS serial, LAMMPS on the ranks, ase_lsm "
                "serial, ase_lsm on the ranks, back to back, then each code's serial "
                f"job as {args.ranks} independent copies at once and once more alone "
                "(E_host: the copies' throughput over the two lone runs', the host's "
                "ceiling for that code, no MPI); one rank's problem is "
                "the serial one (`ase_lsm/bench/weak.py`)."
                + "\n\n" + tab)
        write_section(args.out, f"weak-{args.ranks}ranks", text)
        print(f"wrote section 'weak-{args.ranks}ranks' of {args.out}")
    return 0


def add_parser(sub):
    p = sub.add_parser("weak", help="weak-scaling efficiency of ase_lsm and LAMMPS, "
                       "the same scenes and minutes")
    p.add_argument("--scenes", nargs="+", default=list(PER_RANK),
                   choices=list(PER_RANK))
    p.add_argument("--ranks", type=int, default=2)
    p.add_argument("--speed", type=float, default=0.03,
                   help="thermal speed of the particles (default 0.03: moving)")
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--steps", type=int, default=None,
                   help="steps per job (default: " + ", ".join(
                       f"{k} {v}" for k, v in STEPS.items()) + ")")
    p.add_argument("--balance", default="work",
                   choices=["work", "count", "time", "none"],
                   help="load balancing in both codes on the ranks (see bench lammps "
                   "--balance; default 'work')")
    p.add_argument("--no-host", dest="host", action="store_false",
                   help="skip the host ceiling (the serial jobs run as independent "
                   "copies at once)")
    p.add_argument("--out", default=None,
                   help="write the table into this markdown file's "
                   "'weak-<N>ranks' section")
    p.set_defaults(func=run)


if __name__ == "__main__":
    sys.exit(run(__import__("argparse").Namespace(
        scenes=list(PER_RANK), ranks=2, speed=0.03, rounds=2, steps=None, out=None)))
