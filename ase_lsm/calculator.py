"""LatticeSolid: the lattice solid model as an ASE calculator (orchestration only).

The calculator owns no physics. Each listed effect has a runtime half
(:mod:`ase_lsm.effects.base`) that owns its state (the bond table, contact history,
a wall's position) and answers the protocol's hooks; the calculator iterates over
them in a fixed order (bond, pair, particle, wall) and keeps only what they share:

* the Verlet pair list ``nlist`` (only if a pair effect is listed) and the map from
  pair rows to bond rows;
* the force (and torque) buffers, the snapshot ASE's cache compares, whether the
  momenta of the last evaluation were non-zero (auto-commit), the orientations at
  the last committed step (rotational scenes), the last evaluation's bond and pair
  forces once loaders move walls, and the counters ``nsteps``, ``nevaluations``,
  ``energy_damped``.

Evaluation and commitment are separate. ``calculate()`` reads the committed state and
stages what it found (a bond beyond r_break exerts no force at that evaluation and is
proposed as broken); ``commit()`` makes the proposals permanent and counts a step.
ASE calls ``calculate()`` at trial positions too (finite-difference forces, repeated
queries): those never change state. ``commit()`` is called once per step by
:class:`ase_lsm.md.LSMVerlet` (or by any custom integrator). Under plain ASE dynamics it
happens automatically: a *force* request at new positions for atoms that carry non-zero
(or changed) momenta commits the previous evaluation's proposals, which is what ASE's
VelocityVerlet does each step. Energy-only requests (ASE's finite-difference forces)
and motionless systems (optimisers) never commit. See ARCHITECTURE.md.

Public state: :meth:`LatticeSolid.state_dict` / :meth:`LatticeSolid.load_state_dict`
(exact round trip, keyed by global ids) and :meth:`LatticeSolid.peek` (an evaluation
that leaves no trace).
"""
import math
import sys
import warnings

import numpy as np
from ase.calculators.calculator import (Calculator, all_changes,
                                        PropertyNotImplementedError)

from .effects.base import Context, _copy
from .errors import LSMError, LSMPerformanceWarning
from .heap import keep_step_temporaries
from .kernels.geometry import finite_and_planar
from .kernels.neighbors import bond_csr, mark_bonded_pairs, max_displacement2
from .kernels.integrate import (NO_REFERENCE, any_nonzero, any_nonzero_xy,
                                same_positions, same_values, rotational_kinetic,
                                translational_kinetic)
from .lattice.order import scattered
from .lattice.particles import ID, RADIUS, DIM, QUAT, OMEGA, moment_of_inertia
from .scene import Scene
from .stability import gershgorin_load
from .state import BondTable, NeighborList, geometry_of
from .state.neighbors import PAIR_INDEX

__all__ = ["LatticeSolid", "LSMError"]

# evaluations at changed positions (momenta, moved walls) that need no re-preparation
_STEP_CHANGES = {"positions", "momenta", "inputs", "orientations"}
#: the evaluation order of effect kinds (fixed: force sums depend on it)
KIND_ORDER = ("bond", "pair", "particle", "wall")
#: the format of :meth:`LatticeSolid.state_dict` (3: the pair list as its build
#: positions, built again at a load; 2 kept the list itself)
STATE_FORMAT = 3
#: the formats a load reads
READABLE_STATE_FORMATS = (2, 3)


def _caller_level():
    """The ``stacklevel`` of the first caller outside ase_lsm and ASE (a warning
    then points at the user's line, whichever path led to it)."""
    level = 2                     # (1 is the function calling warnings.warn)
    f = sys._getframe(2)
    while f is not None and f.f_globals.get("__name__", "").split(".")[0] in (
            "ase_lsm", "ase"):
        f = f.f_back
        level += 1
    return level


