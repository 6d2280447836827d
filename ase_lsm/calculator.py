"""LatticeSolid: the lattice solid model as an ASE calculator (orchestration only).

State that outlives one force evaluation lives here, never in ``results``:

* ``bonds``: the :class:`~ase_lsm.state.BondTable`, keyed by global particle id;
* ``nlist``: the neighbour list (only if a pair effect is listed);
* ``nsteps``: how many steps have been committed;
* staged proposals of the last evaluation (bonds found beyond their breaking length).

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
"""
import warnings

import numpy as np
from ase.calculators.calculator import (Calculator, all_changes,
                                        PropertyNotImplementedError)

from .effects.selection import mask_of
from .kernels.bond_loop import (bond_loop, bond_lengths, rot_bond_loop,
                                rot_bond_frames)
from .kernels.contact_loop import friction_loop, rot_friction_loop
from .kernels.pair_loop import repulsion_loop
from .kernels.particle_loop import body_force, elastic_wall, bonded_wall
from .kernels.neighbors import bond_csr, mark_bonded_pairs
from .kernels.integrate import same_positions, rotational_kinetic
from .lattice.particles import ID, RADIUS, DIM, QUAT, OMEGA, moment_of_inertia
from .loading import WallState
from .scene import Scene
from .state import BondTable, NeighborList, geometry_of
from .state.contacts import ContactTable


# evaluations at changed positions (momenta, moved walls) that need no re-preparation
_STEP_CHANGES = {"positions", "momenta", "walls", "orientations"}


