"""Run under mpiexec -n 2 by test_balance_mpi.py.

Load balancing moves the slab bounds during a run; the forces and trajectories must
not notice. Each scene runs serially and on 2 ranks from the same start, and after the
run every particle's positions and momenta (orientations, angular velocities) and the
bonds' state must equal the serial run's bit for bit, by global id:

* ``stream``: 2D discs filling the left third of an open box and streaming right
  (Friction, gravity): the particle counts drift apart, ``balance="count"`` follows;
* ``stream_rot``: the same with RotationalFriction under RotationalVerlet;
* ``slow_rank``: a breaking FCC rock (ElasticBond + Friction) under
  ``balance="time"``, with rank 0 made slower by an observer that sleeps 2 ms per
  step: the cuts move particles from rank 0 to rank 1;
* ``restore``: ``slow_rank`` again, with a snapshot as the guard takes it (the
  arrays and ``state_dict()`` of every rank) after 40 steps; after 80 more steps
  (more rebalances) the snapshot is put back and the same 80 steps are run again:
  the cuts of the snapshot's step come back with it, and the two continuations are
  the same bit for bit;
* ``strip``: bonds longer than 6 R_max in a narrow strip: the balanced slabs stay
  wider than the ghost halo;
* a bond that broke before a ``BreakEventLog`` was made, on a rank its particles
  then leave, is not logged (as serially);
* ``gouge``: discs on a square grid, the left half touching their neighbours, the
  right half not (``bench balance``'s scene, 40 x 20), under ``"work"`` and
  ``"count"``: equal counts are unequal work, and ``"work"`` gives the touching
  side fewer particles.

On 3 ranks (``grid=(3, 1, 1)``) only the two streams run, 300 steps each.
"""
import json
import time

import numpy as np

import ase_lsm as lsm
from ase_lsm.parallel import distribute, gather_atoms, gather_bonds, world

comm = world()


def stream(rot):
    rng = np.random.default_rng(7)
    n = 900
    x = np.zeros((n, 3))
    x[:, 0] = rng.uniform(0.0, 20.0, n)
    x[:, 1] = rng.uniform(0.0, 30.0, n)
    atoms = lsm.lattice.make_particles(x, rng.uniform(0.3, 0.45, n), 1.0,
                                       cell=(60.0, 30.0, 1.0), pbc=(False, True, False),
                                       dim=2)
    p = rng.normal(0.0, 0.05, (n, 3))
    p[:, 0] += 0.4 + 0.4 * rng.random(n)
    p[:, 2] = 0.0
    atoms.set_momenta(p)
    if rot:
        lsm.lattice.add_rotation(atoms)
        atoms.arrays["lsm_omega"][:, 2] = rng.normal(0.0, 0.5, n)
        law = lsm.effects.RotationalFriction(k_n=1.0, k_s=0.4, mu_s=0.5, mu_d=0.4)
    else:
        law = lsm.effects.Friction(k_n=1.0, k_s=0.4, mu_s=0.5, mu_d=0.4)
    return atoms, [law, lsm.effects.Gravity(g=(0.002, 0.0, 0.0))]


def rock():
    atoms = lsm.lattice.fcc(10, 5, 5)
    rng = np.random.default_rng(3)
    x = atoms.positions
    # stretched along x (breaks in the middle) plus thermal noise
    v = 0.02 * (x - x.mean(axis=0)) * [1.0, 0.0, 0.0] + rng.normal(0.0, 0.01, x.shape)
    atoms.set_momenta(v)
    return atoms, [lsm.effects.ElasticBond(k=1.0, r_cut=1.02),
                   lsm.effects.Friction(k_n=1.0, k_s=0.4, mu_s=0.5, mu_d=0.4)]


def make(name):
    if name == "stream":
        return stream(False)
    if name == "stream_rot":
        return stream(True)
    return rock()


def slow_rank0():
    if comm.Get_rank() == 0:
        time.sleep(0.002)


def run(name, parallel, steps):
    atoms, effects = make(name)
    if parallel:
        atoms = distribute(atoms, balance="time" if name == "slow_rank" else "count")
    atoms.calc = lsm.LatticeSolid(effects)
    rot = "lsm_quat" in atoms.arrays
    dyn = (lsm.md.RotationalVerlet if rot else lsm.md.LSMVerlet)(atoms, timestep=0.05)
    if parallel and name == "slow_rank":
        dyn.attach(slow_rank0, interval=1)
    dyn.run(steps)
    return atoms, dyn


