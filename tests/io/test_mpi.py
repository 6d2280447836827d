"""Two ranks (ase_lsm.parallel): one file in global-id order, equal to the serial run's;
checkpoints restart at another rank count.

The 2-rank script runs 30 steps, checkpoints, restarts at 2 ranks from its own and
from a serial checkpoint, and writes H5MD/extxyz with break events; the test compares
with the same run done serially in-process.
"""
import sys
import textwrap

import numpy as np
import pytest

from mpi_helpers import run_mpi

from ase_lsm.io import (BreakEventLog, H5MDWriter, read_checkpoint, read_frames,
                        write_checkpoint)

SCRIPT = textwrap.dedent("""
    import sys
    import numpy as np
    from mpi4py import MPI
    import ase_lsm as lsm
    from ase_lsm.md import LSMVerlet
    from ase_lsm.io import (BreakEventLog, ExtXYZWriter, H5MDWriter, Progress,
                            read_checkpoint, write_checkpoint)

    out = sys.argv[1]
    comm = MPI.COMM_WORLD
    atoms = lsm.lattice.triangular(16, 16)
    rng = np.random.default_rng(1)
    p = rng.normal(0.0, 0.03, (len(atoms), 3)); p[:, 2] = 0.0
    atoms.set_momenta(p)
    atoms = lsm.parallel.distribute(atoms, comm)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0, r_cut=1.02),
                                   lsm.effects.Repulsion(k=1.0)])
    dyn = LSMVerlet(atoms, timestep=0.1)
    log = BreakEventLog(atoms, comm=comm)
    dyn.attach(log, interval=1)
    w = H5MDWriter(out + "/mpi.h5md", atoms, dyn=dyn, comm=comm, events=log)
    x = ExtXYZWriter(out + "/mpi.xyz", atoms, dyn=dyn, comm=comm)
    dyn.attach(w, interval=10)
    dyn.attach(x, interval=10)
    dyn.attach(Progress(30, dyn=dyn, comm=comm, stream=sys.stdout), interval=10)
    dyn.run(30)
    w.close()
    with open(out + f"/counts{comm.rank}.txt", "w") as fc:    # (stdout lines of two
        fc.write(f"counts {comm.rank} {len(log)} {w.nframes} {x.nframes}")  # ranks mix)
    write_checkpoint(out + "/mpi30.h5", atoms, dyn=dyn, comm=comm)
    for name in ("mpi30.h5", "serial30.h5"):
        r = read_checkpoint(out + "/" + name, comm=comm)
        d = r.dynamics()
        d.run(30)
        with H5MDWriter(out + "/end_" + name + "md", r.atoms, dyn=d, comm=comm) as e:
            e.write()
    # friction history across a restart at 2 ranks
    def friction_run():
        a = lsm.lattice.triangular(16, 16)
        p = np.random.default_rng(1).normal(0.0, 0.05, (len(a), 3)); p[:, 2] = 0.0
        a.set_momenta(p)
        a = lsm.parallel.distribute(a, comm)
        a.calc = lsm.LatticeSolid([
            lsm.effects.ElasticBond(k=1.0, r_cut=1.02),
            lsm.effects.Friction(k_n=1.0, k_s=0.5, mu_s=0.4, mu_d=0.3)])
        return a
    a = friction_run()
    d = LSMVerlet(a, timestep=0.1)
    d.run(30)
    write_checkpoint(out + "/fric30.h5", a, dyn=d, comm=comm)
    d.run(30)
    with H5MDWriter(out + "/fric_straight.h5md", a, dyn=d, comm=comm) as e:
        e.write()
    r = read_checkpoint(out + "/fric30.h5", comm=comm)
    d = r.dynamics()
    d.run(30)
    with H5MDWriter(out + "/fric_restart.h5md", r.atoms, dyn=d, comm=comm) as e:
        e.write()
    if comm.rank == 0:
        print("contacts", a.calc.contacts.n_active, "dissipated",
              repr(a.calc.energy_dissipated), repr(r.atoms.calc.energy_dissipated))
        print("OK", comm.size)
""")


