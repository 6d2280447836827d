"""Contacts that travel with migrating particles, run under mpiexec by
test_rebuild_paths_mpi.py.

    mpiexec -n 2 python tests/parallel/contact_migration_mpi.py

A periodic layer of touching polydisperse discs (Friction, or RotationalFriction
with spinning discs) pressed by gravity onto a floor and streaming along x through
both rank boundaries, so that particles and the contacts they hold change rank at
the rebuilds. The contact table moves by rows (``FrictionRuntime.migrates_rows``):
every rank must export and re-install its whole table at most at the first, full,
preparation, and receive contact rows at the migrations; with rotation, the
rotations since the committed step of the local rows come from the drift (only the
ghosts' are computed at the evaluation, but after a rebuild); the run must equal the
serial one bit for bit by global id (positions, momenta, orientations, angular
velocities; the dissipated energy, summed by rank, to round-off). Rank 0 prints
one ``RESULT`` line.
"""
import numpy as np

import ase_lsm as lsm
from ase_lsm.effects.friction import FrictionRuntime
from ase_lsm.parallel import distribute, gather_atoms, world

ARRAYS = ("positions", "momenta", "lsm_quat", "lsm_omega")


def make(rot):
    p = lsm.lattice.random_packing((24.0, 8.0), 0.3, 0.5, dim=2, seed=3,
                                   pbc=(True, False, False))
    n = len(p)
    atoms = lsm.lattice.make_particles(p.positions + [0.0, 0.5, 0.0],
                                       p.arrays["radius"], 1.0,
                                       cell=[24.0, 12.0, 1.0],
                                       pbc=(True, False, False), dim=2)
    rng = np.random.default_rng(2)
    v = rng.normal(0.0, 0.02, (n, 3))
    v[:, 0] += 0.3 + 0.2 * atoms.positions[:, 1] / 8.0     # a sheared stream
    v[:, 2] = 0.0
    atoms.set_velocities(v)
    if rot:
        lsm.lattice.add_rotation(atoms)
        atoms.arrays["lsm_omega"][:, 2] = rng.normal(0.0, 0.5, n)
    return atoms


def effects(rot):
    law = lsm.effects.RotationalFriction if rot else lsm.effects.Friction
    return [law(k_n=50.0, k_s=20.0, mu_s=0.5, mu_d=0.4),
            lsm.effects.Gravity(g=(0.0, -0.2, 0.0)),
            lsm.effects.ElasticWall(label="floor", origin=(0, 0, 0),
                                    normal=(0, 1, 0), k=50.0)]


def run(rot, parallel, steps=300):
    atoms = make(rot)
    if parallel:
        atoms = distribute(atoms, grid=(2, 1, 1), balance=None)
    atoms.calc = lsm.LatticeSolid(effects(rot))
    cls = lsm.md.RotationalVerlet if rot else lsm.md.LSMVerlet
    cls(atoms, timestep=0.02).run(steps)
    return atoms


def spy(names):
    """Count the calls of FrictionRuntime's methods ``names``; for receive_rows,
    the contact rows received."""
    calls = {name: [] for name in names}
    for name in names:
        real = getattr(FrictionRuntime, name)

        def wrapped(self, *args, _real=real, _name=name):
            calls[_name].append(sum(len(b["lo"]) for b in args[1])
                                if _name == "receive_rows" else 1)
            return _real(self, *args)
        setattr(FrictionRuntime, name, wrapped)
    return calls


def count_rotations():
    """Count who computes the contact laws' rotations since the committed step:
    the law itself over every row (``effects.friction``), or the evaluation over
    the ghost rows only, the drift having measured the local ones
    (``parallel.calculator``)."""
    import ase_lsm.effects.friction as fr
    import ase_lsm.parallel.calculator as pc
    counts = {"all rows": 0, "ghost rows": 0}
    for mod, key in ((fr, "all rows"), (pc, "ghost rows")):
        real = mod.relative_rotations

        def wrapped(q, q_ref, out, _real=real, _key=key):
            counts[_key] += 1
            return _real(q, q_ref, out)
        mod.relative_rotations = wrapped
    return counts


def main():
    comm = world()
    rank = comm.Get_rank()
    calls = spy(("load_state", "receive_rows"))
    rotations = count_rotations()
    report = []
    for rot in (False, True):
        for v in calls.values():
            v.clear()
        rotations.update({k: 0 for k in rotations})
        atoms = run(rot, True)
        c = atoms.calc
        counts = comm.gather((c.nmigrations, len(calls["load_state"]),
                              sum(calls["receive_rows"])), root=0)
        turned = comm.gather((dict(rotations), c.nrebuilds), root=0)
        g = gather_atoms(atoms)
        diss = c.energy_budget(atoms)["dissipated"]
        if rank == 0:
            s = run(rot, False)
            order = np.argsort(g.arrays["lsm_id"])
            for k in ARRAYS if rot else ARRAYS[:2]:
                assert np.array_equal(g.arrays[k][order], s.arrays[k]), k
            # (the dissipation is summed per rank, then over ranks: to round-off)
            want = s.calc.energy_budget(s)["dissipated"]
            assert want > 0 and abs(diss - want) <= 1e-12 * want, (diss, want)
            for migrations, installs, _ in counts:
                assert migrations >= 5 and installs <= 1, counts
            received = [cnt[2] for cnt in counts]
            assert min(received) > 0, counts
            if rot:
                # the drift's rotations serve every step but those that rebuilt
                # (the rows changed since the drift): 300 steps
                for got, rebuilds in turned:
                    assert got["ghost rows"] >= 300 - rebuilds, turned
                    assert got["all rows"] <= rebuilds + 2, turned
            report.append(f"{'rot' if rot else 'plain'}: migrations="
                          f"{[cnt[0] for cnt in counts]} received={received}")
    if rank == 0:
        print("RESULT contact_migration " + "; ".join(report), flush=True)


if __name__ == "__main__":
    main()