def names_of(a):
    return ["positions", "momenta"] + (["lsm_quat", "lsm_omega"]
                                       if "lsm_quat" in a.arrays else [])


def same_as(a, s):
    ids = a.arrays["lsm_id"]
    return all(np.array_equal(a.arrays[k], s.arrays[k][ids]) for k in names_of(s))


if comm.Get_size() == 3:
    # three slabs along x: every interior cut moves between its neighbours' old
    # positions, particles migrate one slab at a time
    got = {}
    for name in ("stream", "stream_rot"):
        atoms, effects = make(name)
        s, _ = run(name, False, 300)
        atoms = distribute(atoms, grid=(3, 1, 1), balance="count")
        atoms.calc = lsm.LatticeSolid(effects)
        rot = "lsm_quat" in atoms.arrays
        (lsm.md.RotationalVerlet if rot else lsm.md.LSMVerlet)(
            atoms, timestep=0.05).run(300)
        info = comm.allgather((same_as(atoms, s), len(atoms),
                               int(atoms.calc.nrebalances)))
        if comm.Get_rank() == 0:
            assert all(x[0] for x in info), f"{name} on 3 ranks: differs from serial"
            assert sum(x[1] for x in info) == len(s), f"{name}: particles lost"
            got[name] = {"counts": [x[1] for x in info], "rebalances": info[0][2]}
    if comm.Get_rank() == 0:
        print("RESULT balance3 " + json.dumps(got), flush=True)
    raise SystemExit(0)

out = {}
for name, steps in (("stream", 200), ("stream_rot", 200), ("slow_rank", 200)):
    s, _ = run(name, False, steps)
    a, _ = run(name, True, steps)
    calc = a.calc
    same = same_as(a, s)
    info = comm.allgather((same, len(a), int(calc.nrebalances),
                           [c.tolist() for c in a.domain.cuts]))
    bonds = gather_bonds(calc) if calc.bonds is not None else None
    if comm.Get_rank() == 0:
        assert all(x[0] for x in info), f"{name}: differs from serial"
        assert sum(x[1] for x in info) == len(s), f"{name}: particles lost"
        assert len({json.dumps(x[3]) for x in info}) == 1, \
            f"{name}: the ranks disagree on the cuts"
        assert info[0][2] >= 2, f"{name}: only {info[0][2]} rebalances"
        if bonds is not None:
            sb = s.calc.bonds.as_dict()
            for k in ("id_i", "id_j", "intact", "break_step"):
                assert np.array_equal(bonds[k], sb[k]), f"{name}: bonds' {k} differ"
            assert s.calc.bonds.n_broken > 0, f"{name}: no bond broke"
        out[name] = {"rebalances": info[0][2], "counts": [x[1] for x in info],
                     "cut_x": info[0][3][0][1:-1]}
# (review) a strip 6 columns wide in a periodic cell, bonds reaching 3.2: the
# ghost halo is wider than 6 R_max, yet the count balancing at the first evaluation
# keeps every slab wider than it; the forces are the serial ones
def strip():
    a = lsm.lattice.triangular(6, 60)
    a.set_cell([40.0, a.positions[:, 1].max() + 1.0, 1.0])
    a.pbc = (True, False, False)
    return a


s = strip()
s.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0, r_cut=3.2)])
fs = s.get_forces()
a = distribute(strip(), grid=(2, 1, 1))
a.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0, r_cut=3.2)])
fa = a.get_forces()
ok = np.array_equal(fa, fs[a.arrays["lsm_id"]])
info = comm.allgather((ok, len(a), a.domain.min_width(), a.calc.halo))
if comm.Get_rank() == 0:
    assert all(x[0] for x in info), "strip: forces differ from serial"
    assert all(x[2] > x[3] for x in info) and sum(x[1] for x in info) == len(s)
    out["strip"] = {"counts": [x[1] for x in info]}


