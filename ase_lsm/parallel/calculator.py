"""ParallelLatticeSolid: LatticeSolid on one subdomain, with ghosts and migration.

Every rank runs the same script and the same ASE dynamics on the particles it owns
(``atoms.arrays`` of a :class:`~ase_lsm.parallel.ParallelAtoms`). Inside
``calculate()`` (asap3's ``ParallelPotential`` design):

1. one ``Allreduce(MAX)`` of [full preparation needed, any particle moved more than
   skin/2 since the last rebuild, commit wanted]: every rank takes the same branch;
2. if a step is to be committed (plain ASE dynamics), commit first (bond rows are
   renumbered by a migration);
3. rebuild (collective, only then): *migrate* particles whose position left the
   subdomain to the neighbour owning it - every array of ``atoms.arrays`` (positions,
   momenta, masses, radius, lsm_id, user arrays) and every bond row of a leaving
   particle travel with it; then *decorate with ghosts*: each neighbour is sent the
   ids, radii, masses and positions of the particles within the halo of its box;
   otherwise only the ghost positions are refreshed (one message per neighbour,
   posted before the flags reduction of step 1 and completed after it). A rank that
   sends and receives no particle at a migration leaves every runtime's state as it
   is (one count message per neighbour tells); on a single subdomain (one rank) no
   half-skin rebuild is done at all (``solo_shortcut``);
4. the serial kernels run on the local + ghost rows (``n_local`` rows first): bonds
   with a ghost end are evaluated on both ranks from bit-identical positions (ghosts
   carry the owner's raw coordinates; the kernels apply the minimum image as in
   serial), so both ranks stage the same breaks at the same evaluation; ghost forces
   are discarded (LAMMPS "newton off"), and such bonds and pairs count half their
   energy and virial on each side; body forces and walls act on the local rows;
5. one ``Allreduce(SUM)`` of [energies per effect, every runtime's
   ``reduce_local()`` (staged break energy and count, staged friction dissipation,
   force and energy of each wall), virial]: energy, stress, ``energy_released``, the
   broken-bond count and every wall's force and energy (``calc.walls``) are global on
   every rank, so loaders move the walls identically everywhere and the wall work
   booked from them agrees.

Effect state moves without the backend knowing what it is: every runtime's
:meth:`~ase_lsm.effects.base.Runtime.state` is made of blocks keyed by global ids
(``state.rows``); at a migration the rows of each block that touch leaving particles
go with them, and each rank keeps the rows it must hold (a bond or contact with an
owned end, its own particle rows). Values each runtime needs summed over ranks ride in
the one per-evaluation ``Allreduce(SUM)`` (``reduce_local``/``reduce_set``), values
that must agree (``agree``: a wall's position) in the ``Allreduce(MAX)`` of step 1.

Rotation (RotationalBond, RotationalFriction, RotationalVerlet): ghosts also carry the
orientation (refreshed with the positions, in the same message) and the committed
reference orientation ``_q_ref`` (at rebuilds; between them commit() swaps in the
orientations of the evaluation, the owner's for a ghost); torques of ghost rows are
discarded; a leaving particle's ``_q_ref`` travels with its rows at a migration. The
drift measures the local rows' rotations since the committed step
(``rotation_reference``), the evaluation the ghosts' (all of them after a rebuild).

Ghosts never enter ``atoms.arrays``: ``len(atoms)`` and ``get_forces()`` are the
rank's own particles. ``atoms.arrays["positions"]`` is a view of the first rows of the
calculator's local + ghost position buffer, so the per-step path copies nothing but
the ghost rows received.

Bond ownership rule: a rank holds every bond with at least one end it owns (sorted by
global id pair, like the serial table); a bond with both ends on other ranks is
dropped, and duplicates received during migration are merged (copies are identical
because both holders evaluate them identically).

Halo width (recomputed at every rebuild, global maximum):
``max(bond reach, 2 R_max) + skin`` with bond reach the largest ``r_break`` of an
intact breakable bond, or (unbreakable bonds) the longest intact bond at the previous
rebuild plus one skin; ``skin`` is the Verlet skin (default 0.3 R_min), which covers
the drift of two particles between rebuilds (half-skin rule). A halo at least as wide
as a subdomain is refused.
"""
import time
import zlib

import numpy as np

from ..calculator import LatticeSolid, LSMError, _STEP_CHANGES
from ..effects.base import add_ends
from ..errors import HaltRequested
from ..kernels.domain import take_rows
from ..kernels.integrate import NO_REFERENCE
from ..kernels.quaternion import relative_rotations
from ..lattice.particles import ID, RADIUS, QUAT, INERTIA_FACTOR
from ..state import NeighborList
from ..state import rows as keyed
from ..stability import gershgorin_load
from .comm import WAITED, allreduce, broadcast, reduce_to_root, world
from .decomposition import (BALANCE_BINS, BALANCE_EVERY, BALANCE_THRESHOLD,
                            WORK_FIRST_CHECK, balance_min_width, balanced_cuts)
from .exchange import Exchanger, layout_of

# the committed reference orientation of a migrating particle (RotationalFriction
# increments), sent with its atoms.arrays rows
_QREF = "__lsm_q_ref"
_BLOCKS = ("bond", "pair", "particle")
_EMPTY = np.zeros(0, dtype=np.int64)


