"""ParallelAtoms and distribute(): the one line that makes a script parallel.

    atoms = lsm.lattice.triangular(512, 256)      # every rank builds the same Atoms
    atoms = lsm.parallel.distribute(atoms)        # keep the particles of my subdomain
    atoms.calc = lsm.LatticeSolid([...])          # becomes a ParallelLatticeSolid
    lsm.md.LSMVerlet(atoms, timestep=0.05).run(100)   # (or ASE's VelocityVerlet)

Under ``python run.py`` (one rank) the same lines run on one subdomain holding every
particle. A :class:`ParallelAtoms` is an ordinary ``ase.Atoms`` whose arrays hold only
this rank's particles (asap3's ``ParallelAtoms``); the global observables ASE's
dynamics and loggers use are overridden to reduce over ranks
(``get_global_number_of_atoms``, ``get_kinetic_energy``,
``get_number_of_degrees_of_freedom`` hence ``get_temperature``); energies, stress and
``calc.energy_released`` come reduced from the calculator. Operations that would break
the id bookkeeping (deleting or appending particles, index-based ASE constraints) are
refused.
"""
import numpy as np
from ase import Atoms

from ..calculator import LatticeSolid
from ..lattice.particles import ID
from .calculator import ParallelLatticeSolid
from .comm import allreduce, install_abort_hook, world
from ..effects.selection import integer
from .decomposition import BALANCE_MODES, as_grid, decomposition_for


def _as_parallel_calculator(calc, comm):
    if calc is None or isinstance(calc, ParallelLatticeSolid):
        if calc is not None and calc.comm is None:
            calc.comm = comm
        return calc
    if type(calc) is LatticeSolid:
        if calc.nevaluations or "bond_table" in calc.built:
            raise ValueError("attach a fresh LatticeSolid to distributed atoms: this "
                             "one has already evaluated a (serial) system")
        # asap3's wrap_calculator, keeping the user's object: same state, parallel
        # orchestration (ParallelLatticeSolid adds attributes only: _init_parallel is
        # the subclass's own initialiser, called on the converted object).
        calc.__class__ = ParallelLatticeSolid
        calc._init_parallel(comm)
        return calc
    raise TypeError(f"{type(calc).__name__} does not support domain decomposition; "
                    "use ase_lsm.LatticeSolid")


class ParallelAtoms(Atoms):
    """ase.Atoms holding one rank's particles of a domain-decomposed system.

    Attributes: ``parallel = True``, ``comm`` (mpi4py communicator), ``domain``
    (:class:`~ase_lsm.parallel.decomposition.Decomposition`).
    """

    parallel = True

    def __init__(self, *args, comm=None, domain=None, **kwargs):
        self.comm = comm
        self.domain = domain
        super().__init__(*args, **kwargs)

    @property
    def calc(self):
        return self._calc

    @calc.setter
    def calc(self, calc):
        calc = _as_parallel_calculator(calc, self.comm)
        self._calc = calc
        if hasattr(calc, "set_atoms"):
            calc.set_atoms(self)

    @calc.deleter
    def calc(self):
        self._calc = None

    def copy(self):
        new = super().copy()
        new.comm, new.domain = self.comm, self.domain
        return new

    # ------------------------------------------------------------ global observables
    def get_global_number_of_atoms(self):
        return int(allreduce(self.comm, [len(self)], "sum")[0])

    def get_kinetic_energy(self):
        return float(allreduce(self.comm, [super().get_kinetic_energy()], "sum")[0])

    def get_number_of_degrees_of_freedom(self):
        return 3 * self.get_global_number_of_atoms()

    def sum_over_ranks(self, array):
        """Elementwise sum of a float array over all ranks (collective, uppercase)."""
        return allreduce(self.comm, array, "sum")

    # ------------------------------------------------------------- refused operations
    def _refuse(self, *args, **kwargs):
        raise NotImplementedError(
            "ParallelAtoms hold one rank's particles: adding, deleting or reordering "
            "particles would break the global ids; edit the serial Atoms before "
            "distribute()")

    __delitem__ = _refuse
    extend = _refuse
    append = _refuse
    pop = _refuse
    __iadd__ = _refuse

    def set_constraint(self, constraint=None):
        if constraint:
            raise NotImplementedError(
                "index-based ASE constraints break when particles migrate between "
                "ranks; hold particles with a per-particle array instead")
        super().set_constraint(constraint)