def serial_reference(out, make_lattice):
    from ase_lsm.md import LSMVerlet
    atoms = make_lattice()
    dyn = LSMVerlet(atoms, timestep=0.1)
    log = BreakEventLog(atoms)
    dyn.attach(log, interval=1)
    w = H5MDWriter(out / "serial.h5md", atoms, dyn=dyn, events=log)
    dyn.attach(w, interval=10)
    dyn.run(30)
    w.close()
    dyn.observers.pop()        # the closed writer
    write_checkpoint(out / "serial30.h5", atoms, dyn=dyn)
    dyn.run(30)
    return atoms


@pytest.mark.mpi
def test_two_ranks_write_the_serial_file_and_restart_across_rank_counts(
        tmp_path, make_lattice):
    final = serial_reference(tmp_path, make_lattice)
    script = tmp_path / "two_ranks.py"
    script.write_text(SCRIPT)
    run = run_mpi([sys.executable, "-W", "ignore::FutureWarning", script, tmp_path],
                  n=2, timeout=120)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "OK 2" in run.stdout
    # counters are global on every rank: events logged, frames written
    counts = sorted(open(tmp_path / f"counts{r}.txt").read().split()[1:]
                    for r in (0, 1))
    assert [c[0] for c in counts] == ["0", "1"], run.stdout
    assert counts[0][1:] == counts[1][1:] and counts[0][2:] == ["4", "4"]
    import h5py
    with h5py.File(tmp_path / "mpi.h5md") as f:
        assert int(counts[0][1]) == len(f["ase_lsm/break_events/step"]) > 0
    # progress is printed once per call after the first, by rank 0 only
    assert run.stdout.count("steps/s") == 3
    # Then the 2-rank trajectory holds the serial one: ids, bonds, bond state, events
    # and positions exactly; velocities/forces/energies to rounding (summation order)
    from h5_helpers import datasets
    s, m = datasets(tmp_path / "serial.h5md"), datasets(tmp_path / "mpi.h5md")
    assert set(s) == set(m)
    for k in s:
        if k.split("/")[-1] in ("step", "time") or "position" in k or "bond" in k \
                or "break_events" in k or "id" == k.split("/")[-1]:
            assert np.array_equal(s[k], m[k]), k
        else:
            assert np.allclose(s[k], m[k], rtol=1e-12, atol=1e-15), k
    assert len(m["ase_lsm/break_events/step"]) > 100
    import ase.io
    xyz = ase.io.read(tmp_path / "mpi.xyz", ":")
    assert len(xyz) == 4
    assert np.array_equal(xyz[-1].arrays["lsm_id"], np.arange(256))
    # restarts at 2 ranks (from the 2-rank and the serial checkpoint) and at 1 rank
    # (from the 2-rank checkpoint) all end where the serial run ends
    ends = [read_frames(tmp_path / n, -1) for n in ("end_mpi30.h5md", "end_serial30.h5md")]
    r = read_checkpoint(tmp_path / "mpi30.h5")
    r.dynamics().run(30)
    for a in ends + [r.atoms]:
        assert np.array_equal(a.positions, final.positions)
        assert np.allclose(a.get_momenta(), final.get_momenta(), rtol=0, atol=1e-15)
    assert np.array_equal(r.atoms.calc.bonds.break_step, final.calc.bonds.break_step)
    assert r.atoms.calc.nsteps == final.calc.nsteps
    # frictional contacts: a 2-rank restart continues the 2-rank run exactly
    fs = read_frames(tmp_path / "fric_straight.h5md", -1)
    fr = read_frames(tmp_path / "fric_restart.h5md", -1)
    assert np.array_equal(fs.positions, fr.positions)
    assert np.array_equal(fs.get_momenta(), fr.get_momenta())
    line = [ln for ln in run.stdout.splitlines() if ln.startswith("contacts")][0]
    _, n_active, _, e_a, e_b = line.split()
    assert int(n_active) > 20 and float(e_a) == float(e_b) > 0


