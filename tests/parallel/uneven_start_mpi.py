"""Run under mpiexec -n 2 by test_balance_mpi.py.

Uneven starts: the equivalence cases' samples in a periodic cell twice their width
along x, cut along x, so that equal slabs would give one rank nearly every particle.
The first evaluation then moves the cut (count balancing, after the effects made
their state: bonds with their frames, wall holds, damping) and migrates half the
sample, before any step. ``equivalence.compare`` then checks the run against the
serial one as for every other case (forces, positions, momenta, orientations, bonds,
wall histories: bit for bit by id). Prints one RESULT line per case and
``RESULT uneven <json>`` with the rebalances.
"""
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import equivalence as eq  # noqa: E402

import ase_lsm as lsm  # noqa: E402
from ase_lsm.parallel import world  # noqa: E402

comm = world()


def widened(make, pbc_y=False):
    """``make()``'s sample in a cell twice its extent along x (periodic x)."""
    def build():
        a = make()
        x = a.positions
        ext = x.max(axis=0) - x.min(axis=0) + 1.0
        a.set_cell([2.0 * ext[0], ext[1] if pbc_y else ext[1] + 1.0,
                    a.cell[2, 2] if a.cell[2, 2] > 0 else 1.0])
        a.pbc = (True, pbc_y, False)
        return a
    return build


rebalances = {}
_orig = eq.distribute


def capturing_distribute(atoms, **kw):
    # (keeps compare's distributed atoms, to read their calculator afterwards)
    p = _orig(atoms, **kw)
    rebalances["last"] = p
    return p


eq.distribute = capturing_distribute


def case(name, **kw):
    eq.compare(name, **kw)
    p = rebalances.pop("last")
    n = comm.allgather(len(p))
    rebalances[name] = {"rebalances": int(p.calc.nrebalances), "counts": n}


case("uneven_rot",
     make_atoms=eq.rotational(widened(lambda: lsm.lattice.triangular(32, 16))),
     make_effects=lambda: [lsm.effects.RotationalBond(kn=1.0, ks=0.5, kb=0.05,
                                                      kt=0.05, fn_max=0.03,
                                                      fs_max=0.1),
                           lsm.effects.Repulsion(k=1.0)],
     steps=80, amp=0.005, setup=eq.block_spin, dyn="rot", grid=(2, 1, 1))
case("uneven_pull", make_atoms=widened(eq.wall_block), make_effects=eq.pull_effects,
     steps=80, grid=(2, 1, 1), loaders=eq.pull_loaders)
case("uneven_damping", make_atoms=widened(lambda: lsm.lattice.triangular(32, 16)),
     make_effects=lambda: [lsm.effects.ElasticBond(k=1.0, r_cut=1.02),
                           lsm.effects.Repulsion(k=1.0),
                           lsm.effects.LocalDamping(alpha=0.05),
                           lsm.effects.ViscousDamping(nu=0.02)],
     steps=80, amp=0.01, sigma=0.02, grid=(2, 1, 1))
if comm.Get_rank() == 0:
    print("RESULT uneven " + json.dumps(rebalances), flush=True)