class LSMError(RuntimeError):
    """A run cannot continue (coincident particles, numerical blow-up, ...)."""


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
                              "energies", "torques"]
    default_parameters = {}

    def __init__(self, effects, bonds=None, bond_tol=0.01, skin=None,
                 overlap_warning=0.5, **kwargs):
        super().__init__(**kwargs)
        self.scene = Scene(effects)
        if bonds is not None and self.scene.bond is None:
            raise ValueError("bonds were given but no bond effect is listed; add "
                             "ase_lsm.effects.ElasticBond(k=...) to effects")
        self._bonds_arg = None if bonds is None else self._check_bond_pairs(bonds)
        if not (bond_tol >= 0):
            raise ValueError(f"bond_tol must be >= 0, got {bond_tol!r}")
        self.bond_tol = float(bond_tol)
        if skin is not None and not (skin > 0 and np.isfinite(skin)):
            raise ValueError(f"skin must be a positive length, got {skin!r}")
        self._skin_arg = skin
        self.overlap_warning = float(overlap_warning)
        self.bonds = None
        self.nlist = None
        self.contacts = None
        self.walls = {w.label: WallState(w) for w in self.scene.walls}
        self._wall_hold = {}          # BondedWall label -> (ids, x0) of held particles
        self._e_damp = 0.0            # kinetic energy removed by damping (LSMVerlet)
        self._tags = None
        self.nsteps = 0
        self.energy_released = 0.0     # elastic energy removed by committed breaks
        self.nevaluations = 0
        self._staged = np.zeros(0, dtype=np.int64)
        self._staged_energy = 0.0
        self._staged_count = 0.0
        self._pending = False
        # the current positions' proposals were committed: re-evaluating them (an
        # observer asking for energies, a moved wall) proposes nothing new
        self._positions_committed = False
        self._p_eval = None
        self._snap = None
        self._f = None
        self._nlist_bonds_stale = True
        self._warned_overlap = False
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

    # ------------------------------------------------------------------ ASE glue
    def reset(self):
        super().reset()
        self._snap = None

    def set(self, **kwargs):
        changed = super().set(**kwargs)
        if changed:
            self.reset()
        return changed

    def check_state(self, atoms, tol=1e-15):
        s = self._snap
        if s is None:
            return list(all_changes)
        changes = []
        if not np.array_equal(s["positions"], atoms.arrays["positions"]):
            changes.append("positions")
        if not np.array_equal(s["numbers"], atoms.arrays["numbers"]):
            changes.append("numbers")
        if not np.array_equal(s["cell"], atoms.cell.array):
            changes.append("cell")
        if not np.array_equal(s["pbc"], atoms.pbc):
            changes.append("pbc")
        r = atoms.arrays.get(RADIUS)
        if r is None or not np.array_equal(s["radius"], r):
            changes.append("radius")
        ids = atoms.arrays.get(ID)
        if ids is None or not np.array_equal(s["ids"], ids):
            changes.append("ids")
        if s["masses"] is not None and not np.array_equal(
                s["masses"], atoms.arrays.get("masses")):
            changes.append("masses")
        if self.scene.needs_velocities and not np.array_equal(
                s["momenta"], atoms.arrays.get("momenta")):
            changes.append("momenta")
        if self.scene.uses_tags and not np.array_equal(s["tags"], atoms.get_tags()):
            changes.append("tags")
        if self.walls and any(not np.array_equal(s["walls"][k], w.origin)
                              for k, w in self.walls.items()):
            changes.append("walls")
        if self.scene.rotational:
            q = atoms.arrays.get(QUAT)
            if q is None or q.shape != s["quat"].shape:
                changes.append("rotation_arrays")     # re-validate (clear error)
            elif not np.array_equal(s["quat"], q):
                changes.append("orientations")
        return changes

    def _snapshot(self, atoms):
        a = atoms.arrays
        m = a.get("masses")
        p = a.get("momenta")
        self._snap = {
            "positions": a["positions"].copy(), "numbers": a["numbers"].copy(),
            "cell": atoms.cell.array.copy(), "pbc": atoms.pbc.copy(),
            "radius": a[RADIUS].copy(), "ids": a[ID].copy(),
            "masses": None if m is None else m.copy(),
            "momenta": None if (p is None or not self.scene.needs_velocities)
            else p.copy(),
            "tags": atoms.get_tags().copy() if self.scene.uses_tags else None,
            "walls": {k: w.origin.copy() for k, w in self.walls.items()},
            "quat": a[QUAT].copy() if self.scene.rotational else None}

    def calculate(self, atoms=None, properties=("energy",),
                  system_changes=all_changes):
        if atoms is None:
            raise ValueError("LatticeSolid.calculate needs the Atoms")
        if self._f is None or set(system_changes) - _STEP_CHANGES:
            self._prepare(atoms, system_changes)
        want_e_atom = "energies" in properties
        want_vir = "stress" in properties
        self._maybe_autocommit(atoms, properties)
        self._note_positions(system_changes)
        moved_walls = self._moved_walls(system_changes)
        energy, parts, e_atom, vir = self._evaluate(atoms, want_e_atom, want_vir)
        self._book_wall_work(moved_walls, system_changes)
        self.results = {"energy": energy, "free_energy": energy,
                        "forces": self._f, "energy_contributions": parts}
        if want_e_atom:
            self.results["energies"] = e_atom
        if want_vir:
            self.results["stress"] = self._stress(atoms, vir)
        if self._tq is not None:
            self.results["torques"] = self._tq
        if self._snap is None or set(system_changes) - _STEP_CHANGES:
            self._snapshot(atoms)
        else:   # the per-step path: only positions (momenta, walls) moved
            np.copyto(self._snap["positions"], atoms.arrays["positions"])
            if self._snap["momenta"] is not None:
                np.copyto(self._snap["momenta"], atoms.arrays["momenta"])
            for k, w in self.walls.items():
                np.copyto(self._snap["walls"][k], w.origin)
            if self._snap["quat"] is not None:
                np.copyto(self._snap["quat"], atoms.arrays[QUAT])

    # ------------------------------------------------------------- preparation
    def _prepare(self, atoms, system_changes):
        """Validate the Atoms and (re)build what the scene needs. Raises before work."""
        self._validate(atoms)
        a = atoms.arrays
        n = len(atoms)
        if self.scene.bond is not None:
            fresh = self.bonds is None
            if fresh:
                self._make_bonds(atoms)
            if self.bonds.localize(a[ID]):
                self._nlist_bonds_stale = True
            self._check_periodic_bonds()
            if self.scene.bond.rotational and not hasattr(self.bonds, "frame"):
                if not fresh:
                    # e.g. a table restored from a checkpoint: its body-frame
                    # references are not stored, and remaking them here would
                    # silently make every deformed bond stress-free
                    raise LSMError("this bond table has no RotationalBond reference "
                                   "frames (a checkpoint written before frames were stored?); "
                                   "RotationalBond tables must be made by the "
                                   "calculator")
                self._make_bond_frames(a["positions"], a[QUAT])
        if self.scene.pair_laws and self.nlist is None:
            self.nlist = NeighborList(self._default_skin(float(a[RADIUS].min())))
            if self.scene.friction is not None:
                self.contacts = ContactTable()
        if self.nlist is not None:
            self.nlist.x_build = None   # cell, radii or particles changed: rebuild
            self._nlist_bonds_stale = True
        if self._f is None or self._f.shape != (n, 3):
            self._f = np.zeros((n, 3))
        if self.scene.rotational:
            if self._tq is None or self._tq.shape != (n, 3):
                self._tq = np.zeros((n, 3))
            self._tq_all = self._tq
            if self._q_ref is not None and (self._q_ref.shape != (n, 4)
                                            or "ids" in system_changes):
                # particles changed: the rotation since the last step is unknown
                self._q_ref = None
        self._prepare_groups(atoms)

    def _prepare_groups(self, atoms):
        """Tag selections of body forces, walls and contact laws."""
        a = atoms.arrays
        tags = atoms.get_tags()
        self._tags = tags
        self._body_masks = [mask_of(e.tags, tags) for e in self.scene.body_forces]
        self._wall_masks = {}
        for w in self.scene.walls:
            if w.name == "ElasticWall":
                self._wall_masks[w.label] = mask_of(w.tags, tags)
                continue
            if w.label not in self._wall_hold:
                # (under MPI every rank takes this branch at the same evaluation and
                # holds its own particles; the count is global)
                held = np.flatnonzero(mask_of(w.tags, tags))
                if self._global_sum(len(held)) == 0:
                    raise ValueError(f"BondedWall {w.label!r} holds no particle: no "
                                     f"particle has a tag in {w.tags}")
                self._wall_hold[w.label] = (a[ID][held].copy(), a["positions"][held].copy()
                                            - self.walls[w.label].displacement)
            self._wall_masks[w.label] = _indices_of(a[ID], self._wall_hold[w.label][0],
                                                    w.label)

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

    def _make_bond_frames(self, x, q):
        """Bond directions in each particle's body frame at creation (stress-free).

        ``x``, ``q``: positions and orientations of the rows the bond table's local
        indices point at (under MPI: local + ghost rows)."""
        t = self.bonds
        frame = np.zeros((len(t), 12))
        rot_bond_frames(x, q, t.i, t.j, self.box, self.per, self.dim == 2, frame)
        t.frame = frame
        t.load = np.zeros((len(t), 4))     # (Fn, Fs, Mt, Mb) at the last evaluation
        t.e_now = np.full(len(t), np.nan)
        t.e_prev = np.full(len(t), np.nan)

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

    def _make_bonds(self, atoms):
        a = atoms.arrays
        self._build_bond_table(a["positions"], a[RADIUS], a[ID], len(atoms),
                               atoms.get_tags())

    def _build_bond_table(self, x, r, ids, n_local, tags=None):
        """The bond table of the rows of x; with ghost rows (n_local < len(x)) only
        bonds with at least one end in the first n_local rows are kept."""
        if self._bonds_arg is None:
            pairs = touching_pairs(x, r, self.box, self.per, self.bond_tol)
            within = self.scene.bond.within
            if within is not None and len(pairs):
                if tags is None:
                    raise ValueError("ElasticBond(within=...) needs particle tags")
                group = np.full(int(max(tags.max(), 0)) + 1, -1)
                for g, members in enumerate(within):
                    group[[t for t in members if t <= tags.max()]] = g
                gt = np.where(tags >= 0, group[np.maximum(tags, 0)], -1)
                gi, gj = gt[pairs[:, 0]], gt[pairs[:, 1]]
                pairs = pairs[(gi == gj) & (gi >= 0)]
            if n_local < len(x) and len(pairs):
                pairs = pairs[np.minimum(pairs[:, 0], pairs[:, 1]) < n_local]
            id_pairs = np.stack([ids[pairs[:, 0]], ids[pairs[:, 1]]], axis=1) \
                if len(pairs) else np.zeros((0, 2), dtype=np.int64)
        else:
            id_pairs = self._bonds_arg
            if n_local < len(x):
                mine = np.isin(id_pairs, ids[:n_local]).any(axis=1)
                id_pairs = id_pairs[mine]
        # rows sorted by (id_i, id_j): the bond loop then walks memory nearly in order
        lo = np.minimum(id_pairs[:, 0], id_pairs[:, 1])
        hi = np.maximum(id_pairs[:, 0], id_pairs[:, 1])
        order = np.lexsort((hi, lo))
        id_pairs = np.stack([lo[order], hi[order]], axis=1)
        eff = self.scene.bond
        table = BondTable(id_pairs[:, 0], id_pairs[:, 1], 0.0, eff.k, np.inf)
        table.localize(ids)
        r0 = np.empty(len(table))
        bond_lengths(x, table.i, table.j, self.box, self.per, r0)
        if np.any(r0 == 0):
            b = np.flatnonzero(r0 == 0)[0]
            raise ValueError(f"bond ({table.id_i[b]}, {table.id_j[b]}) joins two "
                             "coincident particles (distance 0): move them apart")
        table.r0[:] = r0
        table.r_break[:] = np.inf if eff.r_cut is None else eff.r_cut * r0
        self.bonds = table
        self._nlist_bonds_stale = True

    def _check_periodic_bonds(self):
        t = self.bonds
        if not self.per.any() or len(t) == 0:
            return
        lmin = self.box[self.per].min()
        reach = np.where(np.isfinite(t.r_break), t.r_break, t.r0).max()
        if reach >= 0.5 * lmin:
            raise ValueError(f"a bond can reach {reach:.6g}, at least half the periodic "
                             f"cell length {lmin:.6g}: enlarge the periodic box")

    # --------------------------------------------------------------- evaluation
    def _maybe_autocommit(self, atoms, properties):
        """Plain ASE dynamics: a force evaluation of a moving system is a new step.

        Commits the previous evaluation's proposals when forces are requested at new
        positions and the atoms carry momenta that changed since that evaluation or are
        non-zero (ASE's VelocityVerlet stores the half-step momenta before its force
        call). Energy-only requests (ASE's finite-difference forces) and evaluations of
        a system without motion (optimisers) never commit.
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
        if not self._pending or "forces" not in properties:
            return False
        p = atoms.arrays.get("momenta")
        if p is None:
            return False
        return bool(self._p_eval is None or p.shape != self._p_eval.shape
                    or not np.array_equal(p, self._p_eval) or p.any())

    def _evaluate(self, atoms, want_e_atom=False, want_vir=False):
        """Forces at atoms' positions into self._f; returns energies and virial."""
        a = atoms.arrays
        if self.scene.rotational:
            self._q_rows = a[QUAT]
            if self._q_ref is None:
                self._q_ref = a[QUAT].copy()
        energy, parts, e_atom, vir = self._evaluate_arrays(
            a["positions"], a.get(RADIUS), a[ID], self._f, len(atoms), want_e_atom,
            want_vir)
        energy += self._particle_effects(atoms, e_atom, parts)
        if not np.isfinite(energy):
            raise LSMError("the energy is not finite: the run has gone unstable "
                           "(time step too large for the stiffness?)")
        self._record_momenta(atoms)
        if self.scene.rotational:
            if self._q_eval is None or self._q_eval.shape != a[QUAT].shape:
                self._q_eval = a[QUAT].copy()
            else:
                self._q_eval[:] = a[QUAT]
            if self.dim == 2:
                self._tq[:, :2] = 0.0
        return energy, parts, e_atom, vir

    def _moved_walls(self, system_changes):
        """Walls moved since the last evaluation: {label: (old energy, old force,
        displacement)}."""
        if "walls" not in system_changes or self._snap is None:
            return {}
        out = {}
        for k, w in self.walls.items():
            d = w.origin - self._snap["walls"][k]
            if np.any(d != 0):
                out[k] = (w.energy, w.force.copy(), d)
        return out

    def _book_wall_work(self, moved, system_changes):
        """Work of moved walls on the particles (exact when the particles stood still:
        the change of the wall's potential energy; otherwise -F . displacement)."""
        still = "positions" not in system_changes
        for k, (e_old, f_old, d) in moved.items():
            w = self.walls[k]
            w.work += (w.energy - e_old) if still else float(-f_old @ d)

    def _particle_effects(self, atoms, e_atom, parts):
        """Body forces and walls (serial: rows = atoms)."""
        if not (self.scene.body_forces or self.scene.walls):
            return 0.0
        x = atoms.arrays["positions"]
        f = self._f
        want = e_atom is not None
        ea = e_atom if want else np.zeros(1)
        energy = 0.0
        for eff, sel in zip(self.scene.body_forces, self._body_masks):
            m = atoms.arrays["masses"] if "masses" in atoms.arrays else atoms.get_masses()
            if eff.name == "Gravity":
                acc, use_mass = np.asarray(eff.g), True
            else:
                acc, use_mass = np.asarray(eff.force), False
            e = body_force(x, m, sel, acc, use_mass, f, ea, want)
            parts[eff.name] = parts.get(eff.name, 0.0) + e
            energy += e
        for w in self.scene.walls:
            st = self.walls[w.label]
            fw = np.zeros(3)
            if w.name == "ElasticWall":
                e = elastic_wall(x, atoms.arrays[RADIUS], self._wall_masks[w.label],
                                 st.origin, st.normal, w.k, f, ea, want, fw)
            else:
                x0 = self._wall_hold[w.label][1]
                e = bonded_wall(x, self._wall_masks[w.label], x0, st.displacement,
                                st.normal, w.k, w.k_shear, f, ea, want, fw)
            st.force = fw
            st.energy = e
            parts[f"wall:{w.label}"] = e
            energy += e
        if self.dim == 2:
            f[:, 2] = 0.0
        return energy

    def _record_momenta(self, atoms):
        p = atoms.arrays.get("momenta")
        if p is not None:
            if self._p_eval is None or self._p_eval.shape != p.shape:
                self._p_eval = p.copy()
            else:
                self._p_eval[:] = p

    def _evaluate_arrays(self, x, r, ids, f, n_local, want_e_atom=False,
                         want_vir=False, rebuild=None):
        """Forces on the rows of x into f (same shape); energies and virial.

        Rows ``[:n_local]`` are the particles this process owns; further rows are ghost
        copies (domain decomposition): their forces are computed but meaningless, and
        bonds and pairs with a ghost end count half their energy and virial (the other
        half is counted where that end is owned). ``rebuild`` forces (True) or skips
        (False) the pair-list rebuild; None applies the half-skin test.
        """
        n = len(x)
        f[:] = 0.0
        rot = self.scene.rotational
        if rot:
            if (self._q_rows is None or len(self._q_rows) != n
                    or self._tq_all is None or len(self._tq_all) != n
                    or self._q_ref is None or len(self._q_ref) != n):
                raise LSMError("internal: the orientation and torque buffers do not "
                               "match the evaluated rows")
            self._tq_all[:] = 0.0
        e_atom = np.zeros(n) if want_e_atom else np.zeros(1)
        vir = np.zeros(6)
        parts = {}
        energy = 0.0
        staged = np.zeros(0, dtype=np.int64)
        if self.bonds is not None and self.scene.bond.rotational:
            t = self.bonds
            b = self.scene.bond
            broken = np.empty(len(t), dtype=np.int64)
            e, nb, bad = rot_bond_loop(
                x, self._q_rows, t.i, t.j, t.r0, t.k, b.ks, b.kb, b.kt,
                np.asarray(b.inv_strengths), t.frame, t.intact, self.box, self.per,
                f, self._tq_all, e_atom, want_e_atom, vir, want_vir, broken, n_local,
                t.e_now, t.load, t.r_now)
            if bad >= 0:
                raise LSMError(f"bonded particles {t.id_i[bad]} and {t.id_j[bad]} "
                               "(global ids) are at the same position: the run has "
                               "collapsed; reduce the time step or check the setup")
            staged = broken[:nb].copy()
            parts[b.name] = e
            energy += e
        elif self.bonds is not None:
            t = self.bonds
            broken = np.empty(len(t), dtype=np.int64)
            e, nb, bad = bond_loop(x, t.i, t.j, t.r0, t.k, t.r_break, t.intact,
                                   self.box, self.per, f, e_atom, want_e_atom, vir,
                                   want_vir, broken, n_local, t.r_now)
            if bad >= 0:
                raise LSMError(f"bonded particles {t.id_i[bad]} and {t.id_j[bad]} "
                               "(global ids) are at the same position: the run has "
                               "collapsed; reduce the time step or check the setup")
            staged = broken[:nb].copy()
            parts["ElasticBond"] = e
            energy += e
        if self.nlist is not None:
            energy += self._contacts(x, r, ids, staged, f, n_local, e_atom, want_e_atom,
                                     vir, want_vir, parts, rebuild)
        if self.dim == 2:
            f[:, 2] = 0.0
        if not np.isfinite(energy):
            raise LSMError("the energy is not finite: the run has gone unstable "
                           "(time step too large for the stiffness?)")
        self._staged = staged
        self._staged_count = float(len(staged))
        if len(staged):
            t = self.bonds
            si, sj = t.i[staged], t.j[staged]
            # weight 1/2 for a bond with a ghost end: it is staged on both ranks
            w = np.where((si < n_local) & (sj < n_local), 1.0, 0.5)
            self._staged_each = self._break_energy(staged, r)
            self._staged_energy = float(np.sum(w * self._staged_each))
            if n_local < n:
                self._staged_count = float(w.sum())
        else:
            self._staged_energy = 0.0
        self._pending = not self._positions_committed
        self.nevaluations += 1
        return energy, parts, e_atom if want_e_atom else None, vir

    def _contacts(self, x, r, ids, staged, f, n_local, e_atom, want_e_atom, vir,
                  want_vir, parts, rebuild=None):
        """Contact laws over the Verlet pair list (rebuilt by the half-skin test)."""
        nl = self.nlist
        n = len(x)
        if nl.needs_rebuild(x) if rebuild is None else rebuild:
            nl.build(x, r, self.box, self.per)
            self._pairs_built(n_local)
            self._nlist_bonds_stale = True
            if self.contacts is not None:
                self.contacts.remap(ids[nl.pi[:nl.npairs]], ids[nl.pj[:nl.npairs]])
        if self._nlist_bonds_stale:
            self._pb = self._bond_index_of_pairs(n)
            self._nlist_bonds_stale = False
            self._law_masks = self._pair_law_masks()
        intact = self._intact_after_staging(staged)
        energy = 0.0
        worst = 0.0
        for law, mask in zip(self.scene.pair_laws, self._law_masks):
            if law.name == "Repulsion":
                e, w, bad = repulsion_loop(x, r, nl.pi, nl.pj, self._pb, mask,
                                           nl.npairs, intact, law.k, self.box,
                                           self.per, f, e_atom, want_e_atom, vir,
                                           want_vir, n_local)
                worst = max(worst, w)
            elif law.rotational:
                c = self.contacts
                e, e_diss, bad = rot_friction_loop(
                    x, self._q_rows, self._q_ref, r, nl.pi, nl.pj, self._pb, mask,
                    nl.npairs, intact, law.k_n, law.k_s, law.mu_s, law.mu_d, self.box,
                    self.per, c.ft, c.d0, c.slip, c.active, c.new_ft, c.new_d0,
                    c.new_slip, c.new_active, f, self._tq_all, e_atom, want_e_atom, vir,
                    want_vir, n_local)
                c.stage(e_diss)
            else:
                c = self.contacts
                e, e_diss, bad = friction_loop(
                    x, r, nl.pi, nl.pj, self._pb, mask, nl.npairs, intact, law.k_n,
                    law.k_s, law.mu_s, law.mu_d, self.box, self.per, c.ft, c.d0,
                    c.slip, c.active, c.new_ft, c.new_d0, c.new_slip, c.new_active,
                    f, e_atom, want_e_atom, vir, want_vir, n_local)
                c.stage(e_diss)
            if bad >= 0:
                raise LSMError(f"particles {ids[nl.pi[bad]]} and {ids[nl.pj[bad]]} "
                               "(global ids) are at the same position (r = 0): the "
                               "contact normal is undefined; move them apart")
            parts[law.name] = parts.get(law.name, 0.0) + e
            energy += e
        if worst > self.overlap_warning and not self._warned_overlap:
            self._warned_overlap = True
            warnings.warn(f"an overlap of {worst:.3g} x (R_i + R_j) between unbonded "
                          "particles: linear repulsion saturates and fast particles "
                          "can pass through each other; use a smaller time step, "
                          "damping, or a less overlapping start", RuntimeWarning)
        return energy

    def _pair_law_masks(self):
        """Per contact law, which pair rows it governs (both tags selected)."""
        nl = self.nlist
        m = max(nl.npairs, 1)
        out = []
        for law in self.scene.pair_laws:
            mk = np.ones(m, dtype=np.bool_)
            if law.tags is not None:
                sel = mask_of(law.tags, self._tags)
                mk[:nl.npairs] = sel[nl.pi[:nl.npairs]] & sel[nl.pj[:nl.npairs]]
            out.append(mk)
        return out

    def _break_energy(self, staged, radius=None):
        """Elastic energy breaking bonds hand over, as velocity Verlet sees it (per bond).

        A bond that acted at the previous step (stretch s_p = r_p - r0) and is gone at
        this one (stretch s = r - r0) gave the particles only half a kick of its last
        force, so the energy leaving the elastic reservoir is
        k/2 s_p^2 + k/2 s_p (r - r_p) = k/2 s_p s; counting it so keeps the energy
        budget at O(dt^2) (counting k/2 s^2 leaves an O(dt) error per break).
        Without a previous step, k/2 s^2.
        """
        t = self.bonds
        if self.scene.bond.rotational:
            return self._rot_break_energy(staged, radius)
        k = t.k[staged]
        r = t.r_now[staged]
        rp = t.r_prev[staged]
        s = r - t.r0[staged]
        sp = rp - t.r0[staged]
        return np.where(np.isfinite(rp), 0.5 * k * sp * s, 0.5 * k * s * s)

    def _rot_break_energy(self, staged, radius):
        """Energy a breaking RotationalBond hands over (per bond), to O(dt^2).

        Over the step from the last committed evaluation (p) to the breaking one (n)
        the kicks transfer the trapezoidal work of the bond's force at p and of the
        contact law that replaces it at n, so the budget closes with
        ``(E_b(p) + E_b(n))/2 - (E_c(p) + E_c(n))/2``: E_b the bond's energy, E_c
        the energy the pair's contact law (Repulsion or a friction law: normal
        spring; a new contact has no shear spring) has at the same lengths. A bond
        breaking in compression thus keeps the normal energy the contact takes over
        (nothing is released when kn equals the contact stiffness).
        """
        t = self.bonds
        e, ep = t.e_now[staged], t.e_prev[staged]
        known = np.isfinite(ep)
        out = np.where(known, 0.5 * (e + ep), e)
        if not self.scene.pair_laws or radius is None:
            return out
        i, j = t.i[staged], t.j[staged]
        kc = np.zeros(len(staged))
        for law in self.scene.pair_laws:
            k = law.k if law.name == "Repulsion" else law.k_n
            sel = mask_of(law.tags, self._tags)
            kc = np.where((kc == 0) & sel[i] & sel[j], k, kc)
        rs = radius[i] + radius[j]
        ec_n = 0.5 * kc * np.maximum(rs - t.r_now[staged], 0.0) ** 2
        ec_p = 0.5 * kc * np.maximum(rs - t.r_prev[staged], 0.0) ** 2
        return out - np.where(known, 0.5 * (ec_n + ec_p), ec_n)

    def _pairs_built(self, n_local):
        """Hook after a pair-list build (the parallel subclass drops ghost-ghost pairs)."""

    def _intact_after_staging(self, staged):
        if self.bonds is None:
            return np.zeros(0, dtype=np.bool_)
        if len(staged) == 0:
            return self.bonds.intact
        intact = self.bonds.intact.copy()
        intact[staged] = False
        return intact

    def _bond_index_of_pairs(self, n):
        nl = self.nlist
        pb = np.full(max(nl.npairs, 1), -1, dtype=np.int64)
        if self.bonds is not None and len(self.bonds):
            t = self.bonds
            start = np.empty(n + 1, dtype=np.int64)
            other = np.empty(2 * len(t), dtype=np.int64)
            index = np.empty(2 * len(t), dtype=np.int64)
            bond_csr(n, t.i, t.j, start, other, index)
            mark_bonded_pairs(nl.pi, nl.pj, nl.npairs, start, other, index, pb)
        return pb

    def _stress(self, atoms, vir):
        cell = atoms.cell.array
        if self.dim == 2:
            vol = abs(np.linalg.det(cell[:2, :2]))
        else:
            vol = abs(atoms.cell.volume)
        if not vol > 0:
            raise PropertyNotImplementedError(
                "stress needs a cell with non-zero volume (area in 2D); set atoms.cell")
        return vir / vol

    # ----------------------------------------------------------------- stepping
    def commit(self, count=True):
        """Make the last evaluation's proposals permanent and count one step.

        ``count=False`` commits without counting a step (LSMVerlet uses it for the
        proposals at positions an observer set between two steps).
        """
        if self.bonds is not None:
            t = self.bonds
            t.r_prev, t.r_now = t.r_now, t.r_prev
            if hasattr(t, "e_now"):
                t.e_prev, t.e_now = t.e_now, t.e_prev
        if self.contacts is not None:
            self.contacts.commit()
        if self._q_eval is not None:
            # rotational friction measures rotations from the committed orientations
            self._q_ref, self._q_eval = self._q_eval, self._q_ref
        if len(self._staged):
            t = self.bonds
            t.intact[self._staged] = False
            t.break_step[self._staged] = self.nsteps
            t.e_released[self._staged] = self._staged_each
        # (under MPI the staged energy is the global sum, also on ranks staging none)
        self.energy_released += self._staged_energy
        self._staged = np.zeros(0, dtype=np.int64)
        self._staged_energy = 0.0
        self._staged_count = 0.0
        self._pending = False
        self._positions_committed = True
        if count:
            self.nsteps += 1

    @property
    def built(self):
        """Names of the state this calculator has allocated (what the scene required)."""
        out = set()
        if self.bonds is not None:
            out.add("bond_table")
        if self.nlist is not None:
            out.add("neighbor_list")
        if self.contacts is not None:
            out.add("contact_table")
        if self.scene.body_forces and self._tags is not None:
            out.add("body_forces")
        if self.walls:
            out.add("walls")
        if self.scene.damping:
            out.add("damping")
        if self._tq is not None:
            out.add("rotation")
        return frozenset(out)

    @property
    def energy_dissipated(self):
        """Energy removed by friction (slip, lost contacts) and damping [energy]."""
        fric = self.contacts.e_dissipated if self.contacts is not None else 0.0
        return fric + self._e_damp

    def energy_budget(self, atoms):
        """Energy terms of the run; ``total`` is conserved by the dynamics.

        ``kinetic + potential + released + dissipated - wall_work``: potential includes
        elastic (bonds, contacts, walls) and body-force potentials, ``released`` the
        elastic energy handed over by broken bonds, ``wall_work`` the work done on the
        particles by moving walls. With rotational particles (``lsm_omega``),
        ``kinetic_rotational`` = sum I |omega|^2 / 2 is listed and included in
        ``total``.
        """
        ek = atoms.get_kinetic_energy()
        ep = atoms.get_potential_energy()
        work = sum(w.work for w in self.walls.values())
        out = {"kinetic": ek, "potential": ep, "released": self.energy_released,
               "dissipated": self.energy_dissipated, "wall_work": work}
        if OMEGA in atoms.arrays:
            # (under MPI the sum over all ranks, like atoms.get_kinetic_energy())
            out["kinetic_rotational"] = self._global_sum(rotational_kinetic(
                atoms.arrays[OMEGA], moment_of_inertia(atoms)))
            ek = ek + out["kinetic_rotational"]
        out["total"] = ek + ep + self.energy_released + self.energy_dissipated - work
        return out

    def get_torques(self, atoms=None):
        """Torques [force length] (N, 3), world frame (rotational scenes only)."""
        if not self.scene.rotational:
            raise PropertyNotImplementedError(
                "torques exist only in scenes with a rotational effect")
        return self.get_property("torques", atoms).copy()

    def critical_timestep(self, atoms):
        """Provably stable time step 2 / omega_max for the current bonds and contacts.

        Gershgorin bound on the mass-weighted stiffness matrix (lsm-physics.md 2.4):
        omega_max^2 <= max_i sum_j k_ij (1/m_i + 1/sqrt(m_i m_j)), over intact bonds and
        (with Repulsion) every neighbour-list pair as a potential contact. Returns
        (dt_crit, global id of the particle attaining the bound).
        """
        if self._snap is None:
            self.get_forces(atoms)
        if self.scene.rotational:
            load = self._rotational_load(atoms.get_masses(), moment_of_inertia(atoms),
                                         atoms.arrays[RADIUS])
        else:
            load = self._stiffness_load(atoms.get_masses())
        if not len(load):
            return np.inf, -1
        a = int(np.argmax(load))
        if load[a] <= 0:
            return np.inf, -1
        return 2.0 / np.sqrt(load[a]), int(atoms.arrays[ID][a])

    def _rotational_load(self, m, inertia, r):
        """Gershgorin row sums with rotational degrees of freedom (lsm-physics.md 2.4).

        To first order each bond or contact couples the generalised coordinates
        (u_i, u_j, theta_i, theta_j) through a normal spring kn (c = [1, -1, 0, 0]), a
        shear spring ks on the contact-point displacement (c = [1, -1, l_i, l_j], lever
        arms l; r0/2 for a RotationalBond, R for a contact) and bending/twist springs
        (c = [0, 0, 1, -1]). A rank-one term k c c^T adds k |c_a| sum_b |c_b| to row a
        of M^-1/2 K M^-1/2 (c mass-weighted by 1/sqrt(m) or 1/sqrt(I)); the bound is
        the largest translational or rotational row, per particle. ``m``, ``inertia``,
        ``r``: per row the bond and pair indices point at (MPI: local + ghost rows).
        """
        n = len(m)
        sm = 1.0 / np.sqrt(m)
        si = 1.0 / np.sqrt(inertia)
        lt = np.zeros(n)
        lr = np.zeros(n)
        rows = []      # (i, j, kn, ks, kbt, l_i, l_j)
        k_n = max([getattr(law, "k", 0.0) if law.name == "Repulsion" else law.k_n
                   for law in self.scene.pair_laws], default=0.0)
        k_s = max([getattr(law, "k_s", 0.0) for law in self.scene.pair_laws],
                  default=0.0)
        if self.bonds is not None:
            t = self.bonds
            ok = t.intact
            b = self.scene.bond
            i, j = t.i[ok], t.j[ok]
            if b.rotational:
                ks = max(b.ks, k_s)
                rows.append((i, j, np.maximum(t.k[ok], k_n), ks,
                             max(b.kb, b.kt), 0.5 * t.r0[ok], 0.5 * t.r0[ok]))
            else:
                rows.append((i, j, np.maximum(t.k[ok], k_n), k_s, 0.0, r[i], r[j]))
        if self.nlist is not None:
            nl = self.nlist
            p = nl.npairs
            kn = np.zeros(p)
            ks = np.zeros(p)
            for law, mask in zip(self.scene.pair_laws, self._law_masks):
                kn += (law.k if law.name == "Repulsion" else law.k_n) * mask[:p]
                ks += getattr(law, "k_s", 0.0) * mask[:p]
            unb = (self._pb[:p] < 0) & (kn > 0)
            i, j = nl.pi[:p][unb], nl.pj[:p][unb]
            rows.append((i, j, kn[unb], ks[unb], 0.0, r[i], r[j]))
        for i, j, kn, ks, kbt, li, lj in rows:
            tot = sm[i] + sm[j] + li * si[i] + lj * si[j]
            np.add.at(lt, i, kn * sm[i] * (sm[i] + sm[j]) + ks * sm[i] * tot)
            np.add.at(lt, j, kn * sm[j] * (sm[i] + sm[j]) + ks * sm[j] * tot)
            np.add.at(lr, i, ks * li * si[i] * tot + kbt * si[i] * (si[i] + si[j]))
            np.add.at(lr, j, ks * lj * si[j] * tot + kbt * si[j] * (si[i] + si[j]))
        for w in self.scene.walls:
            sel = self._wall_masks[w.label]
            idx = np.flatnonzero(sel) if sel.dtype == np.bool_ else sel
            kw = max(w.k, getattr(w, "k_shear", 0.0))
            np.add.at(lt, idx, kw / m[idx])
        return np.maximum(lt, lr)

    def _stiffness_load(self, m):
        """Gershgorin row sums sum_j k_ij (1/m_i + 1/sqrt(m_i m_j)) per row of m."""
        load = np.zeros(len(m))
        ii, jj, kk = [], [], []
        k_law = [max(getattr(law, "k", 0.0), getattr(law, "k_n", 0.0),
                     getattr(law, "k_s", 0.0)) for law in self.scene.pair_laws]
        k_contact = max(k_law, default=0.0)
        if self.bonds is not None:
            t = self.bonds
            ok = t.intact
            ii.append(t.i[ok]); jj.append(t.j[ok])
            kk.append(np.maximum(t.k[ok], k_contact))   # the bond, or its contact
        if self.nlist is not None:
            nl = self.nlist
            n = nl.npairs
            kp = np.zeros(n)
            for kl, mask in zip(k_law, self._law_masks):
                kp += kl * mask[:n]
            unb = (self._pb[:n] < 0) & (kp > 0)   # a bonded pair is counted above
            ii.append(nl.pi[:n][unb]); jj.append(nl.pj[:n][unb])
            kk.append(kp[unb])
        for w in self.scene.walls:
            sel = self._wall_masks[w.label]
            idx = np.flatnonzero(sel) if sel.dtype == np.bool_ else sel
            kw = max(w.k, getattr(w, "k_shear", 0.0))
            np.add.at(load, idx, kw / m[idx])
        if not ii:
            return load
        i = np.concatenate(ii); j = np.concatenate(jj); k = np.concatenate(kk)
        cross = 1.0 / np.sqrt(m[i] * m[j])
        np.add.at(load, i, k * (1.0 / m[i] + cross))
        np.add.at(load, j, k * (1.0 / m[j] + cross))
        return load

    def _global_sums(self, values):
        """Element-wise sums of per-process scalars over all processes (serial: the
        values themselves; the parallel subclass all-reduces once)."""
        return np.asarray(values, dtype=float)

    def _global_sum(self, value):
        """Sum of a per-process scalar over all processes (the parallel subclass
        all-reduces; serially the value itself)."""
        return value

    def needs_forces(self, atoms):
        """True if the cached forces are not those of the atoms' current positions.

        (Collective in the parallel subclass: every rank gets the same answer.)
        """
        s = self._snap
        if s is None or not same_positions(atoms.arrays["positions"], s["positions"]):
            return True
        if s.get("quat") is not None and not np.array_equal(s["quat"],
                                                            atoms.arrays.get(QUAT)):
            return True         # an observer turned particles
        return any(not np.array_equal(s["walls"][k], w.origin)
                   for k, w in self.walls.items())