class LatticeSolid(Calculator):
    """Lattice solid model forces for ASE.

    Parameters
    ----------
    effects : list of ase_lsm.effects.Effect
        What the scene simulates; nothing else is computed.
    bonds : None or (n, 2) array of int
        Pairs of global particle ids (``atoms.arrays["lsm_id"]``) to bond. None bonds
        every touching pair, i.e. gap r - R_i - R_j <= bond_tol (R_i + R_j), in the
        geometry of the first evaluation. Rest lengths are the lengths at that moment.
    bond_tol : float [1]
        Relative gap tolerance of the default bond search.
    skin : float [length] or None
        Verlet skin of the contact neighbour list; default 0.3 x the smallest radius.
    overlap_warning : float [1]
        Warn (once) when an unbonded overlap exceeds this fraction of R_i + R_j.
    """

    implemented_properties = ["energy", "free_energy", "forces", "stress",
                              "energies", "stresses", "torques"]
    default_parameters = {}

    def __init__(self, effects, bonds=None, bond_tol=0.01, skin=None,
                 overlap_warning=0.5, **kwargs):
        super().__init__(**kwargs)
        self.scene = Scene(effects)
        keep_step_temporaries()     # ASE's per-step arrays: no page faults (heap.py)
        if bonds is not None and self.scene.bond is None:
            raise ValueError("bonds were given but no bond effect is listed; add "
                             "ase_lsm.effects.ElasticBond(k=...) to effects")
        self.bond_pairs = None if bonds is None else self._check_bond_pairs(bonds)
        self.bond_tol = _finite_nonneg("bond_tol", bond_tol,
                                       "the relative gap of the default bond search, "
                                       "e.g. bond_tol=0.01")
        if skin is not None:
            s = _finite_nonneg("skin", skin, "a length, e.g. skin=0.1 (default: 0.3 x "
                               "the smallest radius)")
            if not s > 0:
                raise ValueError(f"skin must be a positive length, got {skin!r}")
            skin = s
        self._skin_arg = skin
        self.overlap_warning = _finite_nonneg("overlap_warning", overlap_warning,
                                              "a fraction of R_i + R_j, e.g. 0.5")
        #: the runtime half of every listed effect, in scene order
        self.runtimes = [e.runtime() for e in self.scene.effects]
        by_kind = {k: [rt for rt in self.runtimes if rt.effect.kind == k]
                   for k in KIND_ORDER}
        self._bond_rts = by_kind["bond"]
        self._pair_rts = by_kind["pair"]
        self._site_rts = by_kind["particle"] + by_kind["wall"]
        self._force_rts = [rt for k in KIND_ORDER for rt in by_kind[k]]
        self.nlist = None
        self.energy_damped = 0.0      # kinetic energy removed by damping (integrator)
        self.nsteps = 0
        self.nevaluations = 0
        #: evaluations that kept the last one's bond and pair forces (a moved wall)
        self.nreused = 0
        self._pending = False
        # the current positions' proposals were committed: re-evaluating them (an
        # observer asking for energies, a moved wall) proposes nothing new
        self._positions_committed = False
        self._peeking = False
        self._deferring = False
        self._refreshing = False        # evaluate_changes: an integrator's re-evaluation
        self._dirty = False
        self._step_energy = True        # evaluate_step: compute the energy too?
        self._moved = None              # evaluate_step: the drift's displacement
        self._turned = None             # evaluate_step: the drift's rotations
        self._dq_hint = None            # (buffer of rotation_reference)
        self._order_checked = False     # warned (or not) of a scattered order once
        self._energy_skipped = False    # the last evaluation skipped the energy
        #: set by the stability guard to stop before an evaluation (parallel: reduced)
        self.halt_reason = None
        self._p_eval = None
        #: keep the bond and pair forces for an evaluation after a wall moved (see
        #: _reuse_interactions); False: every evaluation computes them (the
        #: reference path, bit for bit the same results: tests and bench walls)
        self.keep_interactions = True
        # the last evaluation's bond and pair forces, kept once a loader moves walls
        # between steps
        self._keep_interactions = False
        self._kept = None
        # nevaluations of the evaluation whose proposals were committed last, while
        # the positions are still its own (see _at_committed)
        self._committed_at = -1
        self._snap = None
        self._f = None
        self._pb = None
        self._relink = True
        self._loaded = None          # a state_dict to finish installing
        self._after_load = None
        # rotation (only with a rotational effect): torque buffer, orientations of the
        # last evaluation and of the last committed step (rotational friction)
        self._tq = None
        self._tq_all = None     # torques of every evaluated row (MPI: local + ghost)
        self._q_rows = None
        self._q_eval = None
        self._q_ref = None
        if (self.scene.rotational and type(self).calculate is not LatticeSolid.calculate
                and not getattr(type(self), "routes_rotation", False)):
            raise NotImplementedError(
                f"{type(self).__name__} does not support rotational effects yet; "
                "run RotationalBond / RotationalFriction scenes with the serial "
                "LatticeSolid")

    # ------------------------------------------------------- public state views
    @property
    def bonds(self):
        """The bond table (:class:`~ase_lsm.state.BondTable`); None without a bond
        effect, an empty table before the first evaluation makes the bonds.
        ``n_broken`` / ``n_intact`` count the whole system (under MPI too)."""
        if not self._bond_rts:
            return None
        t = self._bond_rts[0].table
        return t if t is not None else _EMPTY_BONDS

    @property
    def contacts(self):
        """Contact history of the first contact law with history (or None)."""
        rt = next((rt for rt in self._pair_rts if rt.effect.history), None)
        return None if rt is None else rt.table

    @property
    def walls(self):
        """{label: :class:`~ase_lsm.loading.WallState`}, one per listed wall."""
        return {rt.effect.label: rt.wall for rt in self.runtimes
                if rt.effect.kind == "wall"}

    @property
    def energy_released(self):
        """Elastic energy handed over by committed breaks (global) [energy]."""
        return float(sum(rt.energy_released for rt in self.runtimes))

    @property
    def energy_dissipated(self):
        """Energy removed by friction (slip, lost contacts) and damping [energy]."""
        return float(sum(rt.energy_dissipated for rt in self.runtimes)
                     + self.energy_damped)

    def get_number_of_broken_bonds(self):
        """Broken bonds in the whole system (serially and under MPI alike)."""
        return int(sum(rt.n_broken for rt in self.runtimes))

    @property
    def pending_breaks(self):
        """Bond rows staged as broken by the last evaluation, not yet committed."""
        return self._bond_rts[0].staged if self._bond_rts else np.zeros(0, np.int64)

    # ------------------------------------------------------------------ ASE glue
    def reset(self):
        super().reset()
        self._snap = None
        self._kept = None

    def set(self, **kwargs):
        changed = super().set(**kwargs)
        if changed:
            self.reset()
        return changed

    def evaluate_step(self, atoms, energy=True, moved=None, turned=None):
        """The integrators' in-place force evaluation at the positions their step
        wrote (``calculate(atoms, ["forces"], [])``); the records of the evaluated
        state (snapshot of positions and momenta for the cache check and the
        auto-commit) are completed later by :meth:`sync`, which the integrators call
        before any other code runs (observers, the end of a run).

        ``energy=False``: forces only (the integrator knows nobody reads the energy
        of this step: no observer due, no guard check, not the last step). The
        effects then skip their energy sums (LAMMPS' ``eflag``: the loop-carried
        sum costs ~25% of the bond loop); ``results`` holds no energy, and an
        energy asked for later at this state is evaluated then (:meth:`get_property`).

        ``moved``: see :meth:`skin_reference`; ``turned``: ``(q_ref, q, dq)``, see
        :meth:`rotation_reference`.
        """
        self._deferring = True
        self._step_energy = bool(energy)
        self._moved = moved
        self._turned = turned
        try:
            self.calculate(atoms, ["forces"], [])
        finally:
            self._deferring = False
            self._step_energy = True
            self._moved = None
            self._turned = None

    def evaluate_changes(self, atoms, changes, energy=True):
        """An integrator's evaluation before its step, after an outside change that
        :meth:`check_state` named (``changes``, non-empty): what ``get_forces`` would
        evaluate, without a second state check. ``energy=False``: the forces only
        (nobody reads this state's energy, e.g. when only a loader moved a wall; an
        energy asked for later is evaluated then, :meth:`get_property`)."""
        self._refreshing = True
        self._step_energy = bool(energy)
        try:
            self.calculate(atoms, ["forces"], list(changes))
        finally:
            self._refreshing = False
            self._step_energy = True

    def rotation_reference(self, q):
        """``(q_ref, dq)``: the committed orientations a rotational contact law
        measures each particle's rotation from, and a buffer for those rotations,
        or None (no such law, or no reference with the rows of ``q``). An integrator
        that turns ``q`` can write ``dq`` = ``quaternion.relative_rotations(q,
        q_ref)`` in the same pass and hand ``(q_ref, q, dq)`` to
        :meth:`evaluate_step` as ``turned``: the law then reads it instead of
        computing it. It is used only if ``q_ref`` and ``q`` are still the objects the
        evaluation reads."""
        qr = self._q_ref
        if (not self.scene.rotational_contacts or qr is None or qr.shape != q.shape
                or self._q_rows is not q):
            return None
        if self._dq_hint is None or self._dq_hint.shape != q.shape:
            self._dq_hint = np.empty(q.shape)
        return qr, self._dq_hint

    def _rotations_given(self):
        """The drift's rotations since the committed step, if they are this
        evaluation's (see :meth:`rotation_reference`), else None."""
        t = self._turned
        if t is not None and t[0] is self._q_ref and t[1] is self._q_rows:
            return t[2]
        return None

    def skin_reference(self, x):
        """The positions the half-skin rebuild test compares ``x`` with (the pair
        list's build positions), or ``NO_REFERENCE`` if there are none with the rows
        of ``x``. An integrator measures the largest displacement from them in its
        drift and hands ``(reference, max |x - reference|^2)`` to
        :meth:`evaluate_step` as ``moved``: the test then costs no pass of its own.
        The figure is used only if ``reference`` is still the object the test would
        read (a rebuild or a re-preparation replaces it)."""
        nl = self.nlist
        ref = nl.x_build if nl is not None else None
        return ref if ref is not None and ref.shape == x.shape else NO_REFERENCE

    def _moved_beyond(self, ref, x, half_skin):
        """Has a row of ``x`` moved more than ``half_skin`` from ``ref``? Taken from
        the drift's measurement when it was made against this very ``ref``."""
        if ref is None or ref.shape != x.shape:
            return True
        hint = self._moved
        if hint is not None and hint[0] is ref and hint[1] >= 0.0:
            return hint[1] > half_skin * half_skin
        return max_displacement2(x, ref) > half_skin * half_skin

    def _wants_energy(self):
        """Does this evaluation compute energies? Always, except an integrator's
        ``evaluate_step(energy=False)``."""
        return not ((self._deferring or self._refreshing) and not self._step_energy)

    def get_property(self, name, atoms=None, allow_calculation=True):
        # an energy after a forces-only step, at the same state: evaluated without a
        # trace (no proposal staged, nothing committed: the run is not perturbed),
        # then kept with the step's results
        if (self._energy_skipped and name in ("energy", "free_energy")
                and name not in self.results and atoms is not None
                and allow_calculation and not self.check_state(atoms)):
            got = self.peek(atoms, ["energy", "free_energy", "energy_contributions"])
            self.results.update(got)
            self._energy_skipped = False
        return super().get_property(name, atoms, allow_calculation)

    def sync(self, atoms):
        """Complete the records :meth:`evaluate_step` deferred (idempotent)."""
        if self._dirty:
            self._dirty = False
            self._update_snapshot(atoms)
            if self._pending:
                self._record_momenta(atoms)
            else:
                # (the momenta of an evaluation matter only for an auto-commit of
                # its pending proposals: there are none)
                self._p_eval = None

    def changed_beyond_momenta(self, changes):
        """Did the change ``check_state`` returned touch more than the momenta (an
        energy source the budget cannot see: the stability guard re-bases)?"""
        return bool(set(changes) - {"momenta"})

    def check_state(self, atoms, tol=1e-15):
        self.sync(atoms)
        s = self._snap
        if s is None:
            return list(all_changes)
        changes = []
        a = atoms.arrays
        # (numba comparisons: no temporaries, early exit; ASE's VelocityVerlet calls
        # this three times per step, twice with nothing changed: only what the
        # evaluation reads is compared)
        if not _same(s["positions"], a["positions"]):
            changes.append("positions")
        m = a.get("masses")
        if s["masses"] is None and m is None:
            # no effect reads the numbers: they matter only as the masses ASE
            # derives from them when the Atoms have no masses array
            if not _same(s["numbers"], a["numbers"]):
                changes.append("numbers")
        elif s["masses"] is None or m is None or not _same(s["masses"], m):
            changes.append("masses")
        if not np.array_equal(s["cell"], atoms.cell.array):
            changes.append("cell")
        if not np.array_equal(s["pbc"], atoms.pbc):
            changes.append("pbc")
        r = a.get(RADIUS)
        if r is None or not _same(s["radius"], r):
            changes.append("radius")
        ids = a.get(ID)
        if ids is None or not _same(s["ids"], ids):
            changes.append("ids")
        if self.scene.needs_velocities and not _same(s["momenta"], a.get("momenta")):
            changes.append("momenta")
        if self.scene.uses_tags and not _same_tags(s["tags"], a.get("tags")):
            changes.append("tags")
        if any(rt.inputs_changed() for rt in self.runtimes):
            changes.append("inputs")
        if self.scene.rotational:
            q = atoms.arrays.get(QUAT)
            w = atoms.arrays.get(OMEGA)
            if q is None or q.shape != s["quat"].shape:
                changes.append("rotation_arrays")     # re-validate (clear error)
            elif self.dim == 2 and (w is None or w.shape != (len(q), 3)
                                    or any_nonzero_xy(w)):
                # (angular velocities are the integrator's: not compared, but a
                # 2D model's must stay about z, which its kernels assume)
                changes.append("rotation_arrays")
            elif not _same(s["quat"], q):
                changes.append("orientations")
        return changes

    def input_changes(self, atoms):
        """:meth:`check_state` when nothing but inputs outside the Atoms can have
        changed (only loaders ran between steps: ``LSMVerlet``): ``["inputs"]`` if a
        runtime's input changed, else ``[]``, without comparing arrays. (Under MPI
        made collective with one reduction: the observers may differ between
        ranks.)"""
        self.sync(atoms)
        if self._snap is None:
            return self.check_state(atoms)
        return ["inputs"] if any(rt.inputs_changed() for rt in self.runtimes) else []

    def _snapshot(self, atoms):
        a = atoms.arrays
        m = a.get("masses")
        p = a.get("momenta")
        self._snap = {
            "positions": a["positions"].copy(),
            # (the numbers are compared only without a masses array: see check_state)
            "numbers": a["numbers"].copy() if m is None else None,
            "cell": atoms.cell.array.copy(), "pbc": atoms.pbc.copy(),
            "radius": a[RADIUS].copy(), "ids": a[ID].copy(),
            "masses": None if m is None else m.copy(),
            "momenta": None if (p is None or not self.scene.needs_velocities)
            else p.copy(),
            "tags": atoms.get_tags().copy() if self.scene.uses_tags else None,
            "quat": a[QUAT].copy() if self.scene.rotational else None}

    def _update_snapshot(self, atoms, moved=True):
        """The per-step path: only positions (momenta, orientations) moved;
        ``moved`` False: the positions and orientations are known to equal the
        snapshot's (an evaluation at the committed state), only the momenta are
        copied."""
        s = self._snap
        if moved:
            np.copyto(s["positions"], atoms.arrays["positions"])
        if s["momenta"] is not None:
            np.copyto(s["momenta"], atoms.arrays["momenta"])
        if moved and s["quat"] is not None:
            np.copyto(s["quat"], atoms.arrays[QUAT])

    def calculate(self, atoms=None, properties=("energy",),
                  system_changes=all_changes):
        if atoms is None:
            raise ValueError("LatticeSolid.calculate needs the Atoms")
        if self._f is None or set(system_changes) - _STEP_CHANGES:
            self._prepare(atoms, system_changes)
        want_e_atom = "energies" in properties
        want_vir = "stress" in properties
        a = atoms.arrays
        if "positions" in system_changes and not finite_and_planar(
                a["positions"], self.dim == 2):
            # (positions set from outside, through ASE's cache check; the integrators'
            # own steps pass no changes, keep 2D models planar and are checked by the
            # guard)
            self._validate(atoms)
        self._maybe_autocommit(atoms, properties)
        self._note_positions(system_changes)
        n = len(atoms)
        if self.scene.rotational:
            if "orientations" in system_changes:
                self._validate_rotation(atoms)   # changed from outside: unit?
            self._q_rows = a[QUAT]
            if self._q_ref is None:
                self._q_ref = a[QUAT].copy()
        ctx = self._context(a["positions"], a.get(RADIUS), a[ID], self._tags, n,
                            want_e_atom, want_vir, "positions" not in system_changes,
                            masses=self._masses(atoms), want_energy=self._wants_energy())
        ctx.want_stresses = "stresses" in properties
        ctx.at_committed = self._at_committed(atoms, system_changes)
        energy, parts = self._interactions_or_kept(
            ctx, self._reuse_interactions(properties, system_changes,
                                          ctx.at_committed))
        if ctx.at_committed:
            self._committed_at = self.nevaluations   # (still the committed state)
        energy += self._site_effects(ctx, parts)
        if ctx.want_energy and not np.isfinite(energy):
            raise LSMError("the energy is not finite: the run has gone unstable "
                           "(time step too large for the stiffness?)")
        defer = self._deferring and self._snap is not None and not (
            set(system_changes) - _STEP_CHANGES)
        self._record_evaluation(atoms, momenta=not defer)
        for rt in self.runtimes:
            rt.finish(ctx)
        self._results(atoms, energy, parts, ctx)
        if self._snap is None or set(system_changes) - _STEP_CHANGES:
            self._snapshot(atoms)
        elif defer:
            self._dirty = True          # (completed by sync)
        else:
            # (at the committed state the positions and orientations were just
            # found equal to the snapshot's: not copied again)
            self._update_snapshot(atoms, moved=not ctx.at_committed)
        self._apply_after_load(atoms)

    def _results(self, atoms, energy, parts, ctx, e_atom_rows=None):
        if ctx.want_energy:
            self.results = {"energy": energy, "free_energy": energy,
                            "forces": self._f, "energy_contributions": parts}
        else:
            self.results = {"forces": self._f}
        self._energy_skipped = not ctx.want_energy
        if ctx.want_e_atom:
            self.results["energies"] = (ctx.e_atom if e_atom_rows is None
                                        else ctx.e_atom[:e_atom_rows])
        if ctx.want_vir:
            self.results["stress"] = self._stress(atoms, ctx.vir)
        if getattr(ctx, "want_stresses", False):
            self.results["stresses"] = self._stresses(atoms, ctx)
        if self._tq is not None:
            self.results["torques"] = self._tq

    @staticmethod
    def _masses(atoms):
        a = atoms.arrays
        return a["masses"] if "masses" in a else atoms.get_masses()

    # ------------------------------------------------------------- preparation
    def _context(self, x, r, ids, tags, n_local, want_e_atom=False, want_vir=False,
                 still=False, masses=None, want_energy=True):
        n = len(x)
        return Context(
            x=x, radius=r, ids=ids, tags=tags, n_local=n_local, masses=masses,
            want_energy=want_energy or want_e_atom or want_vir,
            q=self._q_rows, q_ref=self._q_ref, f=self._f_rows(), tq=self._tq_all,
            e_atom=np.zeros(n) if want_e_atom else np.zeros(1),
            want_e_atom=want_e_atom, vir=np.zeros(6), want_vir=want_vir,
            box=self.box, per=self.per, dim=self.dim, nlist=self.nlist, pb=self._pb,
            intact=_NO_BONDS, still=still, calc=self, reduce=self._reduce,
            error=self._error, r_max=self.r_max, skin=self.skin,
            halo=getattr(self, "halo", None), pair_runtimes=self._pair_rts,
            dq=self._rotations_given())

    def _f_rows(self):
        return self._f

    def _reduce(self, values, op="sum"):
        """A sum (or max) of per-process values over all processes: serially the
        values themselves (the parallel subclass all-reduces)."""
        return np.asarray(values, dtype=float)

    def _error(self, message):
        return LSMError(message)

    def _prepare(self, atoms, system_changes):
        """Validate the Atoms and (re)build what the scene needs. Raises before work."""
        self._validate(atoms)
        self._kept = None
        a = atoms.arrays
        n = len(atoms)
        r = a[RADIUS]
        self.r_max = float(r.max()) if n else 0.0
        self.r_min = float(r.min()) if n else 0.0
        if self.scene.pair_laws and self.nlist is None:
            self.nlist = NeighborList(self._default_skin(self.r_min))
        self.skin = self.nlist.skin if self.nlist is not None \
            else self._default_skin(self.r_min)
        self._tags = atoms.get_tags()
        if self._f is None or self._f.shape != (n, 3):
            self._f = np.zeros((n, 3))
        if self.scene.rotational:
            if self._tq is None or self._tq.shape != (n, 3):
                self._tq = np.zeros((n, 3))
            self._tq_all = self._tq
            self._q_rows = a[QUAT]
            if self._q_ref is not None and (self._q_ref.shape != (n, 4)
                                            or "ids" in system_changes):
                # particles changed: the rotation since the last step is unknown
                self._q_ref = None
        self._check_order(atoms)
        ctx = self._context(a["positions"], r, a[ID], self._tags, n,
                            masses=self._masses(atoms))
        self._check_selections(ctx)
        for rt in self.runtimes:
            rt.prepare(ctx)
        for rt in self.runtimes:
            rt.rows_changed(ctx)
        if self.nlist is not None:
            self.nlist.x_build = None   # cell, radii or particles changed: rebuild
        self._relink = True
        if self._loaded is not None:
            self._finish_load(atoms)

    def _check_selections(self, ctx):
        """Every tag an effect selects by is carried by some particle (a selection
        that matches nothing is a typo, never what a scene means)."""
        tags = ctx.tags[:ctx.n_local]
        present = np.unique(tags)
        wanted = sorted({t for e in self.scene.effects for sel in e.selections().values()
                         for t in sel})
        if not wanted:
            return
        found = ctx.reduce([float(np.isin(t, present)) for t in wanted], "max")
        for e in self.scene.effects:
            for name, sel in e.selections().items():
                missing = [t for t in sel if not found[wanted.index(t)]]
                if len(missing) == len(sel):
                    raise ValueError(
                        f"{e.name}({name}={sel!r}) selects no particle: no particle "
                        f"carries any of the tags {list(sel)} (tags present: "
                        f"{present[:10].tolist()}); set them with atoms.set_tags(...)")

    def _check_order(self, atoms):
        """At the first preparation of a scene with bonds or contacts: warn once if
        the particles' order in memory is random in space (the force loops then
        miss the cache on most reads)."""
        if self._order_checked or not (self.scene.pair_laws or self._bond_rts):
            return
        self._order_checked = True
        a = atoms.arrays
        self._warn_if_scattered(a["positions"], a[ID])

    def _warn_if_scattered(self, positions, ids):
        step = scattered(positions, ids, self.dim)
        if step is not None:
            warnings.warn(
                f"the {len(ids):,} particles are in random order in space (consecutive "
                f"rows or ids are {step:.0f} particle spacings apart, median): the "
                "force loops then miss the cache on most reads, up to 1.9x slower "
                "per step at 2e5 particles (python -m ase_lsm.bench order). Put the "
                "sample in spatial order before attaching the calculator: atoms = "
                "ase_lsm.lattice.spatially_sorted(atoms) (random_packing returns "
                "that order).", LSMPerformanceWarning, stacklevel=_caller_level())

    def _default_skin(self, r_min):
        return self._skin_arg if self._skin_arg is not None else 0.3 * r_min

    def _validate(self, atoms):
        """Check the Atoms' arrays; sets dim, box, per. Raises ValueError."""
        a = atoms.arrays
        n = len(atoms)
        if RADIUS not in a:
            raise ValueError("the Atoms have no 'radius' array: build them with "
                             "ase_lsm.lattice (triangular, fcc, random_packing) or call "
                             "atoms.set_array('radius', radii)")
        if ID not in a:
            # global ids are needed to key bonds; a fresh Atoms gets 0..N-1
            atoms.set_array(ID, np.arange(n, dtype=np.int64))
        ids = np.asarray(a[ID])
        if not np.issubdtype(ids.dtype, np.integer) or ids.shape != (n,):
            raise ValueError(f"atoms.arrays['lsm_id'] must hold one integer global id "
                             f"per particle (got dtype {ids.dtype}, shape {ids.shape})")
        if n > 1:
            s_ids = np.sort(ids)
            dup = s_ids[1:][s_ids[1:] == s_ids[:-1]]
            if len(dup):
                raise ValueError(f"global particle ids {np.unique(dup)[:5].tolist()} occur "
                                 "more than once in atoms.arrays['lsm_id']: every "
                                 "particle needs its own id (bonds and contact history "
                                 "are keyed by them); renumber, e.g. "
                                 "atoms.set_array('lsm_id', np.arange(len(atoms)))")
        x = a["positions"]
        if not np.all(np.isfinite(x)):
            bad = np.flatnonzero(~np.isfinite(x).all(axis=1))[:5]
            raise ValueError(f"positions of particles {a[ID][bad].tolist()} (global ids) "
                             "are NaN or inf")
        r = a[RADIUS]
        if r.shape != (n,) or not np.all(r > 0) or not np.all(np.isfinite(r)):
            raise ValueError("atoms.arrays['radius'] must hold one positive finite "
                             f"radius per particle (got shape {r.shape}, "
                             f"min {np.min(r) if r.size else None})")
        m = atoms.get_masses()
        if not np.all(m > 0) or not np.all(np.isfinite(m)):
            bad = np.flatnonzero(~(m > 0))[:5]
            raise ValueError(f"particles {a[ID][bad].tolist()} (global ids) have mass "
                             "<= 0; every particle needs a positive mass (hold a particle "
                             "fixed with a constraint instead)")
        self.dim = int(atoms.info.get(DIM, 3))
        if self.scene.rotational:
            self._validate_rotation(atoms)
        if self.dim == 2 and n and np.ptp(x[:, 2]) != 0.0:
            raise ValueError("a 2D model (atoms.info['lsm_dim'] = 2) needs every particle "
                             "at the same z; got z in "
                             f"[{x[:, 2].min()}, {x[:, 2].max()}]")
        self.box, self.per = geometry_of(atoms)

    def _validate_rotation(self, atoms):
        a = atoms.arrays
        n = len(atoms)
        names = [e.name for e in self.scene.effects if e.rotational]
        if QUAT not in a or OMEGA not in a:
            raise ValueError(f"{', '.join(names)} need rotational particles: call "
                             "ase_lsm.lattice.add_rotation(atoms) (orientations "
                             "'lsm_quat' and angular velocities 'lsm_omega')")
        q = a[QUAT]
        if q.shape != (n, 4) or a[OMEGA].shape != (n, 3):
            raise ValueError(f"atoms.arrays['lsm_quat'] must be (N, 4) and 'lsm_omega' "
                             f"(N, 3); got {q.shape} and {a[OMEGA].shape}")
        norm = np.sqrt((q * q).sum(axis=1))
        if not np.all(np.abs(norm - 1.0) < 1e-6):
            bad = np.flatnonzero(~(np.abs(norm - 1.0) < 1e-6))[:5]
            raise ValueError(f"orientations of particles {a[ID][bad].tolist()} (global "
                             "ids) are not unit quaternions")
        w = a[OMEGA]
        if self.dim == 2 and (any_nonzero_xy(q[:, 1:3]) or any_nonzero_xy(w)):
            # (the contact laws of a 2D model read rotations about z only)
            tilt = np.any(q[:, 1:3] != 0.0, axis=1) | np.any(w[:, :2] != 0.0, axis=1)
            bad = np.flatnonzero(tilt)[:5]
            raise ValueError(
                f"particles {a[ID][bad].tolist()} (global ids) of a 2D model turn "
                "out of its plane: a disc rotates about z only, so lsm_quat must "
                "be (cos a/2, 0, 0, sin a/2) and lsm_omega (0, 0, w_z) "
                "(ase_lsm.lattice.add_rotation sets them so)")

    @staticmethod
    def _check_bond_pairs(bonds):
        try:
            b = np.asarray(bonds)
        except Exception:
            raise TypeError("bonds must be an (n, 2) array of global particle ids")
        if b.size == 0:
            return np.zeros((0, 2), dtype=np.int64)
        if b.ndim != 2 or b.shape[1] != 2:
            raise ValueError(f"bonds must have shape (n, 2), got {b.shape}")
        if not np.issubdtype(b.dtype, np.integer):
            raise TypeError(f"bonds must be integer global ids, got dtype {b.dtype}")
        b = b.astype(np.int64)
        if np.any(b[:, 0] == b[:, 1]):
            r = b[b[:, 0] == b[:, 1]][0]
            raise ValueError(f"bond {r.tolist()} joins a particle to itself")
        key = np.sort(b, axis=1)
        uniq = np.unique(key, axis=0)
        if len(uniq) != len(key):
            raise ValueError("bonds contain the same pair more than once")
        return key

    # --------------------------------------------------------------- evaluation
    def _maybe_autocommit(self, atoms, properties):
        """Plain ASE dynamics: a force evaluation of a moving system is a new step.

        Commits the previous evaluation's proposals when forces are requested at new
        positions and the atoms carry momenta that changed since that evaluation or are
        non-zero (ASE's VelocityVerlet stores the half-step momenta before its force
        call). Energy-only requests (ASE's finite-difference forces), evaluations of
        a system without motion (optimisers) and :meth:`peek` never commit.
        """
        if self._autocommit_wanted(atoms, properties):
            self._refuse_autocommit()
            self.commit()

    def _refuse_autocommit(self):
        """Scenes a plain ASE dynamics would integrate wrongly (rotation, damping)."""
        if self.scene.rotational:
            names = ", ".join(e.name for e in self.scene.effects if e.rotational)
            raise LSMError(
                f"{names} exert torques: run this scene with "
                "ase_lsm.md.RotationalVerlet (plain ASE dynamics would silently "
                "ignore the rotations)")
        if self.scene.damping:
            raise LSMError(
                f"{self.scene.damping[0].name} is applied by the integrator: run "
                "this scene with ase_lsm.md.LSMVerlet (plain ASE dynamics would "
                "silently ignore the damping)")

    def _note_positions(self, system_changes):
        """After any auto-commit: new positions carry proposals not yet committed."""
        if "positions" in system_changes or self._snap is None:
            self._positions_committed = False

    def _autocommit_wanted(self, atoms, properties):
        if not self._pending or "forces" not in properties or self._peeking:
            return False
        p = atoms.arrays.get("momenta")
        if p is None:
            return False
        # (the momenta changed since the evaluation, or are not zero: with zero
        # momenta now, "changed" is "were not zero then")
        rec = self._p_eval
        return bool(rec is None or p.shape != rec[0] or any_nonzero(p) or rec[1])

    def _at_committed(self, atoms, system_changes):
        """Are the positions and orientations those of the evaluation whose proposals
        were committed last? True when nothing but inputs outside the Atoms (a moved
        wall) or the momenta changed since it, and it is the latest evaluation (or
        one at its state). Not on the integrators' in-place steps, which move the
        particles (``evaluate_step``). Laws with history then hand back the committed
        state's forces exactly (``Context.at_committed``). The positions (and
        orientations) are compared with the snapshot as well: a caller handing
        ``calculate`` no changes for moved particles gets a full evaluation."""
        if (self._deferring or self._committed_at != self.nevaluations
                or not set(system_changes) <= {"inputs", "momenta"}):
            return False
        s, a = self._snap, atoms.arrays
        return (s is not None and not self._dirty
                and _same(s["positions"], a["positions"])
                and (s["quat"] is None or _same(s["quat"], a.get(QUAT))))

    def _reuse_interactions(self, properties, system_changes, at_committed):
        """May this evaluation take the bond and pair forces of the last one?

        Only when an input outside the Atoms changed, nothing else (a loader moved a
        wall between steps, as ``WallMover`` does after every step), at the positions
        of the last evaluation, whose proposals are committed: bond and pair forces
        depend on the positions, orientations and committed state alone, so only the
        body forces and walls are evaluated again. Without this, every step of a
        wall-driven run evaluates everything twice. Per-particle energies, stresses
        and the virial are always evaluated. From the first such change on, every
        evaluation keeps its bond and pair forces (one copy of the force buffer).
        ``at_committed``: :meth:`_at_committed` of this evaluation."""
        if (not self.keep_interactions or list(system_changes) != ["inputs"]
                or not at_committed):
            return False
        self._keep_interactions = True
        k = self._kept
        return bool(
            k is not None and k["at"] == self.nevaluations
            and k["f"].shape == self._f_rows().shape
            and (k["tq"] is None) == (self._tq_all is None)
            and (k["tq"] is None or k["tq"].shape == self._tq_all.shape)
            and (k["energy_ok"] or not self._wants_energy())
            and not {"energies", "stress", "stresses"} & set(properties))

    def _interactions_or_kept(self, ctx, reuse, rebuild=None):
        """:meth:`_interactions`, or with ``reuse`` (see :meth:`_reuse_interactions`;
        under MPI decided by every rank together) the kept bond and pair forces,
        torques and energies of the last evaluation. The bond and pair effects then
        drop their proposals: at committed positions a new evaluation would propose
        nothing new, and nothing is pending."""
        k = self._kept
        if reuse:
            np.copyto(ctx.f, k["f"])
            if k["tq"] is not None:
                np.copyto(self._tq_all, k["tq"])
            for rt in self._bond_rts + self._pair_rts:
                rt.discard()
            self._pending = False
            self.nevaluations += 1
            self.nreused += 1
            k["at"] = self.nevaluations
            return k["energy"], dict(k["parts"])
        energy, parts = self._interactions(ctx, rebuild)
        if self._keep_interactions:
            f, tq = ctx.f, self._tq_all
            if k is None or k["f"].shape != f.shape or (tq is not None and (
                    k["tq"] is None or k["tq"].shape != tq.shape)):
                k = self._kept = {"f": f.copy(),
                                  "tq": None if tq is None else tq.copy()}
            else:
                np.copyto(k["f"], f)
                if tq is not None:
                    np.copyto(k["tq"], tq)
                else:
                    k["tq"] = None
            k.update(energy=energy, parts=dict(parts), energy_ok=ctx.want_energy,
                     at=self.nevaluations)
        return energy, parts

    def _interactions(self, ctx, rebuild=None):
        """Bond and pair effects over every row of ``ctx`` (forces into ``ctx.f``).

        Rows ``[:n_local]`` are the particles this process owns; further rows are ghost
        copies (domain decomposition): their forces are computed but meaningless, and
        bonds and pairs with a ghost end count half their energy and virial (the other
        half is counted where that end is owned). ``rebuild`` forces (True) or skips
        (False) the pair-list rebuild; None applies the half-skin test.
        Returns (energy, energy per effect).
        """
        f = ctx.f
        f[:] = 0.0
        if self.scene.rotational:
            if (self._q_rows is None or len(self._q_rows) != len(ctx.x)
                    or self._tq_all is None or len(self._tq_all) != len(ctx.x)
                    or self._q_ref is None or len(self._q_ref) != len(ctx.x)):
                raise LSMError("internal: the orientation and torque buffers do not "
                               "match the evaluated rows")
            self._tq_all[:] = 0.0
        parts = {}
        energy = 0.0
        for rt in self._bond_rts:
            e = rt.evaluate(ctx)
            parts[rt.effect.name] = e
            energy += e
        if self.nlist is not None:
            self._pair_list(ctx, rebuild)
            for rt in self._pair_rts:
                e = rt.evaluate(ctx)
                parts[rt.effect.name] = parts.get(rt.effect.name, 0.0) + e
                energy += e
        if self.dim == 2 and (self.nlist is not None
                              or any(rt.writes_z for rt in self._bond_rts)):
            f[:, 2] = 0.0       # (a planar bond loop leaves z at the zeros above)
        if ctx.want_energy and not np.isfinite(energy):
            raise LSMError("the energy is not finite: the run has gone unstable "
                           "(time step too large for the stiffness?)")
        self._pending = not self._positions_committed
        self.nevaluations += 1
        return energy, parts

    def _pair_list(self, ctx, rebuild=None):
        """Rebuild the pair list if needed (half-skin test) and re-link its rows to the
        bond table and the laws' selections."""
        nl = self.nlist
        x = ctx.x
        if rebuild is None:
            rebuild = self._moved_beyond(nl.x_build, x, 0.5 * nl.skin)
        if rebuild:
            nl.build(x, ctx.radius, self.box, self.per, keys=ctx.ids)
            self._pairs_built(ctx.n_local)
            self._relink = True
            for rt in self._pair_rts:
                rt.pairs_rebuilt(ctx)
        if self._relink:
            self._pb = self._bond_index_of_pairs(len(x))
            ctx.pb = self._pb
            for rt in self._pair_rts:
                rt.relink(ctx)
            self._relink = False
        ctx.pb = self._pb

    def _site_effects(self, ctx, parts):
        """Body forces and walls on the rows this process owns."""
        if not self._site_rts:
            return 0.0
        energy = 0.0
        for rt in self._site_rts:
            e = rt.evaluate(ctx)
            key = rt.part_name
            parts[key] = parts.get(key, 0.0) + e
            energy += e
        if self.dim == 2:
            self._f[:, 2] = 0.0
        return energy

    def _record_momenta(self, atoms):
        p = atoms.arrays.get("momenta")
        if p is not None:
            # all the auto-commit needs of them: their shape, and were any not zero
            self._p_eval = (p.shape, bool(any_nonzero(p)))

    def _record_evaluation(self, atoms, momenta=True):
        """Momenta (auto-commit) and orientations (commit) of this evaluation."""
        if momenta:
            self._record_momenta(atoms)
        if self.scene.rotational:
            q = self._q_rows
            if self._q_eval is None or self._q_eval.shape != q.shape:
                self._q_eval = q.copy()
            else:
                self._q_eval[:] = q
            if self.dim == 2:
                self._tq[:, :2] = 0.0

    def _pairs_built(self, n_local):
        """Hook after a pair-list build (the parallel subclass drops ghost-ghost pairs)."""

    def _bond_index_of_pairs(self, n):
        nl = self.nlist
        # (int32, as the pair list's rows: a bond table's rows are below 2**31,
        # see BondRuntime.evaluate)
        pb = np.full(max(nl.npairs, 1), -1, dtype=PAIR_INDEX)
        t = self._bond_rts[0].table if self._bond_rts else None
        if t is not None and len(t):
            # (a temporary of 8 B per bond: each bond listed once; keeping it
            # between rebuilds would save ~1.5 ms per rebuild at 196k bonds, for
            # ~50 B per particle held in 3D)
            start = np.empty(n + 1, dtype=np.int64)
            other = np.empty(len(t), dtype=PAIR_INDEX)
            index = np.empty(len(t), dtype=PAIR_INDEX)
            bond_csr(n, t.i, t.j, start, other, index)
            mark_bonded_pairs(nl.pi, nl.pj, nl.npairs, start, other, index, pb)
        return pb

    def _stress(self, atoms, vir):
        return vir / self._volume(atoms)

    def _volume(self, atoms):
        cell = atoms.cell.array
        if self.dim == 2:
            vol = abs(np.linalg.det(cell[:2, :2]))
        else:
            vol = abs(atoms.cell.volume)
        if not vol > 0:
            raise PropertyNotImplementedError(
                "stress needs a cell with non-zero volume (area in 2D); set atoms.cell")
        return vol

    def _stresses(self, atoms, ctx):
        """Per-particle virial stresses (N, 6) [xx yy zz yz xz xy], summing to the
        global stress: every bond and contact's virial ``d (x) f`` (d = x_j - x_i, f
        its force on i) split half to each particle, over the cell volume (area in
        2D), as ASE's per-atom stresses. Forces per interaction come from each
        effect's own kernel on an unrolled copy (``Runtime.pair_forces``); walls and
        body forces are external and, as in the global stress, not included."""
        vol = self._volume(atoms)
        x = ctx.x
        s = np.zeros((len(x), 6))
        t = self._bond_rts[0].table if self._bond_rts else None
        if t is not None:
            ctx.intact = t.intact.copy()
            ctx.intact[self._bond_rts[0].staged] = False
        for rt in self._bond_rts + (self._pair_rts if self.nlist is not None else []):
            out = rt.pair_forces(ctx)
            if out is None:
                continue
            i, j, f = out
            d = x[j] - x[i]
            for ax in range(3):
                if self.per[ax]:
                    d[:, ax] -= self.box[ax] * np.rint(d[:, ax] / self.box[ax])
            v = 0.5 * np.stack([d[:, 0] * f[:, 0], d[:, 1] * f[:, 1], d[:, 2] * f[:, 2],
                                d[:, 1] * f[:, 2], d[:, 0] * f[:, 2],
                                d[:, 0] * f[:, 1]], axis=1)
            np.add.at(s, i, v)
            np.add.at(s, j, v)
        return s[:ctx.n_local] / vol

    # ----------------------------------------------------------------- stepping
    def commit(self, count=True, new_step=False):
        """Make the last evaluation's proposals permanent.

        ``new_step=True``: the proposals are those of the positions after a new step,
        which is counted first (``nsteps += 1``; LSMVerlet at the end of each step).
        Otherwise they belong to the current positions (``break_step = nsteps``) and
        ``count`` counts a step after them (plain ASE dynamics' auto-commit, whose
        next positions are the next step's) or not (``count=False``: the first
        evaluation's proposals, or those at a state an observer set between steps).
        Either way ``calc.nsteps`` equals the dynamics' ``nsteps`` after a step.
        """
        if new_step:
            self.nsteps += 1
            count = False
        for rt in self._force_rts:
            rt.commit(self.nsteps)
        self._committed_at = self.nevaluations
        if self._q_eval is not None:
            # rotational friction measures rotations from the committed orientations
            self._q_ref, self._q_eval = self._q_eval, self._q_ref
        self._pending = False
        self._positions_committed = True
        if count:
            self.nsteps += 1

    def discard(self):
        """Drop the last evaluation's proposals (nothing is committed)."""
        for rt in self._force_rts:
            rt.discard()
        self._pending = False

    @property
    def force_buffer(self):
        """The (N, 3) forces of the last evaluation, updated in place by every
        evaluation (integrators kick with it; do not write into it)."""
        return self._f

    @property
    def torque_buffer(self):
        """The (N, 3) torques of the last evaluation (rotational scenes), in place."""
        return self._tq

    def row_positions(self, atoms):
        """Positions of the rows the bond table's local indices point at (serially
        the atoms' positions; under MPI local then ghost rows)."""
        return atoms.arrays["positions"]

    @property
    def nbytes(self):
        """Bytes held by the calculator's arrays between steps (benchmarks)."""
        total = 0 if self._f is None else self._f.nbytes
        if self._snap is not None:
            total += sum(v.nbytes for v in self._snap.values()
                         if isinstance(v, np.ndarray))
        kept = self._kept or {}
        for a in (self._pb, self._tq, self._q_ref, self._q_eval, kept.get("f"),
                  kept.get("tq")):
            total += 0 if a is None else a.nbytes
        # every runtime's tables (a bond table, contact history), each counted once
        tables = {id(t): t for t in [self.nlist] + [getattr(rt, "table", None)
                                                     for rt in self.runtimes]
                  if t is not None}
        return total + sum(getattr(t, "nbytes", 0) for t in tables.values())

    @property
    def pending(self):
        """True if the last evaluation's proposals await a commit."""
        return self._pending

    @property
    def built(self):
        """Names of the state this calculator has allocated (what the scene required)."""
        out = set()
        if self._bond_rts and self._bond_rts[0].table is not None:
            out.add("bond_table")
        if self.nlist is not None:
            out.add("neighbor_list")
        if any(rt.effect.history for rt in self._pair_rts):
            out.add("contact_table")
        if self.scene.body_forces and self._snap is not None:
            out.add("body_forces")
        if self.scene.walls:
            out.add("walls")
        if self.scene.damping:
            out.add("damping")
        if self._tq is not None:
            out.add("rotation")
        return frozenset(out)

    def energy_budget(self, atoms, evaluated=False):
        """Energy terms of the run; ``total`` is conserved by the dynamics.

        ``kinetic + potential + released + dissipated - wall_work``: potential includes
        elastic (bonds, contacts, walls) and body-force potentials, ``released`` the
        elastic energy handed over by broken bonds, ``wall_work`` the work done on the
        particles by moving walls. With rotational particles (``lsm_omega``),
        ``kinetic_rotational`` = sum I |omega|^2 / 2 is listed and included in
        ``total``.

        ``evaluated``: the caller knows the atoms are at the state of the last
        evaluation (the guard's check right after an integrator's step), so a
        potential energy in ``results`` is taken without ASE's state comparison (a
        pass over every array: ~1 ms on 65k particles).
        """
        if evaluated and "energy" in self.results:
            ep = self.results["energy"]
        else:
            ep = atoms.get_potential_energy()  # (first: validates a changed state)
        p = atoms.arrays.get("momenta")
        # (under MPI the sums over all ranks, like atoms.get_kinetic_energy())
        ek = 0.0 if p is None else self.global_sum(
            translational_kinetic(p, self._masses(atoms)))
        work = sum(w.work for w in self.walls.values())
        released = self.energy_released
        dissipated = self.energy_dissipated
        out = {"kinetic": ek, "potential": ep, "released": released,
               "dissipated": dissipated, "wall_work": work}
        if OMEGA in atoms.arrays:
            # (under MPI the sum over all ranks, like atoms.get_kinetic_energy())
            out["kinetic_rotational"] = self.global_sum(rotational_kinetic(
                atoms.arrays[OMEGA], moment_of_inertia(atoms)))
            ek = ek + out["kinetic_rotational"]
        out["total"] = ek + ep + released + dissipated - work
        return out

    def get_torques(self, atoms=None):
        """Torques [force length] (N, 3), world frame (rotational scenes only)."""
        if not self.scene.rotational:
            raise PropertyNotImplementedError(
                "torques exist only in scenes with a rotational effect")
        return self.get_property("torques", atoms).copy()

    # ------------------------------------------------------------ time step
    def critical_timestep(self, atoms):
        """Provably stable time step 2 / omega_max [time] for the current bonds and
        contacts (Gershgorin bound, lsm-physics.md 2.4; :mod:`ase_lsm.stability`).

        Every effect reports its linearised springs (:meth:`Runtime.springs`: bonds,
        every neighbour-list pair as a potential contact, walls); ``inf`` if there are
        none. :meth:`stability_bound` also names the particle attaining it.
        """
        return self.stability_bound(atoms)[0]

    def stability_bound(self, atoms):
        """(dt_crit, global id of the particle attaining the Gershgorin bound)."""
        if self._snap is None:
            self.get_forces(atoms)
        load, ids = self._stiffness_rows(atoms)
        if not len(load):
            return np.inf, -1
        a = int(np.argmax(load))
        if load[a] <= 0:
            return np.inf, -1
        return 2.0 / np.sqrt(load[a]), int(ids[a])

    def _stiffness_rows(self, atoms):
        """Gershgorin row sums of this process's particles and their global ids."""
        a = atoms.arrays
        m = self._masses(atoms)
        inertia = moment_of_inertia(atoms) if self.scene.rotational else None
        ctx = self._context(a["positions"], a[RADIUS], a[ID], self._tags, len(atoms))
        load = gershgorin_load(self._springs(ctx), m, inertia, self._pair_rows(ctx),
                               a[RADIUS])
        return load, a[ID]

    def _springs(self, ctx):
        out = []
        for rt in self._force_rts:
            out.extend(rt.springs(ctx))
        return out

    def _pair_rows(self, ctx):
        nl = self.nlist
        if nl is None:
            return None
        return {"pi": nl.pi, "pj": nl.pj, "npairs": nl.npairs, "pb": self._pb,
                "radius": ctx.radius}

    def contact_springs(self, atoms):
        """Per contact law: (i, j, kn, R_i + R_j) of the touching pairs it governs
        that no intact bond joins (the linearised normal springs; for
        :func:`ase_lsm.stability.hessian`)."""
        if self._snap is None:
            self.get_forces(atoms)
        nl = self.nlist
        if nl is None:
            return []
        a = atoms.arrays
        ctx = self._context(a["positions"], a[RADIUS], a[ID], self._tags, len(atoms))
        p = nl.npairs
        i, j = nl.pi[:p], nl.pj[:p]
        t = self.bonds
        bonded = (self._pb[:p] >= 0) & (t.intact[np.maximum(self._pb[:p], 0)]
                                          if t is not None and len(t) else False)
        x = a["positions"]
        d = x[j] - x[i]
        for ax in range(3):
            if self.per[ax]:
                d[:, ax] -= self.box[ax] * np.rint(d[:, ax] / self.box[ax])
        rest = a[RADIUS][i] + a[RADIUS][j]
        touching = np.sqrt((d * d).sum(axis=1)) < rest
        out = []
        for s in self._springs(ctx):
            if s.kind != "contact":
                continue
            sel = s.i[:p] & touching & ~bonded
            kn = np.broadcast_to(np.asarray(s.kn, dtype=float), (p,))
            out.append((i[sel], j[sel], kn[sel], rest[sel]))
        return out

    def global_sums(self, values):
        """Element-wise sums of per-process scalars over all processes (serial: the
        values themselves; the parallel subclass all-reduces once)."""
        return np.asarray(values, dtype=float)

    def global_sum(self, value):
        """Sum of a per-process scalar over all processes (the parallel subclass
        all-reduces; serially the value itself)."""
        return value

    # ------------------------------------------------------------ public state
    def state_dict(self):
        """Everything a run keeps between steps, keyed by global ids (a copy).

        ``{"format", "nsteps", "nevaluations", "pending", "energy_damped",
        "particle": {"id", "forces"[, "q_ref", "q_eval"]}, "pairs": {...} or None,
        "effects": [runtime.state() per listed effect, scene order]}``.
        Columns that never change after they are made (a bond table's ids, rest
        lengths, stiffness, breaking lengths) are shared, and so are those written only
        when a bond breaks (copied on write at the next break); everything else is
        copied.
        ``particle`` rows are this process's particles in global-id order; ``pairs``
        (the positions at the Verlet list's build and the build count: a load builds
        the list again there, whose touching pairs come in the canonical order by id
        as in the list saved, so contact forces are summed in the same order) is kept
        by a serial calculator only. :meth:`load_state_dict` is the exact inverse.
        """
        if self._f is None:
            raise LSMError("the calculator has not evaluated yet: call "
                           "atoms.get_forces() first (there is no state to save)")
        ids = self._own_ids()
        n = len(ids)
        # rows in global-id order (a gather makes the copy; rows already in that
        # order, as serially, are copied as they are)
        if n < 2 or np.all(ids[1:] > ids[:-1]):
            def rows(a):
                return a[:n].copy()
        else:
            order = np.argsort(ids, kind="stable")

            def rows(a):
                return a[:n][order]
        part = {"id": rows(ids), "forces": rows(self._f)}
        if self._q_ref is not None and len(self._q_ref) >= n:
            part["q_ref"] = rows(self._q_ref)
        if self._tq is not None:
            part["torques"] = rows(self._tq)
        return {"format": STATE_FORMAT, "nsteps": int(self.nsteps),
                "nevaluations": int(self.nevaluations), "pending": bool(self._pending),
                "energy_damped": float(self.energy_damped), "particle": part,
                "pairs": self._pair_state(ids),
                "effects": [dict(rt.state(), name=rt.effect.name)
                            for rt in self.runtimes]}

    def _own_ids(self):
        return np.asarray(self._snap["ids"], dtype=np.int64)

    def _pair_state(self, ids):
        """The Verlet list as the positions it was built at (id order) and its build
        count: the list itself is not kept, a load builds it again at those
        positions (the same pairs in the same canonical order by id: 16 B per pair
        less in every checkpoint and in the guard's snapshot)."""
        nl = self.nlist
        if nl is None or nl.x_build is None:
            return None
        return {"x_build": nl.x_build[np.argsort(ids, kind="stable")].copy(),
                "nbuilds": int(nl.nbuilds)}

    def load_state_dict(self, d, atoms=None):
        """Install a :meth:`state_dict` (exact: the same forces and trajectory follow).

        With ``atoms`` (whose particles the state describes, in any row order) the
        state is installed and evaluated at once; without, at the next evaluation.
        Raises ValueError for a state of another scene or format.
        """
        if d.get("format") not in READABLE_STATE_FORMATS:
            raise ValueError(f"a calculator state of format {d.get('format')!r}; this "
                             f"version reads formats {READABLE_STATE_FORMATS}")
        effs = d["effects"]
        names = [e["name"] for e in effs]
        if names != [e.name for e in self.scene.effects]:
            raise ValueError(f"the state is of a scene with effects {names}, this "
                             f"calculator lists {[e.name for e in self.scene.effects]}")
        ids = None if atoms is None else np.asarray(atoms.arrays[ID], dtype=np.int64)
        for rt, s in zip(self.runtimes, effs):
            rt.load_state(self._held_rows(s, ids))
        self.nsteps = int(d["nsteps"])
        self.energy_damped = float(d["energy_damped"])
        self._loaded = d
        self._invalidate()
        if atoms is not None:
            self.calculate(atoms, ["forces"], all_changes)

    def _held_rows(self, s, ids=None):
        """The blocks of an effect state this process keeps (serial: all)."""
        return s

    def _invalidate(self):
        """The next evaluation re-prepares everything (rows, lists, masks)."""
        self._snap = None
        self._kept = None
        self._f = None
        self.results = {}
        self._q_ref = self._q_eval = None

    def _finish_load(self, atoms):
        """Within the preparation after :meth:`load_state_dict`: the saved pair list
        (serial) and the committed orientations; the forces the integrator held and
        the effects' last outputs follow after the evaluation
        (:meth:`_apply_after_load`)."""
        d = self._loaded
        self._loaded = None
        ids = np.asarray(atoms.arrays[ID], dtype=np.int64)
        part = d["particle"]
        local = self._local_rows(part["id"], ids)
        if self.scene.rotational and "q_ref" in part and local is not None:
            self._q_ref = np.ascontiguousarray(part["q_ref"][local])
        pairs = d.get("pairs")
        if pairs is not None and self.nlist is not None and self._installs_pairs():
            self._install_pairs(pairs, ids, atoms.arrays[RADIUS])
        self._after_load = d

    def _installs_pairs(self):
        return True

    @staticmethod
    def _local_rows(file_ids, ids):
        """Rows of ``file_ids`` (sorted) for each of ``ids`` (None if any missing)."""
        pos = np.searchsorted(file_ids, ids)
        if len(ids) and (pos.max() >= len(file_ids)
                         or not np.array_equal(file_ids[pos], ids)):
            return None
        return pos

    def _install_pairs(self, saved, ids, radius):
        nl = self.nlist
        if len(saved["x_build"]) != len(ids):
            raise ValueError(f"the state's pair list was built over "
                             f"{len(saved['x_build'])} particles, the Atoms hold "
                             f"{len(ids)}: load a state into the Atoms it describes")
        order = np.argsort(ids)
        x_build = saved["x_build"][np.argsort(order)]
        if "pair_i" in saved:        # (a state of an earlier version: the list kept)
            pi = order[np.searchsorted(ids, saved["pair_i"], sorter=order)]
            pj = order[np.searchsorted(ids, saved["pair_j"], sorter=order)]
            nl.install(pi, pj, x_build, saved["nbuilds"])
        else:
            # the list of those positions, in the canonical order by id: the pairs
            # that touch come in the order of the list saved, so the forces are its
            # forces bit for bit (with another skin the list holds other pairs
            # that do not touch, and is rebuilt on another schedule: the same
            # forces still)
            nl.build(np.ascontiguousarray(x_build), radius, self.box,
                     self.per, keys=ids)
            nl.nbuilds = int(saved["nbuilds"])
            self._pairs_built(len(ids))
        self._relink = True
        ctx = Context(ids=ids, nlist=nl)
        for rt in self._pair_rts:
            rt.pairs_rebuilt(ctx)

    def _apply_after_load(self, atoms):
        d = getattr(self, "_after_load", None)
        if d is None:
            return
        self._after_load = None
        for rt, s in zip(self.runtimes, d["effects"]):
            rt.loaded(s)
        local = self._local_rows(d["particle"]["id"],
                                 np.asarray(atoms.arrays[ID], dtype=np.int64))
        if local is not None:
            self._f[:] = d["particle"]["forces"][local]
            if self._tq is not None and "torques" in d["particle"]:
                self._tq[:] = d["particle"]["torques"][local]
        self.nevaluations = int(d["nevaluations"])
        self._pending = bool(d["pending"])
        self._positions_committed = not self._pending
        self._committed_at = self.nevaluations if not self._pending else -1

    def peek(self, atoms, properties=("energy",)):
        """Properties at the atoms' current state from an evaluation that leaves no
        trace: no proposal is staged or committed, no wall work booked, the forces
        the integrator holds are kept. Returns {property: value (a copy)}."""
        properties = list(properties)
        changes = self.check_state(atoms)
        if not changes and all(p in self.results for p in properties):
            return {p: _copy(self.results[p]) for p in properties}
        saved = self._stash()
        self._peeking = True
        try:
            self.calculate(atoms, properties, changes)
            out = {p: _copy(self.results[p]) for p in properties}
        finally:
            self._peeking = False
            self._unstash(saved)
        return out

    def _stash(self):
        nl = self.nlist
        return {"effects": [rt.stash() for rt in self.runtimes],
                "nlist": None if nl is None else (nl.pi.copy(), nl.pj.copy(),
                                                  nl.npairs, nl.x_build, nl.nbuilds),
                "pb": self._pb, "relink": self._relink,
                "results": dict(self.results),
                "f": None if self._f is None else self._f.copy(),
                "tq": None if self._tq is None else self._tq.copy(),
                "q_eval": None if self._q_eval is None else self._q_eval.copy(),
                "p_eval": self._p_eval,
                "snap": _copy(self._snap), "pending": self._pending,
                "committed": self._positions_committed,
                "committed_at": self._committed_at,
                "nevaluations": self.nevaluations}

    def _unstash(self, s):
        self._kept = None           # (may hold the peek's evaluation)
        for rt, v in zip(self.runtimes, s["effects"]):
            rt.unstash(v)
        if s["nlist"] is not None:
            # (a rebuild inside the peek is undone: the list order is part of the run)
            nl = self.nlist
            nl.pi, nl.pj, nl.npairs, nl.x_build, nl.nbuilds = s["nlist"]
        self._pb = s["pb"]
        self._relink = s["relink"]
        for name, cur in (("f", self._f), ("tq", self._tq), ("q_eval", self._q_eval)):
            if s[name] is not None and cur is not None and cur.shape == s[name].shape:
                cur[...] = s[name]
        self.results = s["results"]
        self._p_eval = s["p_eval"]
        self._snap = s["snap"]
        self._pending = s["pending"]
        self._positions_committed = s["committed"]
        self._committed_at = s["committed_at"]
        self.nevaluations = s["nevaluations"]


