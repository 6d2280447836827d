"""Run under mpiexec -n 2 by test_peek_mpi.py.

``calc.peek`` leaves no trace under MPI, as serially: a peek as the first
evaluation gives the serial energy; peeks at the evaluated state
and at a displacement smaller than half the skin (ghosts refreshed, no rebuild)
change nothing that follows. A peek at positions that need a migration (a particle
moved more than half the skin, across the cut) is refused on every rank with a
clear message, before anything changed: with the positions put back, the run goes
on equal to the serial run without peeks, bit for bit by global id.
"""
import json

import numpy as np

import ase_lsm as lsm
from ase_lsm.calculator import LSMError
from ase_lsm.parallel import distribute, world

comm = world()


def discs():
    rng = np.random.default_rng(11)
    gx, gy = np.meshgrid(np.arange(20.0), np.arange(10.0), indexing="ij")
    x = np.zeros((gx.size, 3))
    x[:, 0] = gx.ravel() + 0.5
    x[:, 1] = gy.ravel() + 0.5
    a = lsm.lattice.make_particles(x, 0.52, 1.0, cell=(20.0, 10.0, 1.0),
                                   pbc=(True, True, False), dim=2)
    p = rng.normal(0.0, 0.05, (len(a), 3))
    p[:, 2] = 0.0
    a.set_momenta(p)
    return a


def law():
    return [lsm.effects.Friction(k_n=1.0, k_s=0.4, mu_s=0.5, mu_d=0.4)]


s = discs()
s.calc = lsm.LatticeSolid(law())
e_first = s.calc.peek(s, ["energy"])["energy"]
lsm.md.LSMVerlet(s, timestep=0.05).run(40)

# a peek as the first evaluation (the file writers' first frame of a scene without
# bonds) prepares, as serially, and gives the serial energy (to round-off: the
# ranks' partial sums are added in another order, as in tests/parallel/equivalence)
f = distribute(discs(), grid=(2, 1, 1), balance=None)
f.calc = lsm.LatticeSolid(law())
e_peek = f.calc.peek(f, ["energy"])["energy"]
first_ok = abs(e_peek - e_first) <= 1e-12 * abs(e_first) and e_first > 0

a = distribute(discs(), grid=(2, 1, 1), balance=None)
a.calc = lsm.LatticeSolid(law())
dyn = lsm.md.LSMVerlet(a, timestep=0.05)
dyn.run(20)
calc = a.calc
e0 = calc.get_potential_energy()
got = calc.peek(a, ["energy", "forces"])
same_state = got["energy"] == e0
x0 = a.positions.copy()
a.positions = x0 + 1e-4               # (far below half the skin: no rebuild)
calc.peek(a, ["energy"])
a.positions = x0 + [0.6, 0.0, 0.0]      # a column across each cut
try:
    calc.peek(a, ["energy"])
    refused = ""
except LSMError as err:
    refused = str(err)
a.positions = x0
dyn.run(20)
ids = a.arrays["lsm_id"]
same = all(np.array_equal(a.arrays[k], s.arrays[k][ids]) for k in ("positions",
                                                                    "momenta"))
info = comm.allgather((same, bool(same_state), refused, bool(first_ok)))
if comm.Get_rank() == 0:
    assert all(x[3] for x in info), "a first-evaluation peek differs from serial"
    assert all(x[0] for x in info), "the run after the peeks differs from serial"
    assert all(x[1] for x in info), "a peek at the evaluated state gave another energy"
    assert all("peek under MPI" in x[2] and "get_forces" in x[2] for x in info), info
    print("RESULT peek " + json.dumps({"refused": info[0][2][:60]}), flush=True)