def touching_pairs(x, radius, box, per, tol):
    """Index pairs (i < j) with gap r - R_i - R_j <= tol (R_i + R_j); (n, 2) int64."""
    n = len(x)
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    rmax = float(radius.max())
    nl = NeighborList(skin=max(2.0 * tol * 2.0 * rmax, 1e-9 * rmax))
    nl.build(x, radius, box, per)
    pi, pj = nl.pi[:nl.npairs], nl.pj[:nl.npairs]
    d = np.empty((len(pi), 3))
    d[:] = x[pj] - x[pi]
    for ax in range(3):
        if per[ax]:
            d[:, ax] -= box[ax] * np.rint(d[:, ax] / box[ax])
    r = np.sqrt((d * d).sum(axis=1))
    keep = r <= (1.0 + tol) * (radius[pi] + radius[pj])
    return np.stack([pi[keep], pj[keep]], axis=1)


def _indices_of(ids, wanted, label):
    """Local indices of the global ids ``wanted`` in ``ids`` (all must be present)."""
    order = np.argsort(ids)
    pos = np.minimum(np.searchsorted(ids[order], wanted), len(ids) - 1)
    found = ids[order][pos] == wanted
    if not found.all():
        raise ValueError(f"particles {wanted[~found][:5].tolist()} held by wall "
                         f"{label!r} are missing from the Atoms")
    return order[pos].astype(np.int64)
