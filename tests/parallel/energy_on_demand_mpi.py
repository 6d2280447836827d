"""Run under mpiexec -n 2 by test_energy_on_demand_mpi.py.

An observer (attached on every rank, as observers must be) reads
``calc.results["energy"]`` every 3 steps; every other step evaluates forces only. The
energy is summed over ranks, so it must be computed on every rank at those steps and
equal the serial run's (the ranks also OR their "energy wanted" flags in the step's
first reduction, so no rank can contribute a partial sum). Two scenes: breakable
bonds with Repulsion (every step sums the staged breaks over ranks), and unbreakable
bonds alone (a forces-only step then has nothing to sum and makes no second
reduction: the energies at the observed steps must still be global).
"""
import json

import numpy as np

import ase_lsm as lsm
from ase_lsm.parallel import distribute, world


def scene(breakable):
    atoms = lsm.lattice.triangular(24, 10)
    rng = np.random.default_rng(5)
    p = rng.normal(0.0, 0.05, (len(atoms), 3))
    p[:, 2] = 0.0
    atoms.set_momenta(p)
    if not breakable:
        return atoms, [lsm.effects.ElasticBond(k=1.0)]
    return atoms, [lsm.effects.ElasticBond(k=1.0, r_cut=1.02),
                   lsm.effects.Repulsion(k=1.0)]


def run(parallel, breakable):
    atoms, eff = scene(breakable)
    if parallel:
        atoms = distribute(atoms, grid=(world().Get_size(), 1, 1))
    atoms.calc = lsm.LatticeSolid(eff)
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.05, guard=False)
    seen = []
    dyn.attach(lambda: seen.append(atoms.calc.results["energy"]), interval=3)
    dyn.run(30)
    return seen, atoms.calc.get_number_of_broken_bonds()


comm = world()
rank = comm.Get_rank()
out = {}
for breakable in (True, False):
    serial, _ = run(False, breakable)
    par, nb = run(True, breakable)
    if rank == 0:
        scale = max(abs(b) for b in serial)       # (the first frame is at rest: 0)
        rel = max(abs(a - b) for a, b in zip(par, serial)) / scale
        assert len(par) == len(serial) == 11, (len(par), len(serial))
        assert rel <= 1e-12, f"energies differ by {rel:.3g} (rel)"
        assert scale > 0, "the comparison needs elastic energy"
        assert (nb > 0) == breakable, "breakable bonds must break, the others not"
        out["breakable" if breakable else "unbreakable"] = {
            "rel": rel, "frames": len(par), "broken": int(nb)}
if rank == 0:
    print("RESULT energy_on_demand " + json.dumps(out), flush=True)