WALL_SCRIPT = textwrap.dedent("""
    import sys
    import numpy as np
    from mpi4py import MPI
    import ase_lsm as lsm
    from ase_lsm.io import read_checkpoint, write_checkpoint
    from ase_lsm.loading import WallMover
    from ase_lsm.md import LSMVerlet
    from ase_lsm.parallel import gather_atoms

    out = sys.argv[1]
    comm = MPI.COMM_WORLD

    def build():
        a = lsm.lattice.triangular(32, 8)
        y = a.positions[:, 1]
        a.set_tags(np.where(y < 0.1, 1, np.where(y > y.max() - 0.1, 2, 0)))
        a = lsm.parallel.distribute(a, comm, grid=(2, 1, 1))
        e = lsm.effects
        # unbreakable bonds stretched by the drag: longer than the default halo
        a.calc = lsm.LatticeSolid([
            e.ElasticBond(k=1.0), e.Repulsion(k=1.0),
            e.BondedWall("bottom", (0, 0, 0), (0, 1, 0), k=5.0, k_shear=5.0, tags=(1,)),
            e.BondedWall("top", (0, 6.0, 0), (0, -1, 0), k=5.0, k_shear=1.0,
                         tags=(2,))])
        a.set_momenta(np.zeros((len(a), 3)))
        return a

    def mover(dyn, calls=0):
        m = WallMover(dyn, "bottom", velocity=(0.5, -0.02, 0), ramp=5)
        m.calls = calls
        dyn.attach(m, interval=1)

    a = build()
    d = LSMVerlet(a, 0.05)
    mover(d)
    d.run(80)
    b = build()
    d2 = LSMVerlet(b, 0.05)
    mover(d2)
    d2.run(40)
    write_checkpoint(out + "/walls40.h5", b, dyn=d2, comm=comm)
    r = read_checkpoint(out + "/walls40.h5", comm=comm)
    d3 = r.dynamics()
    mover(d3, calls=41)
    d3.run(40)
    st = r.atoms.calc.state_dict()["effects"]
    held = comm.gather({e.label: s["particle"]["id"] for e, s in
                        zip(r.atoms.calc.scene.effects, st) if "particle" in s})
    ga, gr = gather_atoms(a), gather_atoms(r.atoms)
    if comm.rank == 0:
        np.savez(out + "/walls.npz", x=ga.positions, p=ga.get_momenta(),
                 xr=gr.positions, pr=gr.get_momenta(),
                 work=[a.calc.walls[k].work for k in ("bottom", "top")],
                 work_r=[r.atoms.calc.walls[k].work for k in ("bottom", "top")],
                 origin=a.calc.walls["bottom"].origin,
                 origin_r=r.atoms.calc.walls["bottom"].origin,
                 held=np.sort(np.concatenate([h["bottom"] for h in held])))
        print("OK", comm.size)
""")


@pytest.mark.mpi
def test_two_rank_checkpoint_with_bonded_walls_and_unbreakable_bonds(tmp_path):
    # held particles are saved by id and handed back to their owners; the first halo
    # after a restart reaches the longest (stretched) unbreakable bond
    script = tmp_path / "walls.py"
    script.write_text(WALL_SCRIPT)
    run = run_mpi([sys.executable, "-W", "ignore::FutureWarning", script, tmp_path],
                  n=2, timeout=120)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "OK 2" in run.stdout
    z = np.load(tmp_path / "walls.npz")
    assert np.array_equal(z["x"], z["xr"]) and np.array_equal(z["p"], z["pr"])
    assert np.array_equal(z["origin"], z["origin_r"])
    # (the held rows are summed in another order after the restart: work to rounding)
    assert np.allclose(z["work"], z["work_r"], rtol=1e-12, atol=0) and z["work"][0] > 1
    assert np.array_equal(z["held"], np.arange(32))        # the bottom row, once each