def distribute(atoms, comm=None, grid=None, root=None, balance="work"):
    """Keep this rank's part of ``atoms`` (collective; one rank: keep everything).

    Parameters
    ----------
    atoms : ase.Atoms
        The whole system, identical on every rank (each builds it), or, with ``root``,
        only on rank ``root`` (others may pass None; it is broadcast once).
    comm : mpi4py communicator, default MPI.COMM_WORLD
    grid : 3 ints or None
        Subdomains per axis, positive integers (numpy integers too), product = number
        of ranks; None chooses the grid that minimises the halo per rank for the box
        shape (z never cut in 2D). Anything else raises TypeError / ValueError naming
        the value.
    root : int or None
    balance : "work" (default), "count", "time" or None
        Load balancing by moving the slab bounds (LAMMPS' ``balance shift`` and
        ``fix balance ... shift``), never the grid. ``"count"``: the particles are
        distributed by equal slabs; the first evaluation moves the cuts to the
        quantiles of the particle count along each cut axis (once it knows the ghost
        halo a slab must exceed), and they follow the particles during the run:
        when the most loaded rank holds more than ``BALANCE_THRESHOLD`` times the
        least loaded one's particles, at most every ``BALANCE_EVERY`` evaluations,
        that evaluation rebuilds with moved cuts.
        ``"work"``: the same, with each particle weighted by its cost of a step:
        its own, and half of each interaction it takes part in (pair-list entries,
        touching contacts, intact bonds; each effect's cost in nanoseconds of a
        reference machine, ``bench balance --costs``). Starts as ``"count"``,
        checked first ``WORK_FIRST_CHECK`` evaluations after the start or a loaded
        state (the contacts of the run are then known), then every
        ``BALANCE_EVERY``. Deterministic: the weights follow from the state, not
        from timings. On a lattice it gives ``"count"``'s cuts; where some regions
        touch and others do not (a gouge, a settled pile under a gas) it puts fewer
        particles on the rank with the contacts.
        ``"time"``: the same as ``"count"``, with each rank's particles weighted by
        its measured busy time per particle (wall time minus the time blocked in
        MPI): for cores of unequal speed. None: equal slabs, never moved (as
        ESyS-Particle). Forces and trajectories are the same in every case, bit for
        bit (by global id): the decomposition only changes who computes what.

    Returns
    -------
    ParallelAtoms with the particles whose (wrapped) position lies in this rank's
    subdomain, all arrays kept; a fresh LatticeSolid attached to ``atoms`` moves along.
    The abort hook (``comm.install_abort_hook``) is installed by ``import
    ase_lsm.parallel`` already, when there is more than one rank.
    """
    comm = world() if comm is None else comm
    size, rank = comm.Get_size(), comm.Get_rank()
    install_abort_hook(comm)          # (already installed at import; idempotent)
    if grid is not None:
        grid = as_grid(grid)          # refused on every rank alike, before any message
    if root is not None:
        root = integer("distribute: root", root, minimum=0,
                       fix=f"root is the rank holding the system, 0 to {size - 1}")
        if root >= size:
            raise ValueError(f"distribute: root={root!r} but the job has {size} ranks; "
                             f"root is the rank holding the system, 0 to {size - 1}")
        atoms = comm.bcast(atoms if rank == root else None, root=root)   # setup only
    if isinstance(atoms, ParallelAtoms):
        raise TypeError("these atoms are already distributed")
    if atoms.constraints:
        raise NotImplementedError(
            "distribute() refuses ASE constraints: they store particle indices, which "
            "change when particles migrate between ranks")
    a = atoms.arrays
    n = len(atoms)
    if ID not in a:
        atoms.set_array(ID, np.arange(n, dtype=np.int64))
    ids = a[ID]
    chk = np.array([n, float(ids.sum()), float(np.abs(a["positions"]).sum())])
    lo = allreduce(comm, chk, "min")
    hi = allreduce(comm, chk, "max")
    if np.any(lo != hi):
        raise ValueError("distribute(atoms) got different systems on different ranks "
                         f"(N = {n} here): build the same Atoms on every rank, or pass "
                         "root=0 to broadcast rank 0's")
    if n and len(np.unique(ids)) != n:
        raise ValueError("atoms.arrays['lsm_id'] has duplicate ids")
    if balance not in BALANCE_MODES:
        raise ValueError(f"distribute: balance={balance!r}; use one of "
                         f"{', '.join(repr(m) for m in BALANCE_MODES)}")
    dom = decomposition_for(atoms, size, rank, grid)
    dom.balance = balance
    mine = np.flatnonzero(dom.owner(a["positions"]) == rank)
    pa = ParallelAtoms(cell=atoms.cell.copy(), pbc=atoms.pbc.copy(),
                       info=dict(atoms.info), comm=comm, domain=dom)
    pa.arrays = {name: np.ascontiguousarray(arr[mine]) for name, arr in a.items()}
    calc = atoms.calc
    if calc is not None:
        pa.calc = calc
    return pa
