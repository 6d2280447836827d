"""Rotational scenes checkpoint under MPI too (the runtimes' state blocks and the
committed orientations are gathered by global id like everything else): a 2-rank
checkpoint resumes on 2 ranks and serially, continuing the straight 2-rank run."""
import sys

import numpy as np
import pytest

from mpi_helpers import run_mpi

SCRIPT = r"""
import sys, numpy as np
import ase_lsm as lsm
import ase_lsm.parallel
from ase_lsm.io import write_checkpoint, read_checkpoint
comm = lsm.parallel.world()
out = sys.argv[1]
def build():
    atoms = lsm.lattice.triangular(16, 8)
    lsm.lattice.add_rotation(atoms)
    rng = np.random.default_rng(2)
    p = rng.normal(0, 0.05, (len(atoms), 3)); p[:, 2] = 0
    atoms.set_momenta(p)
    atoms.arrays["lsm_omega"][:, 2] = rng.normal(0, 0.1, len(atoms))
    atoms = lsm.parallel.distribute(atoms, grid=(2, 1, 1))
    atoms.calc = lsm.LatticeSolid([
        lsm.effects.RotationalBond(kn=1, ks=0.5, kb=0.2, kt=0.1, fn_max=0.05),
        lsm.effects.RotationalFriction(k_n=1, k_s=0.4, mu_s=0.5, mu_d=0.4)])
    return atoms
a = build()
d = lsm.md.RotationalVerlet(a, timestep=0.05)
d.run(40)
write_checkpoint(out + "/rot.h5", a, dyn=d)
d.run(40)
g = lsm.parallel.gather_atoms(a)
nb = a.calc.get_number_of_broken_bonds()
r = read_checkpoint(out + "/rot.h5", comm=comm)
r.dynamics().run(40)
gr = lsm.parallel.gather_atoms(r.atoms)
if comm.rank == 0:
    np.savez(out + "/rot.npz", x=g.positions, q=g.arrays["lsm_quat"],
             xr=gr.positions, qr=gr.arrays["lsm_quat"], nb=nb,
             nbr=r.atoms.calc.get_number_of_broken_bonds())
"""


@pytest.mark.mpi
def test_rotational_checkpoint_under_mpi_resumes_on_two_ranks_and_serially(tmp_path):
    script = tmp_path / "rot.py"
    script.write_text(SCRIPT)
    p = run_mpi([sys.executable, script, tmp_path], n=2, timeout=180)
    assert p.returncode == 0, p.stdout + p.stderr[-3000:]
    z = np.load(tmp_path / "rot.npz")
    assert z["nb"] > 0 and z["nb"] == z["nbr"]
    # restarted on 2 ranks: the pair list is rebuilt (contact sums in another order)
    assert np.abs(z["xr"] - z["x"]).max() < 1e-10
    assert np.abs(z["qr"] - z["q"]).max() < 1e-10
    # and serially, from the same file
    import ase_lsm as lsm
    from ase_lsm.io import read_checkpoint
    r = read_checkpoint(tmp_path / "rot.h5")
    r.dynamics().run(40)
    assert r.atoms.calc.get_number_of_broken_bonds() == z["nb"]
    assert np.abs(r.atoms.positions - z["x"]).max() < 1e-10
