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
try:
    dyn.run(100)
    print("NOFAIL", comm.rank, flush=True)
except LSMError as err:
    with open(out + f"/err{comm.rank}.txt", "w") as f:
        f.write(str(err))
"""


@pytest.mark.mpi
def test_a_particle_launched_across_the_cut_is_rescued_on_every_rank(tmp_path):
    script = tmp_path / "launch.py"
    script.write_text(SCRIPT)
    p = run_mpi([sys.executable, script, tmp_path], n=2, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr[-3000:]
    assert "NOFAIL" not in p.stdout
    msgs = [(tmp_path / f"err{r}.txt").read_text() for r in (0, 1)]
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