# (review) a break just before the event log is made, then every particle migrates
# (the whole system translated): the log must not list that break (serially: not)
def broken_log(parallel):
    from ase_lsm.io.events import BreakEventLog
    a = lsm.lattice.triangular(12, 6)
    p = np.zeros((len(a), 3))
    p[np.flatnonzero(a.positions[:, 0] < 0.1)[2], 0] = -0.5
    a.set_momenta(p)
    if parallel:
        a = distribute(a, grid=(2, 1, 1), balance=None)
    a.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0, r_cut=1.02)])
    dyn = lsm.md.LSMVerlet(a, timestep=0.05)
    for _ in range(200):
        dyn.run(1)
        if a.calc.get_number_of_broken_bonds() > 0:
            break
    log = BreakEventLog(a)
    a.arrays["positions"][:, 0] += 30.0
    a.get_forces()
    log()
    return len(log), a.calc.get_number_of_broken_bonds()


n_serial = broken_log(False)
n_par = broken_log(True)
if comm.Get_rank() == 0:
    assert n_serial[1] > 0 and n_serial == (0, n_serial[1]), n_serial
    assert n_par == n_serial, (n_par, n_serial)

# gouge: the same trajectory under "work" and "count" balancing, different cuts
def gouge_run(mode):
    from ase_lsm.bench.balance import gouge
    a, effects, grid = gouge(np.random.default_rng(5), nx=40, ny=20)
    if mode is not None:
        a = distribute(a, grid=grid, balance=mode)
    a.calc = lsm.LatticeSolid(effects)
    lsm.md.LSMVerlet(a, timestep=0.05).run(60)
    return a


s = gouge_run(None)
for mode in ("work", "count"):
    a = gouge_run(mode)
    info = comm.allgather((same_as(a, s), len(a), int(a.calc.nrebalances)))
    if comm.Get_rank() == 0:
        assert all(x[0] for x in info), f"gouge ({mode}): differs from serial"
        out[f"gouge_{mode}"] = {"counts": [x[1] for x in info],
                                "rebalances": info[0][2]}
    if mode == "count":
        # its checkpoint (even counts) resumed with "work", read_checkpoint's
        # default: the work is checked 5 evaluations after the load (not 50)
        import os
        import tempfile
        from ase_lsm.io import read_checkpoint, write_checkpoint
        where = comm.bcast(tempfile.mkdtemp() if comm.Get_rank() == 0 else None)
        path = os.path.join(where, "gouge.h5")
        write_checkpoint(path, a)
        r = read_checkpoint(path, comm=comm)
        r.dynamics(timestep=0.05).run(10)
        counts = comm.allgather(len(r.atoms))
        if comm.Get_rank() == 0:
            out["gouge_resumed"] = {"counts": counts,
                                    "rebalances": int(r.atoms.calc.nrebalances)}

if comm.Get_rank() == 0:
    # the slow rank ends with fewer particles; the streams' cuts followed the flow
    assert out["slow_rank"]["counts"][0] < 0.85 * out["slow_rank"]["counts"][1], out
    assert out["stream"]["cut_x"][0] > 12.0, out

# restore: a guard-like snapshot, then the same continuation twice
a, dyn = run("slow_rank", True, 40)
snap = {"arrays": {k: v.copy() for k, v in a.arrays.items()},
        "calc": a.calc.state_dict(), "cuts": [c.copy() for c in a.domain.cuts]}
n0 = a.calc.nrebalances
dyn.run(80)
first = gather_atoms(a)
moved = a.calc.nrebalances - n0
cuts_after = [c.copy() for c in a.domain.cuts]
a.arrays.clear()
a.arrays.update({k: v.copy() for k, v in snap["arrays"].items()})
a.calc.load_state_dict(snap["calc"], a)
back = all(np.array_equal(c, d) for c, d in zip(a.domain.cuts, snap["cuts"]))
dyn.run(80)
second = gather_atoms(a)
if comm.Get_rank() == 0:
    assert moved >= 1, "no rebalance after the snapshot"
    assert not all(np.array_equal(c, d) for c, d in zip(cuts_after, snap["cuts"]))
    assert back, "the snapshot's cuts did not come back with it"
    for k in ("positions", "momenta"):
        assert np.array_equal(first.arrays[k], second.arrays[k]), \
            f"restore: {k} of the two continuations differ"
    out["restore"] = {"rebalances_after_snapshot": moved}
    print("RESULT balance " + json.dumps(out), flush=True)