_EMPTY_BONDS = BondTable(np.zeros(0, np.int64), np.zeros(0, np.int64), 0.0, 0.0, 0.0)
_EMPTY_BONDS.totals = (0, 0)

def _same(snap, cur):
    """snap == cur elementwise, same shape and dtype kind (numba for large arrays,
    no temporaries, early exit); a snapshot of None is the same as None only."""
    if snap is None or cur is None:
        return snap is None and cur is None
    if snap.shape != cur.shape or snap.dtype != cur.dtype:
        return np.array_equal(snap, cur)
    if snap.size > 64 and cur.flags.c_contiguous and snap.flags.c_contiguous:
        return same_values(cur.reshape(-1), snap.reshape(-1))
    if snap.ndim == 2 and snap.shape[1] == 3 and snap.dtype == np.float64:
        return same_positions(cur, snap)
    return np.array_equal(snap, cur)


def _same_tags(snap, cur):
    """The tags ``atoms.get_tags()`` would give (zeros without a tags array) equal
    the snapshot's, without the copy ``get_tags`` makes."""
    if cur is None:
        return not snap.any()
    return _same(snap, cur)


# ``ctx.intact`` of a scene without bonds (pair laws index it only through pb,
# which is -1 everywhere then)
_NO_BONDS = np.zeros(0, dtype=np.bool_)


def _finite_nonneg(name, value, what):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number ({what}), got {value!r}") from None
    if not (v >= 0 and math.isfinite(v)):
        raise ValueError(f"{name} must be a finite number >= 0 ({what}), got {value!r}")
    return v
