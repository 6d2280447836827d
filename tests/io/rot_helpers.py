"""A small breaking 3D rotational run with walls (shared by io tests; not a test)."""
import numpy as np

import ase_lsm as lsm
from ase_lsm.lattice import add_rotation


def rotational_run(seed=2, size=(4.0, 4.0, 5.0), strengths=(0.02, 0.02, 0.01, 0.01)):
    """(atoms, dyn): random packing, RotationalBond (breaking) + RotationalFriction,
    two ElasticWalls on z, random momenta and spins; RotationalVerlet(dt = 0.05)."""
    atoms = lsm.lattice.random_packing(size, 0.4, 0.6, dim=3, seed=seed, mass=1.0)
    add_rotation(atoms)
    z = atoms.positions[:, 2]
    fn, fs, mt, mb = strengths
    atoms.calc = lsm.LatticeSolid([
        lsm.effects.RotationalBond(kn=1.0, ks=0.5, kb=0.1, kt=0.1, fn_max=fn,
                                   fs_max=fs, mt_max=mt, mb_max=mb),
        lsm.effects.RotationalFriction(k_n=1.0, k_s=0.5, mu_s=0.5, mu_d=0.4),
        lsm.effects.ElasticWall("bottom", origin=(0, 0, z.min() - 0.45),
                                normal=(0, 0, 1), k=5.0),
        lsm.effects.ElasticWall("top", origin=(0, 0, z.max() + 0.45),
                                normal=(0, 0, -1), k=5.0)], bond_tol=0.2)
    rng = np.random.default_rng(seed)
    atoms.set_momenta(rng.normal(0.0, 0.02, (len(atoms), 3)))
    atoms.arrays["lsm_omega"][:] = rng.normal(0.0, 0.05, (len(atoms), 3))
    dyn = lsm.md.RotationalVerlet(atoms, timestep=0.05)
    return atoms, dyn
