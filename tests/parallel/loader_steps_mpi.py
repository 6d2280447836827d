"""A step after loaders on 2 ranks, run under mpiexec by test_rebuild_paths_mpi.py.

    mpiexec -n 2 python tests/parallel/loader_steps_mpi.py

A bonded bar between two elastic walls, the left one pushed in by a ``WallMover``
(it moves the wall after every step, so the walls are evaluated again before the
next step). The loaders change only an input outside the Atoms: the collective
check that follows compares no arrays, and the walls' re-evaluation refreshes no
ghost (they are those of the step's evaluation): one ghost refresh per step, not
two as before (plus one at the start of the run, where the whole state is
compared: the user may have changed it). The one array compared per step is the
positions' (and orientations') check that the re-evaluation is at the committed
state. With an observer that says nothing of what it changes, the whole state is
compared again after every step; it finds only the wall moved, so the ghosts stay
as they are there too. Both runs equal the serial one bit for bit by global id.

Two cases from a review, each equal to serial bit for bit:

* ``rebalance``: rotating discs streaming under a lid pushed down by a
  ``WallMover``, with count balancing. A rebalance falls due in the walls'
  re-evaluation at the committed state (the counter counts re-evaluations too);
  rebuilding there recomputed the contact forces that serially are handed back as
  committed (1 ulp after ~250 steps): it now waits for the next step;
* ``liar``: an observer that says it changes only inputs but moves every particle
  by 1e-7 along x (in both runs): the re-evaluation finds itself away from the
  committed state (a collective flag) and refreshes the ghosts after all.

Rank 0 prints one ``RESULT`` line.
"""
import numpy as np

import ase_lsm as lsm
from ase_lsm.loading import WallMover
from ase_lsm.parallel import distribute, gather_atoms, world
from ase_lsm.parallel.exchange import Exchanger
import ase_lsm.calculator as calculator
# (the compressed bar of the equivalence scenes: its effects and its loader)
from equivalence import compress_effects, compress_loaders

STEPS = 60


def run(parallel, plain_observer=False):
    atoms = lsm.lattice.triangular(32, 8)
    rng = np.random.default_rng(3)
    atoms.set_momenta(rng.normal(0.0, 0.01, (len(atoms), 3)) * [1, 1, 0])
    if parallel:
        atoms = distribute(atoms, grid=(2, 1, 1))
    atoms.calc = lsm.LatticeSolid(compress_effects())
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.05)
    compress_loaders(dyn)
    if plain_observer:
        dyn.attach(lambda: None, interval=1)      # (says nothing: may change anything)
    dyn.run(10)
    counts["refresh"] = counts["compare"] = 0
    dyn.run(STEPS)
    return atoms


counts = {"refresh": 0, "compare": 0}


def spy():
    """Count the ghost refreshes posted and the array comparisons of the
    calculator's state checks (the kernel ``same_values``)."""
    real_start, real_same = Exchanger.start_ghost_refresh, calculator.same_values

    def start(self, *a, **k):
        counts["refresh"] += 1
        return real_start(self, *a, **k)

    def same(*a):
        counts["compare"] += 1
        return real_same(*a)
    Exchanger.start_ghost_refresh = start
    calculator.same_values = same


def stream():
    p = lsm.lattice.random_packing((24.0, 8.0), 0.3, 0.5, dim=2, seed=3,
                                   pbc=(True, False, False))
    n = len(p)
    atoms = lsm.lattice.make_particles(p.positions + [0.0, 0.5, 0.0],
                                       p.arrays["radius"], 1.0, cell=[24.0, 12.0, 1.0],
                                       pbc=(True, False, False), dim=2)
    rng = np.random.default_rng(2)
    v = rng.normal(0.0, 0.02, (n, 3))
    v[:, 0] += 0.3 + 0.2 * atoms.positions[:, 1] / 8.0
    v[:, 2] = 0.0
    atoms.set_velocities(v)
    lsm.lattice.add_rotation(atoms)
    atoms.arrays["lsm_omega"][:, 2] = rng.normal(0.0, 0.5, n)
    return atoms, [lsm.effects.RotationalFriction(k_n=50.0, k_s=20.0, mu_s=0.5,
                                                  mu_d=0.4),
                   lsm.effects.Gravity(g=(0.0, -0.2, 0.0)),
                   lsm.effects.ElasticWall(label="floor", origin=(0, 0, 0),
                                           normal=(0, 1, 0), k=50.0),
                   lsm.effects.ElasticWall(label="lid", origin=(0, 9.0, 0),
                                           normal=(0, -1, 0), k=50.0)]


class Liar:
    """Says it changes only inputs, but moves every particle a little."""
    changes = ("inputs",)
    reads_energy = False

    def __init__(self, atoms):
        self.atoms = atoms

    def __call__(self):
        self.atoms.arrays["positions"][:, 0] += 1e-7


def run_stream(parallel, case):
    atoms, effects = stream()
    if parallel:
        atoms = distribute(atoms, grid=(2, 1, 1),
                           balance="count" if case == "rebalance" else None)
    atoms.calc = lsm.LatticeSolid(effects)
    dyn = lsm.md.RotationalVerlet(atoms, timestep=0.02)
    dyn.attach(WallMover(dyn, "lid", velocity=(0, -0.02, 0), ramp=10), interval=1)
    if case == "liar":
        dyn.attach(Liar(atoms), interval=1)
    dyn.run(400 if case == "rebalance" else 50)
    return atoms


def main():
    comm = world()
    for case in ("rebalance", "liar"):
        a = run_stream(True, case)
        rebalances = a.calc.nrebalances
        g = gather_atoms(a)
        if comm.Get_rank() == 0:
            s = run_stream(False, case)
            order = np.argsort(g.arrays["lsm_id"])
            for k in ("positions", "momenta", "lsm_quat", "lsm_omega"):
                assert np.array_equal(g.arrays[k][order], s.arrays[k]), (case, k)
            assert case != "rebalance" or rebalances >= 2, rebalances
    spy()
    got = {}
    for plain in (False, True):
        a = run(True, plain)
        per_rank = comm.gather((counts["refresh"], counts["compare"]), root=0)
        g = gather_atoms(a)
        if comm.Get_rank() == 0:
            s = run(False, plain)
            order = np.argsort(g.arrays["lsm_id"])
            for k in ("positions", "momenta"):
                assert np.array_equal(g.arrays[k][order], s.arrays[k]), (plain, k)
            got[plain] = per_rank
    if comm.Get_rank() == 0:
        for refresh, compare in got[False]:
            # one ghost refresh per step (+1: the run's first step); after the
            # loaders only the committed-state check of the positions
            assert refresh == STEPS + 1 and compare <= STEPS + 10, got
        for refresh, compare in got[True]:
            # the plain observer may have changed anything: the whole state is
            # compared (positions, numbers, radii, ids, and the committed-state
            # check); only the wall moved, so no second refresh either
            assert refresh == STEPS + 1 and compare >= 5 * STEPS, got
        print(f"RESULT loader_steps loaders={got[False]} plain={got[True]}",
              flush=True)


if __name__ == "__main__":
    main()
