"""The rebuild paths of the parallel calculator agree with each other, run under
mpiexec by test_rebuild_paths_mpi.py.

    mpiexec -n 2 python tests/parallel/rebuild_paths_mpi.py

A sheared periodic block with breakable bonds and friction, drifting
through both rank boundaries (particles, bond rows and contact history migrate),
run three times: the default (ghost refresh overlapped with the flags reduction,
ranks without traffic skipping the state merge), with ``overlap_refresh = False``,
and serially. The two parallel runs must agree bitwise by global id; every rank
prints its counts; rank 0 prints one ``RESULT`` line.
"""
import numpy as np

import ase_lsm as lsm
from ase_lsm.parallel import distribute, gather_atoms, gather_bonds, world


def make():
    atoms = lsm.lattice.triangular(32, 16, pbc=True)
    n = len(atoms)
    rng = np.random.default_rng(5)
    v = rng.normal(0.0, 0.01, (n, 3))
    v[:, 2] = 0.0
    y = atoms.positions[:, 1]
    v[:, 0] += np.where(y > y.mean(), 0.08, 0.02)       # sheared drift along x
    return atoms, v


def effects():
    return [lsm.effects.ElasticBond(k=1.0, r_cut=1.03),
            lsm.effects.Friction(k_n=1.0, k_s=0.8, mu_s=0.6, mu_d=0.5)]


def run(mode, steps=150):
    atoms, v = make()
    if mode != "serial":
        atoms = distribute(atoms, grid=(2, 1, 1))
    atoms.set_momenta(v[atoms.arrays["lsm_id"]])
    atoms.calc = lsm.LatticeSolid(effects())
    if mode == "sequential":
        atoms.calc.overlap_refresh = False
    lsm.md.LSMVerlet(atoms, timestep=0.05).run(steps)
    return atoms


def main():
    comm = world()
    rank = comm.Get_rank()
    out = {}
    for mode in ("overlap", "sequential"):
        atoms = run(mode)
        calc = atoms.calc
        counts = comm.gather((calc.nrebuilds, calc.nmigrations), root=0)
        g = gather_atoms(atoms)
        b = gather_bonds(calc)
        out[mode] = (g, b, counts, calc.get_number_of_broken_bonds())
    if rank == 0:
        s = run("serial")
        ga, ba, ca, nba = out["overlap"]
        gb, bb, cb, nbb = out["sequential"]
        for k in ("positions", "momenta"):
            assert np.array_equal(ga.arrays[k], gb.arrays[k]), k
        order = np.argsort(ga.arrays["lsm_id"])
        pos_err = float(np.abs(ga.arrays["positions"][order]
                               - s.arrays["positions"]).max())
        assert pos_err <= 1e-8, pos_err
        assert nba == nbb == s.calc.bonds.n_broken > 0, (nba, nbb)
        rebuilds = max(c[0] for c in ca)
        migrating = [c[1] for c in ca]
        # some rebuilds moved nothing on some rank (skipped), some moved particles
        assert max(migrating) > 0 and min(migrating) < rebuilds, ca
        print(f"RESULT rebuild_paths rebuilds={rebuilds} migrating={migrating} "
              f"broken={nba} pos_err={pos_err:.3g}", flush=True)


if __name__ == "__main__":
    main()
