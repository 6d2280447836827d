"""Rescue under MPI (issue 11.5): a particle launched across the subdomain cut is
caught by the guard before the force call on every rank at once (the verdict rides in
the calculator's first reduction), the last good state (newer than step 0) is restored
and written once, and every rank raises the same clear LSMError: no hang, no
misleading "bond beyond the halo" message."""
import sys

import pytest

from mpi_helpers import run_mpi

SCRIPT = r"""
import sys, numpy as np
import ase_lsm as lsm
import ase_lsm.parallel
from ase_lsm.errors import LSMError
comm = lsm.parallel.world()
out = sys.argv[1]
atoms = lsm.lattice.triangular(24, 12)
atoms.calc = None
atoms = lsm.parallel.distribute(atoms, grid=(2, 1, 1))
atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0),
                               lsm.effects.Repulsion(k=1.0)])
dyn = lsm.md.LSMVerlet(atoms, timestep=0.1, rescue=out + "/rescue.h5")
x_cut = 12.0
def launch():
    if dyn.nsteps == 60:
        # the particle nearest the cut, on whichever rank owns it, flies across
        ids = atoms.arrays["lsm_id"]
        d = np.abs(atoms.positions[:, 0] - x_cut) + np.abs(atoms.positions[:, 1] - 5)
        if len(d):
            k = int(np.argmin(d))
            if d[k] < 0.6:
                p = atoms.get_momenta()
                p[k, 0] = 9.0          # |v| dt = 0.9 > R/2 = 0.25
                atoms.set_momenta(p)
dyn.attach(launch, interval=1)
"""

#: the end of each script: run, and each rank writes the LSMError it raised
REPORT = r"""
try:
    dyn.run(STEPS)
    print("NOFAIL", comm.rank, flush=True)
except LSMError as err:
    with open(out + f"/err{comm.rank}.txt", "w") as f:
        f.write(str(err))
"""


def rescue_messages(tmp_path, script, steps):
    """Run ``script`` + :data:`REPORT` for ``steps`` on 2 ranks (under a timeout);
    the two ranks' error messages (the run must have stopped on both)."""
    path = tmp_path / "run.py"
    path.write_text(script + f"STEPS = {steps}\n" + REPORT)
    p = run_mpi([sys.executable, path, tmp_path], n=2, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr[-3000:]
    assert "NOFAIL" not in p.stdout
    return [(tmp_path / f"err{r}.txt").read_text() for r in (0, 1)]


@pytest.mark.mpi
def test_a_particle_launched_across_the_cut_is_rescued_on_every_rank(tmp_path):
    msgs = rescue_messages(tmp_path, SCRIPT, 100)
    for m in msgs:
        # the same diagnosis on both ranks, naming the speed, not the halo
        assert "moves" in m and "x its radius in one step" in m or \
            "another rank found a particle moving too fast" in m, m
        assert "ghost halo" not in m
        # the rescue state is the last snapshot before the launch (every 50 steps)
        assert "(step 50)" in m and "rescue.h5" in m, m
    files = sorted(x.name for x in tmp_path.iterdir() if x.suffix == ".h5")
    assert files == ["rescue.h5"]
    # and it resumes
    from ase_lsm.io import read_checkpoint
    r = read_checkpoint(tmp_path / "rescue.h5")
    assert r.atoms.calc.nsteps == 50 and len(r.atoms) == 24 * 12


NAN_SCRIPT = r"""
import sys
from dataclasses import dataclass
from typing import ClassVar, Optional
import numpy as np
from numba import njit
import ase_lsm as lsm
import ase_lsm.parallel
from ase_lsm.effects import Effect
from ase_lsm.effects.pair import ContactLawRuntime
from ase_lsm.errors import LSMError


@njit(cache=True)
def breaks_down(r, ri, rj, p):
    # a user law with a bug: NaN force (finite energy) beyond an overlap of 0.1
    d = ri + rj - r
    f = p[0] * d if d < 0.1 else np.nan
    return f, 0.5 * p[0] * d * d, 0.0


@dataclass(frozen=True)
class Faulty(Effect):
    k: float
    tags: Optional[tuple] = None
    kind: ClassVar[str] = "pair"
    Runtime: ClassVar[type] = ContactLawRuntime
    law = staticmethod(breaks_down)

    def law_params(self):
        return np.array([self.k])


comm = lsm.parallel.world()
out = sys.argv[1]
# two pairs far apart, one on each rank; only the left pair closes in (0.5 each way)
x = np.array([[1.0, 1.0, 0.0], [2.5, 1.0, 0.0], [10.0, 1.0, 0.0], [11.5, 1.0, 0.0]])
atoms = lsm.lattice.make_particles(x, 0.5, 1.0, cell=[13.0, 2.0, 1.0])
atoms.info["lsm_dim"] = 2
atoms.set_momenta([[0.5, 0, 0], [-0.5, 0, 0], [0, 0, 0], [0, 0, 0]])
atoms = lsm.parallel.distribute(atoms, grid=(2, 1, 1))
atoms.calc = lsm.LatticeSolid([Faulty(k=1.0)])
dyn = lsm.md.LSMVerlet(atoms, timestep=0.01, rescue=out + "/rescue.h5")
"""


@pytest.mark.mpi
def test_non_finite_forces_on_one_rank_stop_every_rank(tmp_path):
    # the NaN force appears on rank 0 only (its pair closes in); the guard keeps no
    # reduction of its own under MPI: the verdict rides in the next force call's
    # flags reduction, so both ranks stop there, restore the same good state and
    # raise, with the diagnosis on the rank that saw it
    msgs = rescue_messages(tmp_path, NAN_SCRIPT, 200)
    assert "non-finite forces (NaN or inf)" in msgs[0], msgs[0]
    assert "another rank found a particle moving too fast or non-finite forces" \
        in msgs[1], msgs[1]
    steps = {m.split("unstable at step ")[1].split(":")[0] for m in msgs}
    assert len(steps) == 1, msgs          # the same step on both ranks
    # contact at t = 0.5 (step 50), overlap 0.1 after 0.1 more: the good state
    # restored is the snapshot of step 50 (every 50 steps after a passed check)
    for m in msgs:
        assert "(step 50)" in m and "rescue.h5" in m, m
