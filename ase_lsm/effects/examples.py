"""Small scenes the effects' ``example()`` build on (the contract suite's inputs).

A block of ``nx x ny x nz`` polydisperse spheres on a jittered cubic grid of spacing 1
(radii 0.48-0.56, so most neighbours overlap a little; masses 0.8-2.0; tags 0 and 1),
wide enough along x that two MPI ranks can split it. Seeded: the same every time.
"""
import numpy as np


def example_block(nx=5, ny=3, nz=3, seed=7, rotational=False, dim=3):
    from ..lattice import make_particles, add_rotation
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(ny),
                             np.arange(nz if dim == 3 else 1), indexing="ij"),
                 axis=-1).reshape(-1, 3).astype(float)
    x = g + rng.uniform(-0.04, 0.04, g.shape)
    if dim == 2:
        x[:, 2] = 0.0
    n = len(x)
    atoms = make_particles(x, rng.uniform(0.48, 0.56, n), rng.uniform(0.8, 2.0, n),
                           dim=dim)
    atoms.set_tags((np.arange(n) % 2).astype(int))
    if rotational:
        q = rng.normal(size=(n, 4))
        add_rotation(atoms, quat=q / np.linalg.norm(q, axis=1)[:, None])
    return atoms