class ParallelLatticeSolid(LatticeSolid):
    """LatticeSolid for a :class:`ParallelAtoms` (one subdomain per MPI rank).

    Takes the same parameters as :class:`~ase_lsm.LatticeSolid`; normally it is not
    built directly: assigning a fresh ``LatticeSolid`` to ``ParallelAtoms.calc``
    converts it. Every method that computes is collective: call it on every rank.

    Attributes
    ----------
    n_local, n_ghost : int
        Particles owned / ghost copies held at the last evaluation.
    halo : float [length]
        Ghost halo width of the last rebuild.
    nrebuilds : int
        Migrations + ghost rebuilds so far.
    exchanger : Exchanger
        Its ``bytes_sent`` counts this rank's communication (benchmarks).
    """

    routes_rotation = True     # orientations ride with the ghosts (see _decorate)
    #: on a single subdomain (one rank) skip the half-skin rebuilds (nothing to
    #: migrate, no ghost); False forces the general path (benchmarks, tests)
    solo_shortcut = True
    #: benchmarks: a barrier before each rebuild, its wait timed apart
    time_barrier = False
    #: post the per-step ghost refresh before the flags reduction (False: after it)
    overlap_refresh = True

    def __init__(self, effects, comm=None, **kwargs):
        super().__init__(effects, **kwargs)
        self._init_parallel(comm)

    def _init_parallel(self, comm=None):
        self.comm = comm
        self.domain = None
        self.exchanger = None
        self.n_local = 0
        self.n_ghost = 0
        self.halo = None
        self.nrebuilds = 0
        self._x_all = None
        self._f_all = None
        self._q_all = None      # orientations of local + ghost rows (rotational scenes)
        self._q_ref_load = None  # committed orientations by id, from a loaded state
        self._recvbuf = None
        self._export = None
        self._x_build_local = None
        self._rows_replaced = True   # the last migration changed the local rows
        self.t_comm = 0.0     # seconds in per-step messages and reductions (incl. wait)
        # rebuild cost (benchmarks): seconds in migration (particles and effect
        # state rows) and in decoration (ghost layer, rows_changed); migrations that
        # moved anything (a rank neither sending nor receiving particles skips)
        self.t_migrate = 0.0
        self.t_decorate = 0.0
        self.nmigrations = 0
        self.t_rebuild_wait = 0.0
        self._beyond_momenta = False
        self._ghosts_current = False  # (set by a collective check: see _agreed)
        # the drift's rotations of the local rows (rotation_reference)
        self._dq_all = None
        self._dq_for = None
        # load balancing (distribute(balance=...)): rebalances so far, the window
        # the busy time is measured over, and the cuts in effect from each step on
        # (a restored state puts back the cuts its particles were distributed by)
        self.nrebalances = 0
        self._bal_evals = 0
        self._bal_t0 = None
        self._bal_waited0 = 0.0
        self._bal_due = False
        self._bal_every = BALANCE_EVERY   # (doubled after an attempt that moved nothing)
        self._cut_log = None

    # ------------------------------------------------------------- collective ASE glue
    def check_state(self, atoms, tol=1e-15):
        return self._agreed(super().check_state(atoms, tol))

    def _agreed(self, changes):
        """This rank's ``changes`` made collective (one ``Allreduce``): every rank
        evaluates if any changed ("positions" and "inputs" are global; any other
        change elsewhere reaches this rank as "positions"), and learns whether
        anything but inputs outside the Atoms (a wall's position) changed
        anywhere; if not, the ghost rows' positions and orientations are current
        (``_ghosts_current``: the integrator's re-evaluation that follows refreshes
        none, unless it finds itself away from the committed state)."""
        flags = allreduce(self.comm, [1.0 if changes else 0.0,
                                      1.0 if "positions" in changes else 0.0,
                                      1.0 if "inputs" in changes else 0.0,
                                      float(super().changed_beyond_momenta(changes)),
                                      float(bool(set(changes) - {"inputs"}))],
                          "max")
        self._beyond_momenta = bool(flags[3])
        self._ghosts_current = bool(flags[0]) and not flags[4]
        # "positions" and "inputs" are global: the wall work booking (exact when no
        # particle moved anywhere) and the committed-positions flag agree on all ranks
        for name, flag in (("positions", flags[1]), ("inputs", flags[2])):
            if flag and name not in changes:
                changes.append(name)
        if flags[0] and not changes:
            changes = ["positions"]   # another rank changed: evaluate together
        return changes

    def input_changes(self, atoms):
        # this rank's observers changed only inputs outside the Atoms: its arrays
        # need no comparison; the answer stays collective (another rank's observers
        # may have changed more: see _agreed)
        self.sync(atoms)
        if self._snap is None:
            return self.check_state(atoms)
        return self._agreed(LatticeSolid.input_changes(self, atoms))

    def changed_beyond_momenta(self, changes):
        """On any rank, at the last (collective) :meth:`check_state`: the same
        answer on every rank."""
        return self._beyond_momenta

    def _reduce(self, values, op="sum"):
        return np.asarray(allreduce(self.comm, list(values), op), dtype=float)

    def _error(self, message):
        rank = self.comm.Get_rank() if self.comm is not None else 0
        return LSMError(f"rank {rank}: {message}")

    def _f_rows(self):
        return self._f_all

    def _warn_if_scattered(self, positions, ids):
        """Rank 0 alone judges its own rows (each rank's loops run over its own:
        their number and order set the cache misses) and warns."""
        if self.comm is None or self.comm.Get_rank() == 0:
            super()._warn_if_scattered(positions, ids)

    # --------------------------------------------------------------------- calculate
    def calculate(self, atoms=None, properties=("energy",),
                  system_changes=("positions",)):
        if atoms is None:
            raise ValueError("ParallelLatticeSolid.calculate needs the Atoms")
        if self.comm is None:
            self.comm = getattr(atoms, "comm", None) or world()
        full = self._f_all is None or bool(set(system_changes)
                                            - {"positions", "momenta", "inputs",
                                               "orientations"})
        if not full:
            self._sync_view(atoms)
            if "orientations" in system_changes and self.scene.rotational:
                # changed from outside (as serially: unit, and about z in 2D); an
                # error on one rank ends the job (comm's abort hook)
                self._validate_rotation(atoms)
        solo = self._solo()
        moved = full or (not solo and self._moved_half_skin(atoms))
        commit = self._autocommit_wanted(atoms, properties)
        agree = [v for rt in self.runtimes for v in rt.agree()]
        halt = self.halt_reason
        self.halt_reason = None
        # (bond and pair forces of the last evaluation taken again only if every
        # rank may: see LatticeSolid._reuse_interactions)
        at_committed = not full and self._at_committed(atoms, system_changes)
        reuse = self._reuse_interactions(properties, system_changes, at_committed)
        load = self._load(atoms)
        vec = [float(full), float(moved), float(commit), float(halt is not None)] \
            + agree + [-v for v in agree] + [float(not at_committed), float(not reuse),
                                             float(self._wants_energy())] \
            + [load, -load]
        t0 = time.perf_counter()
        # the ghost refresh travels during the flags reduction (every rank posts it
        # once decorated, whatever the flags decide: on a rebuild the rows received
        # are simply replaced), so a step synchronises once there, not twice; none
        # in an integrator's re-evaluation after its collective check found only
        # inputs changed (a loader moved a wall: the ghosts are those of the last
        # evaluation; the same decision on every rank)
        current = self._ghosts_current and self._refreshing and not full
        self._ghosts_current = False
        refresh = self._start_refresh(atoms) if (self._refresh_ready()
                                                 and not current) else None
        flags = allreduce(self.comm, vec, "max")
        self._bal_due = self._balance_due(flags[-2], -flags[-1])
        flags = flags[:-2]
        # the energy is summed over ranks: computed on every rank if any wants it
        # (an observer attached on one rank only must not get a partial sum)
        want_energy = bool(flags[-1] > 0)
        reuse = not flags[-2]
        at_committed = not flags[-3]     # (an orientation changed on one rank only)
        flags = flags[:-3]
        if at_committed:
            # a re-evaluation at the committed state (a loader moved a wall) hands
            # back the committed contact forces, as serially; a rebuild would
            # recompute them (round-off): the rebalance waits for the next step
            self._bal_due = False
        if refresh is not None:
            refresh_ok = not (flags[0] or flags[1])
            self.exchanger.finish_ghost_refresh(refresh, install=refresh_ok)
        self.t_comm += time.perf_counter() - t0
        if flags[3]:
            # the stability guard stops the run here, on every rank at once
            raise HaltRequested(halt or "another rank found a particle moving too "
                                "fast or non-finite forces (see its message)")
        if (self._peeking and self._f_all is not None and self.domain.neighbours
                and (flags[0] or flags[1])):
            # (a migration changes the rows of atoms.arrays on every rank: a peek
            # could not put them back; the same decision on every rank. A peek
            # that is the first evaluation prepares, as serially: nothing held
            # before depends on the rows)
            raise LSMError(
                "calc.peek under MPI at positions that need particles migrated and "
                "the ghosts rebuilt (a particle moved more than half the skin since "
                "the last rebuild, or the system changed): a peek cannot undo that. "
                "Evaluate first (atoms.get_forces() on every rank), then peek")
        flags = np.concatenate([flags[:3], flags[4:]])
        k = len(agree)
        if k and np.any(flags[3:3 + k] != -flags[3 + k:3 + 2 * k]):
            bad = [rt.effect for rt in self.runtimes if rt.agree()]
            raise LSMError(f"{', '.join(repr(getattr(e, 'label', e.name)) for e in bad)}"
                           ": a wall is at different positions on different ranks: "
                           "move walls on every rank (attach the loaders on every "
                           "rank, they then move it identically)")
        if flags[2]:
            self._refuse_autocommit()      # the same on every rank (global flag)
            self.commit()
        self._note_positions(system_changes)
        # rebuilt: new ghost rows; rows_new: the local rows themselves changed
        # (particles came or went), so the records of the evaluated state start anew
        if flags[0]:
            self._prepare_parallel(atoms)
            rebuilt = rows_new = True
        elif flags[1] or self._bal_due:
            self._rebuild(atoms)
            rebuilt, rows_new = True, self._rows_replaced
        else:
            # (the ghosts are current only if the positions and orientations are
            # the committed ones everywhere: an observer that said it changes only
            # inputs but moved particles gets the refresh; a collective decision)
            if refresh is None and not (current and at_committed):
                self._refresh_now(atoms)
            rebuilt = rows_new = False
        if self.scene.rotational:
            self._q_rows = self._q_all
            if self._q_ref is None or len(self._q_ref) != len(self._q_all):
                # (e.g. after a guard restore) rotations are measured from here, as
                # serially; every rank does this at the same evaluation
                self._q_ref = self._q_all.copy()
        want_e_atom = "energies" in properties
        want_vir = "stress" in properties
        n = self.n_local
        ctx = self._context(self._x_all, self._r_all, self._ids_all, self._tags_all, n,
                            want_e_atom, want_vir, "positions" not in system_changes,
                            masses=self._masses(atoms), want_energy=want_energy)
        ctx.want_stresses = "stresses" in properties
        ctx.at_committed = at_committed and not rebuilt
        _, parts = self._interactions_or_kept(
            ctx, reuse and not rebuilt,
            rebuild=None if solo and not rebuilt else rebuilt)
        if ctx.at_committed:
            self._committed_at = self.nevaluations   # (still the committed state)
        self._site_effects(ctx, parts)          # body forces, walls: local rows
        # the integrators' step: the snapshot and momenta records wait for sync(),
        # as serially (no per-step copies), unless the local rows changed
        defer = (self._deferring and self._snap is not None and not rows_new
                 and not set(system_changes) - _STEP_CHANGES)
        self._record_evaluation(atoms, momenta=not defer)
        names = list(parts)
        per_rt = [rt.reduce_local() for rt in self.runtimes]
        local = [v for vals in per_rt for v in vals]
        k = len(names)
        vec = np.zeros(k + len(local) + 6)
        vec[:k] = [parts[nm] for nm in names]
        vec[k:k + len(local)] = local
        vec[k + len(local):] = ctx.vir
        if ctx.want_energy or local:
            t0 = time.perf_counter()
            tot = allreduce(self.comm, vec, "sum")
            self.t_comm += time.perf_counter() - t0
        else:
            # a forces-only step with nothing staged to sum (no break, slip or wall
            # force can occur): energies and virial are not kept, so no reduction
            # (the same decision on every rank: the effects and flags are global)
            tot = vec
        parts = {nm: float(tot[i]) for i, nm in enumerate(names)}
        energy = 0.0
        for nm in names:
            energy += parts[nm]
        if ctx.want_energy and not np.isfinite(energy):
            raise LSMError("the energy is not finite: the run has gone unstable "
                           "(time step too large for the stiffness?)")
        off = k
        for rt, vals in zip(self.runtimes, per_rt):
            m = len(vals)
            if m:
                rt.reduce_set(tot[off:off + m])
                off += m
        ctx.vir = tot[off:off + 6]
        for rt in self.runtimes:
            rt.finish(ctx)
        self._results(atoms, energy, parts, ctx, e_atom_rows=n)
        if self._snap is None or rows_new or set(system_changes) - _STEP_CHANGES:
            self._snapshot(atoms)
        elif defer:
            self._dirty = True          # (completed by sync)
        else:
            self._update_snapshot(atoms)
        self._apply_after_load(atoms)

    def _refresh_ready(self):
        """The ghost layer exists (the same on every rank: decoration is
        collective)."""
        return (self.overlap_refresh and self._x_all is not None
                and getattr(self, "_export", None) is not None
                and bool(self.domain.neighbours))

    def _start_refresh(self, atoms):
        rot = self.scene.rotational
        if rot:
            q = atoms.arrays.get(QUAT)
            if q is not None and len(q) == self.n_local:
                self._q_all[:self.n_local] = q
        return self.exchanger.start_ghost_refresh(
            self._x_all, self._q_all if rot else None, self._export,
            self._ghost_slices, self._sendbuf, self._recvbuf)

    def _refresh_now(self, atoms):
        """Ghost positions (and orientations) refreshed, one message per neighbour."""
        rot = self.scene.rotational
        if rot:
            self._q_all[:self.n_local] = atoms.arrays[QUAT]
        if not self.domain.neighbours:
            return                  # (one subdomain: no ghost)
        t0 = time.perf_counter()
        if rot:     # orientations in the same message as the positions
            self.exchanger.ghost_state(self._x_all, self._q_all, self._export,
                                       self._ghost_slices, self._sendbuf,
                                       self._recvbuf)
        else:
            self.exchanger.ghost_positions(self._x_all, self._export,
                                           self._ghost_slices, self._sendbuf)
        self.t_comm += time.perf_counter() - t0

    def _sync_view(self, atoms):
        """Keep atoms.arrays['positions'] a view of the local rows of the buffer."""
        if self._x_all is None:
            return
        x = atoms.arrays["positions"]
        if x.base is not self._x_all:
            if x.shape != (self.n_local, 3):
                raise LSMError("the number of local particles changed outside the "
                               "calculator: add or remove particles before distribute()")
            self._x_all[:self.n_local] = x
            atoms.arrays["positions"] = self._x_all[:self.n_local]

    def _moved_half_skin(self, atoms):
        return self._moved_beyond(self._x_build_local, atoms.arrays["positions"],
                                  0.5 * self.skin)

    def _solo(self):
        """One subdomain (no neighbour: one rank): no ghost, nothing can migrate, so
        no rebuild is ever needed; the pair list keeps the serial half-skin rule."""
        return (self.solo_shortcut and self.domain is not None
                and not self.domain.neighbours)

    def rotation_reference(self, q):
        # the drift turns the local rows and measures their rotations into the
        # first rows of a buffer over local + ghost rows; the evaluation adds the
        # ghosts' once they are refreshed (_rotations_given), unless a rebuild
        # changed the rows in between (then the law computes them all)
        qr, n = self._q_ref, self.n_local
        if (not self.scene.rotational_contacts or qr is None or self._q_all is None
                or len(qr) != len(self._q_all) or q.shape != (n, 4)):
            return None
        if self._dq_all is None or self._dq_all.shape != qr.shape:
            self._dq_all = np.empty(qr.shape)
        self._dq_for = (qr, q)
        return qr[:n], self._dq_all[:n]

    def _rotations_given(self):
        t, given = self._turned, self._dq_for
        self._dq_for = None
        if (t is None or given is None or given[0] is not self._q_ref
                or given[1] is not t[1] or self._dq_all is None
                or t[2].base is not self._dq_all
                or len(self._q_ref) != len(self._q_all)):
            return None
        n = self.n_local
        relative_rotations(self._q_all[n:], self._q_ref[n:], self._dq_all[n:])
        return self._dq_all

    def skin_reference(self, x):
        # the rebuild test compares the local rows with their positions at the last
        # rebuild (on one subdomain: the pair list's, as serially)
        if self._solo():
            return super().skin_reference(x)
        xb = self._x_build_local
        return xb if xb is not None and xb.shape == x.shape else NO_REFERENCE

    # ---------------------------------------------------------------- preparation
    def _prepare_parallel(self, atoms):
        self.domain = getattr(atoms, "domain", None)
        if self.domain is None:
            raise TypeError("ParallelLatticeSolid needs a ParallelAtoms: "
                            "atoms = ase_lsm.parallel.distribute(atoms)")
        if self.exchanger is None:
            self.exchanger = Exchanger(self.comm, self.domain.neighbours)
        self._validate(atoms)
        a = atoms.arrays
        r = a[RADIUS]
        z = a["positions"][:, 2]
        n = len(atoms)
        g = allreduce(self.comm, [r.max() if n else -np.inf, -r.min() if n else -np.inf,
                                  z.max() if n else -np.inf, -z.min() if n else -np.inf],
                      "max")
        self.r_max, self.r_min = float(g[0]), float(-g[1])
        if self.dim == 2 and g[2] != -g[3]:
            raise ValueError("a 2D model needs every particle at the same z; got z in "
                             f"[{-g[3]}, {g[2]}] across ranks")
        if self.scene.pair_laws and self.nlist is None:
            self.nlist = NeighborList(self._default_skin(self.r_min))
        # the pair list keeps its skin (the migration test must use it: a skin
        # recomputed from radii changed since would let particles move past it)
        self.skin = self.nlist.skin if self.nlist is not None \
            else self._default_skin(self.r_min)
        first = self._loaded is None and (self._cut_log is None
                                          or self._cut_log[0] is not self.domain)
        if self._loaded is not None:
            # committed orientations by id (migrated with the particles below)
            part = self._loaded["particle"]
            if "q_ref" in part:
                self._q_ref_load = (part["id"], part["q_ref"])
            self._after_load = self._loaded
            self._loaded = None
            self._restore_cuts()
        self._migrate(atoms, full=True)
        self._check_order(atoms)            # (this rank's rows, after migration)
        # ghosts first (a bond table is made over local + ghost rows: both holders of
        # a boundary bond see the same pairs), then the effects, then the halo their
        # state needs
        self._decorate(atoms, self._halo())
        ctx = self._rows_context(atoms)
        for rt in self.runtimes:
            rt.prepare(ctx)
        if first:
            self._balance_at_start(atoms)
        self._decorate(atoms, self._halo())
        self._log_cuts()
        if getattr(self.domain, "balance", None) == "work":
            # (by work: the first check once the pair list and the contacts of the
            # first steps are known, after a loaded state too, not BALANCE_EVERY
            # evaluations on)
            self._bal_every = WORK_FIRST_CHECK
        self._start_window()

    # ----------------------------------------------------------- load balancing
    #: balance="work": a particle's own cost of a step (integration, body forces,
    #: walls, records), without and with rotation, and a pair-list entry's (the
    #: contact loop's distance test and the list's upkeep at rebuilds), nanoseconds
    #: of the reference machine (``bench balance --costs``, docs/benchmarks.md, two
    #: runs: 17-35 ns in the grain scenes, 7-12 in the lattices; 41-47 rotating;
    #: 5-19 + 8-13 ns per entry)
    particle_ns = 20.0
    rot_particle_ns = 45.0
    pair_ns = 16.0

    def _work(self):
        """The local rows' weights for balance="work": each particle's cost of a
        step, with half of each interaction's it takes part in (pair-list entries,
        and what each runtime adds: touching contacts, intact bonds), nanoseconds of
        the reference machine. From the last evaluation's pair list and the
        committed state."""
        n = self.n_local
        w = np.full(n, self.rot_particle_ns if self.scene.rotational
                    else self.particle_ns)
        nl = self.nlist
        if nl is not None and nl.x_build is not None:
            m = nl.npairs
            add_ends(w, nl.pi[:m], nl.pj[:m], self.pair_ns)
        for rt in self.runtimes:
            rt.add_work(w, n)
        return w

    def _load(self, atoms):
        """This rank's load for the balancing decision (0 without balancing): its
        particle count, its work (only at an evaluation that checks the balance:
        0 at the others), or its busy seconds since the last rebalance."""
        mode = getattr(self.domain, "balance", None)
        if mode is None or self._bal_t0 is None or not self.domain.neighbours:
            return 0.0
        if mode == "count":
            return float(len(atoms))
        if mode == "work":
            checks = (self._bal_evals + 1 >= self._bal_every and not self._peeking
                      and self._f_all is not None)   # (not before a full preparation)
            return float(self._work().sum()) if checks else 0.0
        return self._busy()

    def _busy(self):
        """Seconds this rank computed since the window started: wall time minus the
        time it was blocked in MPI (reductions and message waits: waiting for the
        other ranks, wherever the run synchronises)."""
        return ((time.perf_counter() - self._bal_t0)
                - (WAITED[0] - self._bal_waited0))

    def _start_window(self):
        self._bal_evals = 0
        self._bal_t0 = time.perf_counter()
        self._bal_waited0 = WAITED[0]

    def _balance_due(self, lmax, lmin):
        """Rebalance at this evaluation? The same answer on every rank (the loads'
        max and min come from the flags reduction; the counter advances in step)."""
        self._bal_evals += 1
        mode = getattr(self.domain, "balance", None)
        if (mode is None or self._peeking or self._bal_t0 is None
                or not self.domain.neighbours):
            return False
        if self._bal_evals < self._bal_every:
            return False
        if mode == "work" and not lmax > BALANCE_THRESHOLD * lmin:
            # (the work is summed only at a check: the next is BALANCE_EVERY
            # evaluations on)
            self._bal_evals = 0
            self._bal_every = BALANCE_EVERY
        return lmax > 0.0 and lmax > BALANCE_THRESHOLD * lmin

    def _rebalance(self, atoms, mode=None, halo=None):
        """Move the slab bounds to the weighted quantiles of the particles
        (collective): each rank histograms its particles along every cut axis,
        weighted by its load per particle (``mode``: "count", "work" (each particle
        its own weight, :meth:`_work`) or "time", default the domain's), rank 0 sums
        them and places the cuts (:func:`balanced_cuts`,
        slabs wider than ``halo``-based limits, default the last rebuild's), every
        rank installs what rank 0 broadcasts, unless a particle's new owner would
        not be a neighbour of its rank (then the cuts stay: checked collectively).
        The migration that follows moves the particles. Returns True if the cuts
        moved; after an attempt that moved nothing, the next waits twice as long
        (up to 16 x ``BALANCE_EVERY`` evaluations)."""
        dom = self.domain
        mode = mode or dom.balance
        halo = (self.halo or 0.0) if halo is None else halo
        a = atoms.arrays
        x = a["positions"]
        n = len(x)
        # (by work each particle its own weight; else one per rank)
        if mode == "work":
            weights, w = self._work(), 1.0
        else:
            weights, w = None, 1.0 if mode == "count" else self._busy() / max(n, 1)
        axes = [d for d in range(3) if dom.grid[d] > 1]
        # the histograms' ranges: [0, L) on a periodic axis, the particles' present
        # extent on an open one (they may have left the box of the distribution)
        coords = {d: dom.coordinate(x, d) for d in axes}
        ext = allreduce(self.comm, [v for d in axes for v in (
            coords[d].max() if n else -np.inf, -coords[d].min() if n else -np.inf)],
            "max")
        ranges = [None] * 3
        for j, d in enumerate(axes):
            lo, hi = -ext[2 * j + 1], ext[2 * j]
            if not dom.per[d] and np.isfinite(hi) and np.isfinite(lo) and hi > lo:
                ranges[d] = (float(lo), float(hi))
        local = np.zeros(len(axes) * BALANCE_BINS)
        for j, d in enumerate(axes):
            lo, hi = ranges[d] or (dom.cuts[d][0], dom.cuts[d][-1])
            h, _ = np.histogram(np.clip(coords[d], lo, hi), bins=BALANCE_BINS,
                                range=(lo, hi), weights=weights)
            local[j * BALANCE_BINS:(j + 1) * BALANCE_BINS] = h * w
        total = reduce_to_root(self.comm, local)
        cuts = None
        if total is not None:
            hist = [None] * 3
            for j, d in enumerate(axes):
                hist[d] = total[j * BALANCE_BINS:(j + 1) * BALANCE_BINS]
            r_max = self.r_max if self.r_max is not None else 0.0
            # (a particle may be up to half a skin out of its box at a rebuild:
            # the halo, wider than the skin, is the cuts' margin)
            cuts = balanced_cuts(dom, hist, BALANCE_BINS,
                                 balance_min_width(r_max, halo), ranges, margin=halo)
        cuts = broadcast(self.comm, cuts)
        moved = False
        if cuts is not None:
            before = dom.layout()
            dom.set_cuts(cuts)
            own = dom.owner(x) if n else np.zeros(0, dtype=np.int64)
            far = bool(np.any((own != dom.rank) & ~np.isin(own, dom.neighbours)))
            if allreduce(self.comm, [float(far)], "max")[0] > 0:
                dom.set_layout(before)          # (the same on every rank)
            else:
                moved = True
                self.nrebalances += 1
                if self._cut_log is not None and self._cut_log[0] is dom:
                    self._log_cuts(self.nsteps + 1)
        self._bal_every = (BALANCE_EVERY if moved else
                           min(2 * max(self._bal_every, BALANCE_EVERY),
                               16 * BALANCE_EVERY))
        self._start_window()
        return moved

    def _balance_at_start(self, atoms):
        """At the first preparation: the cuts to the particle-count quantiles (in
        every balancing mode), now that the ghost halo a slab must exceed is known;
        a few passes of rebalance and migration (a pass moves a cut at most to near
        its neighbours)."""
        dom = self.domain
        if dom.balance is None or not dom.neighbours:
            return
        for _ in range(8):
            n = float(len(atoms))
            g = allreduce(self.comm, [n, -n, self._local_reach()], "max")
            if not g[0] > BALANCE_THRESHOLD * -g[1]:
                break                        # (even enough: the cuts stay)
            halo = max(g[2], 2.0 * self.r_max) + self.skin
            if not self._rebalance(atoms, mode="count", halo=halo):
                break
            self._migrate(atoms)
        self._bal_every = BALANCE_EVERY

    def _log_cuts(self, step=None):
        """Record the cuts in effect from ``step`` on (the first preparation: its
        cuts, from step 0)."""
        dom = self.domain
        entry = (0 if step is None else step, dom.layout())
        if step is None:
            if self._cut_log is None or self._cut_log[0] is not dom:
                self._cut_log = (dom, [entry])
            return
        log = self._cut_log[1]
        while log and log[-1][0] >= entry[0]:
            log.pop()
        log.append(entry)

    def _restore_cuts(self):
        """Before a loaded state's full preparation: the cuts in effect at its step
        (its particles were distributed by them; a guard's snapshot is restored
        whole on every rank). Only for the decomposition the log was made for."""
        log = self._cut_log
        dom = self.domain
        if log is None or log[0] is not dom:
            return
        entries = [e for e in log[1] if e[0] <= self.nsteps] or log[1][:1]
        dom.set_layout(entries[-1][1])
        log[1][:] = entries

    def _default_skin(self, r_min):
        """Without a pair law there is no pair list: the skin is only the ghost
        halo's margin, which sets how often particles are migrated and ghosts
        rebuilt. Its default is then 0.6 R_min (LAMMPS' lj default of 0.3 sigma,
        with sigma = 2 R) instead of the pair list's 0.3 R_min. On the moving 2D
        benchmark (2 ranks of 256 x 256, ``parallel.bench --moving``) that is 9
        rebuilds in 200 steps instead of 28, for 9% more ghosts."""
        if self._skin_arg is None and not self.scene.pair_laws:
            return 0.6 * r_min
        return super()._default_skin(r_min)

    def _rows_context(self, atoms):
        return self._context(self._x_all, self._r_all, self._ids_all, self._tags_all,
                             self.n_local, masses=self._masses(atoms))

    def _rebuild(self, atoms):
        if self.time_barrier:
            # benchmarks: ranks arrive at different times (the OS); wait here so that
            # t_migrate / t_decorate are the rebuild's own cost (t_rebuild_wait)
            t0 = time.perf_counter()
            self.comm.Barrier()
            self.t_rebuild_wait += time.perf_counter() - t0
        if self._bal_due:
            self._rebalance(atoms)
        self._migrate(atoms)
        t0 = time.perf_counter()
        self._decorate(atoms, self._halo(self._reach_global))
        self.t_decorate += time.perf_counter() - t0

    def _check_halo(self, halo):
        w = self.domain.min_width()
        if not halo < w:
            raise LSMError(
                f"the ghost halo {halo:.6g} (bond reach or contact range 2 R_max, plus "
                f"skin {self.skin:.6g}) is not smaller than the subdomain width "
                f"{w:.6g} ({self.domain.describe()}): use fewer ranks along that axis "
                "(distribute(atoms, grid=...)), a larger system, or a smaller skin")
        return halo

    def _local_reach(self):
        ctx = self._context(np.zeros((0, 3)), None, None, None, 0)
        return max([rt.reach(ctx) for rt in self.runtimes], default=0.0)

    def _halo(self, reach=None):
        """Global max of the effects' reach (at least 2 R_max), plus the skin;
        ``reach``: that global max already reduced (a rebuild: in the migration's
        reduction)."""
        if reach is None:
            reach = allreduce(self.comm, [self._local_reach()], "max")[0]
        halo = max(reach, 2.0 * self.r_max) + self.skin
        narrow = self.skin > 0.3 * self.r_min and not halo < self.domain.min_width()
        if narrow and self._skin_arg is None and not self.scene.pair_laws:
            # the wider no-pair default does not fit this subdomain: the pair list's
            # default 0.3 R_min then (the same decision on every rank: the reach,
            # radii and subdomain widths are global)
            self.skin = 0.3 * self.r_min
            halo = max(reach, 2.0 * self.r_max) + self.skin
        return self._check_halo(halo)

    # ------------------------------------------------------------------ migration
    def _migrate(self, atoms, full=False):
        """Send particles (all arrays) and the effect state rows that touch them to
        their new owners.

        First one count message per neighbour (particles leaving to it). A rank that
        sends and receives no particle keeps its arrays and every runtime's state as
        they are (nothing it holds changes: a bond or contact is held by the owner of
        an end, and no end changed owner here), so it calls no ``state()`` /
        ``load_state()``; the rows exchange then runs only between neighbours with
        traffic in either direction. ``full`` (a full preparation, e.g. after a loaded
        state): always merge and re-install every runtime's blocks.
        """
        t_start = time.perf_counter()
        self._rows_replaced = True
        dom = self.domain
        a = atoms.arrays
        x = a["positions"]
        ids = a[ID]
        nbrs = dom.neighbours
        if nbrs:
            own = dom.owner(x)
            leave = own != dom.rank
        else:
            own = None
            leave = np.zeros(len(ids), dtype=bool)
        any_leave = bool(leave.any())
        if any_leave:
            bad = leave & ~np.isin(own, nbrs)
            if bad.any():
                k = np.flatnonzero(bad)[0]
                raise LSMError(
                    f"particle {ids[k]} (global id) at {x[k].tolist()} moved from rank "
                    f"{dom.rank} past a neighbouring subdomain (to rank {own[k]}) "
                    "between two rebuilds: the run is unstable or the time step too "
                    "large")
        lay_p = layout_of(a)
        names = ",".join(f"{lay[0]}:{lay[1].str}{lay[2]}" for lay in lay_p)
        sig = [len(lay_p), sum(lay[3] for lay in lay_p), zlib.crc32(names.encode())]
        # (with the effects' reach: its global maximum does not change by
        # migrating, every row being held somewhere before and after)
        g = allreduce(self.comm, sig + [-v for v in sig] + [self._local_reach()],
                      "max")
        self._reach_global = float(g[6])
        if np.any(g[:3] != -g[3:6]):
            raise LSMError("ranks hold different per-particle arrays (here: "
                           f"{sorted(a)}): set arrays on every rank, e.g. call "
                           "atoms.set_momenta on all ranks, not only on rank 0")
        rot = self.scene.rotational
        pa = a
        if rot:
            # committed reference orientations of the local rows travel with them
            pa = dict(a)
            pa[_QREF] = self._local_q_ref(atoms)
            lay_p = layout_of(pa)
        prow = {q: np.flatnonzero(own == q) if any_leave else _EMPTY for q in nbrs}
        if nbrs and not full:
            n_in = self.exchanger.counts({q: [len(prow[q])] for q in nbrs})
            active = [q for q in nbrs if len(prow[q]) or n_in[q][0]]
        else:
            active = list(nbrs)
        if not active and not full:
            if rot:
                self._q_ref = pa[_QREF]
            self._rows_replaced = False     # the same particles in the same rows
            self.n_local = len(atoms)
            self.t_migrate += time.perf_counter() - t_start
            return
        self.nmigrations += 1
        # every runtime's keyed blocks (the same structure on every rank); one that
        # moves its rows itself (``migrates_rows``: a contact table) hands over only
        # the rows that travel (its blocks are None here)
        piece = [bool(rt.migrates_rows) and not full for rt in self.runtimes]
        states = [None if p else rt.state() for rt, p in zip(self.runtimes, piece)]
        if full:
            for rt, st in zip(self.runtimes, states):
                # (every kept block of a runtime that moves rows must be one it
                # moves: the others would neither travel nor be re-installed)
                other = [k for k in _BLOCKS if k in st and rt.migrates_rows
                         and k not in rt.migrates_rows]
                if other:
                    raise TypeError(
                        f"{type(rt).__name__}.migrates_rows = {rt.migrates_rows!r} "
                        f"but its state() also holds {other} blocks: list every "
                        "kind it holds, or none")
        blocks_of = [[(kind, None) for kind in rt.migrates_rows] if p else
                     [(kind, st[kind]) for kind in _BLOCKS if kind in st]
                     for rt, st, p in zip(self.runtimes, states, piece)]
        flat = [(r, kind, blk) for r, bl in enumerate(blocks_of) for kind, blk in bl]
        gone_all = ids[leave]
        layouts = [lay_p]
        touched = []
        send = {q: [(pa, prow[q])] for q in active}
        for r, kind, blk in flat:
            if blk is None:
                # the runtime's rows touching every leaving particle, found once;
                # each neighbour gets those touching the particles it receives
                part = self.runtimes[r].state_touching(kind, gone_all)
                layouts.append(layout_of(part))
                touched.append(None)
                t_all = np.arange(keyed.nrows(part))
                for q in active:
                    t = t_all
                    if len(t) and len(active) > 1:
                        t = t[keyed.touching(kind, part, ids[prow[q]])]
                    send[q].append((part, t))
                continue
            layouts.append(layout_of(blk))
            tb = keyed.touching(kind, blk, gone_all) if any_leave \
                else np.zeros(keyed.nrows(blk), dtype=bool)
            touched.append(tb)
            t_all = np.flatnonzero(tb)
            for q in active:
                t = t_all
                if len(t) and len(active) > 1:
                    t = t[keyed.touching(kind, keyed.take(blk, t), ids[prow[q]])]
                send[q].append((blk, t))
        got = self.exchanger.rows_sized(send, layouts, neighbours=active)
        stay = ~leave
        qr = pa.get(_QREF)
        self._rows_replaced = full or any_leave or any(
            len(got[q][0].get(ID, ())) for q in active)
        if any_leave or any(len(got[q][0].get(ID, ())) for q in active):
            keep = np.flatnonzero(stay)     # (one index for every array: boolean
            n_keep = len(keep)              # masks of 2D arrays took ~0.3 ms each)
            for name in list(pa):
                incoming = [got[q][0][name] for q in active]
                old = pa[name]
                merged_p = np.empty((n_keep + sum(len(g) for g in incoming),)
                                    + old.shape[1:], dtype=old.dtype)
                take_rows(old, keep, merged_p[:n_keep])
                at = n_keep
                for g in incoming:
                    merged_p[at:at + len(g)] = g
                    at += len(g)
                if name == _QREF:
                    qr = merged_p
                else:
                    a[name] = merged_p
        if rot:
            self._q_ref = qr           # local rows only until _decorate adds ghosts
        mine = a[ID]
        changed = [full] * len(self.runtimes)
        for b, (r, kind, blk) in enumerate(flat):
            recv = [got[q][1 + b] for q in active]
            n_recv = sum(keyed.nrows(x) for x in recv)
            if blk is None:
                if n_recv:
                    self.runtimes[r].receive_rows(kind, recv)
                continue
            if not (n_recv or touched[b].any() or full):
                continue
            changed[r] = True
            if kind == "particle":
                own_rows = keyed.take(blk, np.flatnonzero(~touched[b])) \
                    if touched[b].any() else blk
                states[r][kind] = keyed.concat([own_rows] + recv)
            elif kind == "bond":   # a rank holds every bond with an owned end
                drop = np.zeros(len(touched[b]), dtype=bool)
                t = np.flatnonzero(touched[b])
                if len(t):
                    drop[t] = ~keyed.touching(kind, keyed.take(blk, t), mine)
                if full:
                    drop |= ~keyed.touching(kind, blk, mine)
                states[r][kind] = keyed.update(kind, blk, recv, drop)
            else:   # contacts: attached to the pair list by key, in any order
                states[r][kind] = keyed.extend(kind, blk, recv)
        for rt, st, bl, ch in zip(self.runtimes, states, blocks_of, changed):
            if bl and ch:
                rt.load_state(st)
        self.n_local = len(atoms)
        self.t_migrate += time.perf_counter() - t_start

    def _local_q_ref(self, atoms):
        """Committed orientations of the local rows (before a migration)."""
        a = atoms.arrays
        n0 = len(a[ID])
        if self._q_ref_load is not None:
            fid, fq = self._q_ref_load
            self._q_ref_load = None
            pos = self._local_rows(fid, a[ID])
            if pos is not None:
                return np.ascontiguousarray(fq[pos])
        qr = self._q_ref
        if (qr is not None and len(qr) >= n0 and self._x_all is not None
                and len(qr) == len(self._x_all)):
            return qr[:n0].copy()
        return a[QUAT].copy()

    # --------------------------------------------------------------------- ghosts
    def _decorate(self, atoms, halo):
        """Rebuild the ghost layer of width ``halo``; reset buffers and lists."""
        dom = self.domain
        a = atoms.arrays
        n = len(atoms)
        xl = np.ascontiguousarray(a["positions"])
        export = dom.export_lists(xl, halo)
        mine = {"ids": a[ID], "mass": self._masses(atoms), "positions": xl,
                "radius": a[RADIUS], "tags": atoms.get_tags().astype(np.int64)}
        rot = self.scene.rotational
        if rot:
            # ghosts carry the orientation and the committed reference orientation
            # (rotational friction increments); the latter changes only at commit(),
            # where every holder swaps in the orientations it evaluated
            qr = self._q_ref
            mine["quat"] = np.ascontiguousarray(a[QUAT])
            mine["q_ref"] = (np.ascontiguousarray(qr[:n]) if qr is not None
                             and len(qr) >= n else mine["quat"].copy())
        lay = layout_of(mine)
        got = self.exchanger.rows_sized({q: [(mine, export[q])] for q in dom.neighbours},
                                        [lay])
        xs, rs, ids, ms, ts = [xl], [a[RADIUS]], [a[ID]], [mine["mass"]], [mine["tags"]]
        qs, qrs = ([mine["quat"]], [mine["q_ref"]]) if rot else ([], [])
        slices = {}
        off = n
        for q in dom.neighbours:
            gq = got[q][0]
            m = len(gq["ids"])
            slices[q] = slice(off, off + m)
            off += m
            xs.append(gq["positions"])
            rs.append(gq["radius"])
            ids.append(gq["ids"])
            ms.append(gq["mass"])
            ts.append(gq["tags"])
            if rot:
                qs.append(gq["quat"])
                qrs.append(gq["q_ref"])
        if (self._x_all is not None and len(self._x_all) == off and n == off
                and np.shares_memory(xl, self._x_all)):
            pass            # no ghosts, same rows (one rank): keep the buffer
        else:
            self._x_all = np.ascontiguousarray(np.concatenate(xs))
        self._r_all = np.ascontiguousarray(np.concatenate(rs))
        self._ids_all = np.ascontiguousarray(np.concatenate(ids), dtype=np.int64)
        self._m_all = np.ascontiguousarray(np.concatenate(ms))
        self._tags_all = np.ascontiguousarray(np.concatenate(ts))
        self._tags = self._tags_all
        a["positions"] = self._x_all[:n]
        self.n_local, self.n_ghost = n, off - n
        self._export = export
        self._ghost_slices = slices
        self._sendbuf = {q: np.empty((len(export[q]), 3)) for q in dom.neighbours}
        self._f_all = np.zeros((off, 3))
        self._f = self._f_all[:n]
        if rot:
            self._q_all = np.ascontiguousarray(np.concatenate(qs))
            self._q_ref = np.ascontiguousarray(np.concatenate(qrs))
            self._q_rows = self._q_all
            self._tq_all = np.zeros((off, 3))
            self._tq = self._tq_all[:n]
            self._sendbuf = {q: np.empty((len(export[q]), 7)) for q in dom.neighbours}
            self._recvbuf = {q: np.empty((slices[q].stop - slices[q].start, 7))
                             for q in dom.neighbours}
        self._x_build_local = xl.copy()
        self.halo = halo
        self.nrebuilds += 1
        if self.nlist is not None:
            self.nlist.x_build = None
        self._relink = True
        ctx = self._rows_context(atoms)
        for rt in self.runtimes:
            rt.rows_changed(ctx)

    def _pairs_built(self, n_local):
        """Keep only pairs with a local end (pi < pj, locals are the first rows)."""
        nl = self.nlist
        m = nl.npairs
        keep = nl.pi[:m] < n_local
        k = int(keep.sum())
        if k < m:
            pi = nl.pi[:m][keep]
            pj = nl.pj[:m][keep]
            nl.pi[:k] = pi
            nl.pj[:k] = pj
            nl.npairs = k

    # ------------------------------------------------------------- state, bounds
    def _held_rows(self, s, ids=None):
        if ids is None:
            return s
        out = dict(s)
        for kind in _BLOCKS:
            if kind in s:
                out[kind] = keyed.take(s[kind], np.flatnonzero(
                    keyed.touching(kind, s[kind], ids)))
        return out

    def _installs_pairs(self):
        return False      # the pair list is per rank: rebuilt at the first evaluation

    def _pair_state(self, ids):
        return None       # (its rows index local + ghost rows of this rank only)

    def _invalidate(self):
        super()._invalidate()
        self._f_all = None          # full re-preparation at the next evaluation

    def stability_bound(self, atoms):
        """Global Gershgorin time step bound (collective); (dt, global id)."""
        if self._snap is None or self._f_all is None:
            self.get_forces(atoms)
        inertia = None
        if self.scene.rotational:
            inertia = INERTIA_FACTOR[self.dim] * self._m_all * self._r_all ** 2
        ctx = self._rows_context(atoms)
        load = gershgorin_load(self._springs(ctx), self._m_all, inertia,
                               self._pair_rows(ctx), self._r_all)[:self.n_local]
        if len(load):
            k = int(np.argmax(load))
            mine = np.array([load[k], float(self._ids_all[k])])
        else:
            mine = np.array([-np.inf, -1.0])
        allv = np.empty(2 * self.comm.Get_size())
        self.comm.Allgather(mine, allv)
        allv = allv.reshape(-1, 2)
        best = allv[np.lexsort((allv[:, 1], -allv[:, 0]))[0]]
        if not best[0] > 0:
            return np.inf, -1
        return 2.0 / np.sqrt(best[0]), int(best[1])

    def global_sum(self, value):
        """Sum of a local scalar over all ranks (collective)."""
        return float(allreduce(self.comm, [value], "sum")[0])

    def global_sums(self, values):
        """Element-wise sums of local scalars over all ranks (one collective)."""
        return np.asarray(allreduce(self.comm, list(values), "sum"), dtype=float)

    def row_positions(self, atoms):
        x = self._x_all
        return x if x is not None and len(x) >= len(atoms) else atoms.arrays["positions"]

    @property
    def ghost_ids(self):
        return self._ids_all[self.n_local:] if self._ids_all is not None else None
