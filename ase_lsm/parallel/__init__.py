"""MPI domain decomposition (mpi4py): the only package of ase_lsm that imports MPI.

    atoms = lsm.parallel.distribute(atoms)      # the one line a parallel run adds

then attach a ``LatticeSolid`` and run ASE or LSMVerlet dynamics on every rank
(``mpiexec -n 4 python run.py``). See docs/parallel.md and ARCHITECTURE.md.

Modules: ``comm`` (communicator, abort hook, reductions), ``decomposition`` (grid of
subdomains, owner of a position), ``exchange`` (neighbour-only non-blocking messages),
``calculator`` (ParallelLatticeSolid: migration, ghosts, reductions), ``atoms``
(ParallelAtoms, distribute), ``gather`` (to rank 0 in global id order), ``bench``
(weak scaling: ``python -m ase_lsm.parallel.bench``).
"""
from .comm import world, install_abort_hook, ASE_PARALLEL_WORLD_HOOK
from .decomposition import Decomposition, choose_grid
from .calculator import ParallelLatticeSolid
from .atoms import ParallelAtoms, distribute
from .gather import (gather_arrays, gather_atoms, gather_bonds, gather_forces,
                     gather_owner)

__all__ = ["world", "install_abort_hook", "ASE_PARALLEL_WORLD_HOOK", "Decomposition",
           "choose_grid", "ParallelLatticeSolid", "ParallelAtoms", "distribute",
           "gather_arrays", "gather_atoms", "gather_bonds", "gather_forces",
           "gather_owner"]
