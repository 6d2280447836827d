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
   otherwise only the ghost positions are refreshed (one message per neighbour);
4. the serial kernels run on the local + ghost rows (``n_local`` rows first): bonds
   with a ghost end are evaluated on both ranks from bit-identical positions (ghosts
   carry the owner's raw coordinates; the kernels apply the minimum image as in
   serial), so both ranks stage the same breaks at the same evaluation; ghost forces
   are discarded (LAMMPS "newton off"), and such bonds and pairs count half their
   energy and virial on each side; body forces and walls act on the local rows;
5. one ``Allreduce(SUM)`` of [energies per effect, staged break energy and count,
   virial, force of each wall]: energy, stress, ``energy_released``, the broken-bond
   count and every wall's force and energy (``calc.walls``) are global on every rank,
   so loaders move the walls identically everywhere and the wall work booked from
   them agrees.

Walls: the origins ride in the ``Allreduce(MAX)`` of step 1 (a wall at different
positions on different ranks is refused); a BondedWall's held particles (global id,
reference position x0: ``_wall_hold``) are this rank's own, their rows travel with
leaving particles at a migration and the local index list is rebuilt after it.

Rotation (RotationalBond, RotationalFriction, RotationalVerlet): ghosts also carry the
orientation (refreshed with the positions, in the same message) and the committed
reference orientation ``_q_ref`` (at rebuilds; between them commit() swaps in the
orientations of the evaluation, the owner's for a ghost); torques of ghost rows are
discarded; the RotationalBond attributes ``frame``, ``load``, ``e_now``, ``e_prev``
and a leaving particle's ``_q_ref`` travel with its rows at a migration.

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

from ..calculator import LatticeSolid, LSMError
from ..kernels.bond_loop import bond_lengths
from ..kernels.neighbors import max_displacement2
from ..lattice.particles import ID, RADIUS, QUAT, INERTIA_FACTOR
from ..state import BondTable, NeighborList
from ..state.contacts import ContactTable
from ..state.bonds import COLUMNS
from .comm import allreduce, world
from .exchange import Exchanger, layout_of

_BOND_LAYOUT = [("break_step", np.dtype(np.int64), (), 8),
                ("id_i", np.dtype(np.int64), (), 8),
                ("id_j", np.dtype(np.int64), (), 8),
                ("intact", np.dtype(np.bool_), (), 1),
                ("k", np.dtype(np.float64), (), 8),
                ("r0", np.dtype(np.float64), (), 8),
                ("r_break", np.dtype(np.float64), (), 8),
                ("r_now", np.dtype(np.float64), (), 8),
                ("r_prev", np.dtype(np.float64), (), 8),
                ("e_released", np.dtype(np.float64), (), 8)]
# RotationalBond per-bond attributes (not in COLUMNS) travel with the bond rows
_ROT_BOND_LAYOUT = [("e_now", np.dtype(np.float64), (), 8),
                    ("e_prev", np.dtype(np.float64), (), 8),
                    ("frame", np.dtype(np.float64), (12,), 96),
                    ("load", np.dtype(np.float64), (4,), 32)]
_ROT_BOND_ATTRS = [lay[0] for lay in _ROT_BOND_LAYOUT]
# the committed reference orientation of a migrating particle (RotationalFriction
# increments), sent with its atoms.arrays rows
_QREF = "__lsm_q_ref"
_HOLD_LAYOUT = [("id", np.dtype(np.int64), (), 8),
                ("x0", np.dtype(np.float64), (3,), 24)]
_CONTACT_LAYOUT = [("active", np.dtype(np.bool_), (), 1),
                   ("d0", np.dtype(np.float64), (3,), 24),
                   ("ft", np.dtype(np.float64), (3,), 24),
                   ("hi", np.dtype(np.int64), (), 8),
                   ("lo", np.dtype(np.int64), (), 8),
                   ("slip", np.dtype(np.bool_), (), 1)]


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
        self._recvbuf = None
        self._x_build_local = None
        self._inf_len = 0.0
        self._n_broken_global = 0.0
        self.t_comm = 0.0     # seconds in per-step messages and reductions (incl. wait)

    # ------------------------------------------------------------- collective ASE glue
    def check_state(self, atoms, tol=1e-15):
        changes = super().check_state(atoms, tol)
        flags = allreduce(self.comm, [1.0 if changes else 0.0,
                                      1.0 if "positions" in changes else 0.0,
                                      1.0 if "walls" in changes else 0.0], "max")
        # "positions" and "walls" are global: the wall work booking (exact when no
        # particle moved anywhere) and the committed-positions flag agree on all ranks
        for name, flag in (("positions", flags[1]), ("walls", flags[2])):
            if flag and name not in changes:
                changes.append(name)
        if flags[0] and not changes:
            changes = ["positions"]   # another rank changed: evaluate together
        return changes

    def needs_forces(self, atoms):
        self._sync_view(atoms)
        local = super().needs_forces(atoms)
        t0 = time.perf_counter()
        out = bool(allreduce(self.comm, [1.0 if local else 0.0], "max")[0])
        self.t_comm += time.perf_counter() - t0
        return out

    # --------------------------------------------------------------------- calculate
    def calculate(self, atoms=None, properties=("energy",),
                  system_changes=("positions",)):
        if atoms is None:
            raise ValueError("ParallelLatticeSolid.calculate needs the Atoms")
        if self.comm is None:
            self.comm = getattr(atoms, "comm", None) or world()
        full = self._f_all is None or bool(set(system_changes)
                                            - {"positions", "momenta", "walls",
                                               "orientations"})
        if not full:
            self._sync_view(atoms)
        moved = full or self._moved_half_skin(atoms)
        commit = self._autocommit_wanted(atoms, properties)
        walls = list(self.walls.values())
        vec = [float(full), float(moved), float(commit)]
        for st in walls:          # max(o) == -max(-o): the same wall on every rank
            vec += list(st.origin) + list(-st.origin)
        t0 = time.perf_counter()
        flags = allreduce(self.comm, vec, "max")
        self.t_comm += time.perf_counter() - t0
        for i, st in enumerate(walls):
            o = flags[3 + 6 * i:9 + 6 * i]
            if np.any(o[:3] != -o[3:]):
                raise LSMError(f"wall {st.effect.label!r} is at different positions on "
                               "different ranks: move walls on every rank (attach the "
                               "loaders on every rank, they then move it identically)")
        if flags[2]:
            self._refuse_autocommit()      # the same on every rank (global flag)
            self.commit()
        self._note_positions(system_changes)
        if flags[0]:
            self._prepare_parallel(atoms)
            rebuilt = True
        elif flags[1]:
            self._rebuild(atoms)
            rebuilt = True
        else:
            rot = self.scene.rotational
            if rot:
                self._q_all[:self.n_local] = atoms.arrays[QUAT]
            t0 = time.perf_counter()
            if rot:     # orientations in the same message as the positions
                self.exchanger.ghost_state(self._x_all, self._q_all, self._export,
                                           self._ghost_slices, self._sendbuf,
                                           self._recvbuf)
            else:
                self.exchanger.ghost_positions(self._x_all, self._export,
                                               self._ghost_slices, self._sendbuf)
            self.t_comm += time.perf_counter() - t0
            rebuilt = False
        if self.scene.rotational:
            self._q_rows = self._q_all
            if self._q_ref is None or len(self._q_ref) != len(self._q_all):
                # (e.g. after a guard restore) rotations are measured from here, as
                # serially; every rank does this at the same evaluation
                self._q_ref = self._q_all.copy()
        want_e_atom = "energies" in properties
        want_vir = "stress" in properties
        n = self.n_local
        moved_walls = self._moved_walls(system_changes)   # global force and energy
        e, parts, e_atom, vir = self._evaluate_arrays(
            self._x_all, self._r_all, self._ids_all, self._f_all, n, want_e_atom,
            want_vir, rebuild=rebuilt)
        self._particle_effects(atoms, e_atom, parts)  # body forces, walls: local rows
        self._record_momenta(atoms)
        if self.scene.rotational:
            # orientations of every row at this evaluation: commit() makes them the
            # reference (local rows and ghost rows alike: ghost rows are the owner's)
            if self._q_eval is None or self._q_eval.shape != self._q_all.shape:
                self._q_eval = self._q_all.copy()
            else:
                self._q_eval[:] = self._q_all
            if self.dim == 2:
                self._tq[:, :2] = 0.0     # ghost torques are discarded (never read)
        names = list(parts)
        c = self.contacts
        k = len(names)
        vec = np.zeros(k + 9 + 3 * len(walls))
        vec[:k] = [parts[nm] for nm in names]
        vec[k] = self._staged_energy
        vec[k + 1] = self._staged_count
        vec[k + 2] = c._staged_diss if c is not None else 0.0
        vec[k + 3:k + 9] = vir
        for i, st in enumerate(walls):
            vec[k + 9 + 3 * i:k + 12 + 3 * i] = st.force     # this rank's particles
        t0 = time.perf_counter()
        tot = allreduce(self.comm, vec, "sum")
        self.t_comm += time.perf_counter() - t0
        parts = {nm: float(tot[i]) for i, nm in enumerate(names)}
        energy = 0.0
        for nm in names:
            energy += parts[nm]
        if not np.isfinite(energy):
            raise LSMError("the energy is not finite: the run has gone unstable "
                           "(time step too large for the stiffness?)")
        self._staged_energy = float(tot[k])
        self._staged_count = float(tot[k + 1])
        if c is not None:
            c._staged_diss = float(tot[k + 2])     # global: commit adds it everywhere
        vir = tot[k + 3:k + 9]
        for i, st in enumerate(walls):
            # global force and energy of the wall: the same on every rank, so a servo
            # moves it identically everywhere and the work booking agrees
            st.force = np.array(tot[k + 9 + 3 * i:k + 12 + 3 * i])
            st.energy = parts[f"wall:{st.effect.label}"]
        self._book_wall_work(moved_walls, system_changes)
        self.results = {"energy": energy, "free_energy": energy, "forces": self._f,
                        "energy_contributions": parts}
        if self._tq is not None:
            self.results["torques"] = self._tq
        if want_e_atom:
            self.results["energies"] = e_atom[:n]
        if want_vir:
            self.results["stress"] = self._stress(atoms, vir)
        if self._snap is None or rebuilt or set(system_changes) - {
                "positions", "momenta", "orientations"}:
            self._snapshot(atoms)
        else:
            np.copyto(self._snap["positions"], atoms.arrays["positions"])
            if self._snap["momenta"] is not None:
                np.copyto(self._snap["momenta"], atoms.arrays["momenta"])
            for lb, st in self.walls.items():
                np.copyto(self._snap["walls"][lb], st.origin)
            if self._snap["quat"] is not None:
                np.copyto(self._snap["quat"], atoms.arrays[QUAT])

    def commit(self, count=True):
        self._n_broken_global += self._staged_count   # global: reduced in calculate
        super().commit(count)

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
        xb = self._x_build_local
        x = atoms.arrays["positions"]
        if xb is None or xb.shape != x.shape:
            return True
        return max_displacement2(x, xb) > (0.5 * self.skin) ** 2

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
        self.skin = self._default_skin(self.r_min)
        self._migrate(atoms)
        if self.scene.bond is not None and self.bonds is None:
            halo0 = 2.0 * self.r_max * (1.0 + self.bond_tol) + self.skin
            self._decorate(atoms, self._check_halo(halo0))
            try:
                self._build_bond_table(self._x_all, self._r_all, self._ids_all,
                                       self.n_local, self._tags_all)
            except ValueError as err:
                raise LSMError(f"{err} (rank {self.comm.Get_rank()}: with explicit "
                               "bonds, both ends must lie within the initial halo "
                               f"{halo0:.6g} of each other's subdomain)") from None
            if self.scene.bond.rotational:
                # from local + ghost rows: both holders of a boundary bond compute its
                # frame from bit-identical positions and orientations
                self._make_bond_frames(self._x_all, self._q_all)
            self._update_inf_len()
        elif (self.bonds is not None and self.scene.bond.rotational
              and not hasattr(self.bonds, "frame")):
            raise LSMError("this bond table has no RotationalBond reference frames "
                           "(RotationalBond tables must be made by the calculator)")
        if self.scene.pair_laws and self.nlist is None:
            self.nlist = NeighborList(self.skin)
            if self.scene.friction is not None:
                self.contacts = ContactTable()
        self._decorate(atoms, self._halo())
        self._groups(atoms)
        if self.bonds is not None:
            self._check_periodic_bonds()
            self._n_broken_global = allreduce(self.comm, [self._bond_weights(
                ~self.bonds.intact).sum()], "sum")[0]

    def _rebuild(self, atoms):
        self._migrate(atoms)
        self._decorate(atoms, self._halo())
        self._groups(atoms)

    def _groups(self, atoms):
        """Tag selections for the new local set; contact-law masks need ghost tags."""
        self._prepare_groups(atoms)       # body-force masks over the local rows
        self._tags = self._tags_all       # pair rows index local + ghost rows

    def _bond_weights(self, rows):
        t = self.bonds
        n = self.n_local
        i, j = t.i[rows], t.j[rows]
        return np.where((i < n) & (j < n), 1.0, 0.5)

    def _check_halo(self, halo):
        w = self.domain.min_width()
        if not halo < w:
            raise LSMError(
                f"the ghost halo {halo:.6g} (bond reach or contact range 2 R_max, plus "
                f"skin {self.skin:.6g}) is not smaller than the subdomain width "
                f"{w:.6g} ({self.domain.describe()}): use fewer ranks along that axis "
                "(distribute(atoms, grid=...)), a larger system, or a smaller skin")
        return halo

    def _halo(self):
        reach = 0.0
        t = self.bonds
        if t is not None and len(t):
            ok = t.intact
            fin = ok & np.isfinite(t.r_break)
            if fin.any():
                reach = float(t.r_break[fin].max())
            if (ok & ~np.isfinite(t.r_break)).any():
                reach = max(reach, self._inf_len + self.skin)
        reach = allreduce(self.comm, [reach], "max")[0]
        return self._check_halo(max(reach, 2.0 * self.r_max) + self.skin)

    # ------------------------------------------------------------------ migration
    def _migrate(self, atoms):
        """Send particles (all arrays) and their bond rows to their new owners."""
        dom = self.domain
        a = atoms.arrays
        x = a["positions"]
        ids = a[ID]
        own = dom.owner(x)
        leave = own != dom.rank
        nbrs = dom.neighbours
        if leave.any():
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
        g = allreduce(self.comm, sig + [-v for v in sig], "max")
        if np.any(g[:3] != -g[3:]):
            raise LSMError("ranks hold different per-particle arrays (here: "
                           f"{sorted(a)}): set arrays on every rank, e.g. call "
                           "atoms.set_momenta on all ranks, not only on rank 0")
        rot = self.scene.rotational
        pa = a
        if rot:
            # committed reference orientations of the local rows travel with them
            n0 = len(ids)
            qr = self._q_ref
            qr = (qr[:n0].copy() if qr is not None and len(qr) >= n0
                  and self._x_all is not None and len(qr) == len(self._x_all)
                  else a[QUAT].copy())
            pa = dict(a)
            pa[_QREF] = qr
            lay_p = layout_of(pa)
        t = self.bonds
        cols = t.as_dict() if t is not None else None
        rot_bond = cols is not None and self.scene.bond.rotational
        if rot_bond:
            for c in _ROT_BOND_ATTRS:
                cols[c] = getattr(t, c)
        ccols = self._contact_rows()
        none = ({}, np.zeros(0, np.int64))
        # BondedWall held particles (global id, reference position x0) of this rank:
        # the rows of leaving particles travel with them (labels in scene order, the
        # same on every rank: all ranks make the held sets at the same evaluation)
        holds = [(w.label, {"id": np.asarray(self._wall_hold[w.label][0], np.int64),
                            "x0": np.ascontiguousarray(self._wall_hold[w.label][1])})
                 for w in self.scene.walls if w.label in self._wall_hold]
        blocks = {}
        for q in nbrs:
            prow = np.flatnonzero(own == q)
            gone = ids[prow]
            blocks[q] = [(pa, prow), none, none] + [
                (h, np.flatnonzero(np.isin(h["id"], gone))) for _, h in holds]
            if cols is not None:
                brow = np.flatnonzero(np.isin(cols["id_i"], gone)
                                      | np.isin(cols["id_j"], gone))
                blocks[q][1] = (cols, brow)
            if ccols is not None:
                crow = np.flatnonzero(np.isin(ccols["lo"], gone)
                                      | np.isin(ccols["hi"], gone))
                blocks[q][2] = (ccols, crow)
        bond_lay = (_BOND_LAYOUT + (_ROT_BOND_LAYOUT if rot_bond else [])) if cols else []
        got = self.exchanger.rows(blocks, [lay_p, bond_lay,
                                           _CONTACT_LAYOUT if ccols is not None else []]
                                  + [_HOLD_LAYOUT] * len(holds))
        if holds:
            left = ids[leave]
            for h, (label, cur) in enumerate(holds):
                keep = ~np.isin(cur["id"], left)
                parts = [got[q][3 + h] for q in nbrs]
                self._wall_hold[label] = (
                    np.concatenate([cur["id"][keep]] + [g["id"] for g in parts]),
                    np.concatenate([cur["x0"][keep]] + [g["x0"] for g in parts]))
        if ccols is not None:
            self._merge_contacts([got[q][2] for q in nbrs])
        stay = ~leave
        if leave.any() or any(len(got[q][0].get(ID, ())) for q in nbrs):
            for name in list(pa):
                parts = [pa[name][stay]] + [got[q][0][name] for q in nbrs]
                merged_p = np.ascontiguousarray(np.concatenate(parts))
                if name == _QREF:
                    qr = merged_p
                else:
                    a[name] = merged_p
        if rot:
            self._q_ref = qr           # local rows only until _decorate adds ghosts
        if cols is not None:
            cnames = list(COLUMNS) + (_ROT_BOND_ATTRS if rot_bond else [])
            merged = {c: np.concatenate([cols[c]] + [got[q][1][c] for q in nbrs])
                      for c in cnames}
            order = np.lexsort((merged["id_j"], merged["id_i"]))
            mi, mj = merged["id_i"][order], merged["id_j"][order]
            keep = np.ones(len(order), dtype=bool)
            keep[1:] = (mi[1:] != mi[:-1]) | (mj[1:] != mj[:-1])
            rows = order[keep]
            mine = a[ID]
            held = np.isin(merged["id_i"][rows], mine) | np.isin(merged["id_j"][rows],
                                                                  mine)
            rows = rows[held]
            self.bonds = BondTable.from_columns({c: merged[c][rows] for c in COLUMNS})
            if rot_bond:
                for c in _ROT_BOND_ATTRS:
                    setattr(self.bonds, c, np.ascontiguousarray(merged[c][rows]))
        self.n_local = len(atoms)

    def _contact_rows(self):
        """Active contact history in canonical orientation (lower id -> higher id)."""
        c = self.contacts
        if c is None:
            return None
        act = np.flatnonzero(c.active)
        sg = c.sign[act][:, None] if len(c.sign) else np.ones((len(act), 1))
        keys = c.keys[act] if len(c.keys) else np.zeros((0, 2), dtype=np.int64)
        return {"active": np.ones(len(act), dtype=np.bool_),
                "d0": np.ascontiguousarray(c.d0[act] * sg),
                "ft": np.ascontiguousarray(c.ft[act] * sg),
                "hi": np.ascontiguousarray(keys[:, 1]),
                "lo": np.ascontiguousarray(keys[:, 0]),
                "slip": c.slip[act].copy()}

    def _merge_contacts(self, received):
        """Append received history rows; the pair-list rebuild re-attaches them by id
        pair (ContactTable.remap), rows for pairs this rank no longer holds vanish."""
        rows = [r for r in received if len(r["lo"])]
        if not rows:
            return
        c = self.contacts
        n_old = len(c.keys)
        keys = np.concatenate([c.keys.reshape(-1, 2)]
                              + [np.stack([r["lo"], r["hi"]], axis=1) for r in rows])
        sign = np.concatenate([c.sign[:n_old]] + [np.ones(len(r["lo"])) for r in rows])
        ft = np.concatenate([c.ft[:n_old]] + [r["ft"] for r in rows])
        d0 = np.concatenate([c.d0[:n_old]] + [r["d0"] for r in rows])
        slip = np.concatenate([c.slip[:n_old]] + [r["slip"] for r in rows])
        active = np.concatenate([c.active[:n_old]] + [r["active"] for r in rows])
        c._alloc(len(keys))
        c.keys, c.sign = keys, sign
        c.ft[:], c.d0[:], c.slip[:], c.active[:] = ft, d0, slip, active

    # --------------------------------------------------------------------- ghosts
    def _decorate(self, atoms, halo):
        """Rebuild the ghost layer of width ``halo``; reset buffers and lists."""
        dom = self.domain
        a = atoms.arrays
        n = len(atoms)
        xl = np.ascontiguousarray(a["positions"])
        xw = dom.wrap(xl)
        h2 = halo * halo
        export = {q: np.flatnonzero(dom.distance2_to(q, xw) < h2) for q in dom.neighbours}
        mine = {"ids": a[ID], "mass": atoms.get_masses(), "positions": xl,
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
        got = self.exchanger.rows({q: [(mine, export[q])] for q in dom.neighbours}, [lay])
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
        self._x_all = np.ascontiguousarray(np.concatenate(xs))
        self._r_all = np.ascontiguousarray(np.concatenate(rs))
        self._ids_all = np.ascontiguousarray(np.concatenate(ids), dtype=np.int64)
        self._m_all = np.ascontiguousarray(np.concatenate(ms))
        self._tags_all = np.ascontiguousarray(np.concatenate(ts))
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
        self._nlist_bonds_stale = True
        if self.bonds is not None:
            t = self.bonds
            try:
                t._ids_seen = None
                t.localize(self._ids_all, allow_missing=~t.intact)
            except ValueError as err:
                raise LSMError(
                    f"rank {dom.rank}: an intact bond's far end is not within the ghost "
                    f"halo {halo:.6g}: {err}. A bond stretched beyond the halo between "
                    "two rebuilds (time step too large or unstable run)") from None
            self._update_inf_len()

    def _update_inf_len(self):
        """Longest intact unbreakable bond now (global): the next halo's bond reach."""
        t = self.bonds
        if self.scene.bond.r_cut is None:
            inf = t.intact & ~np.isfinite(t.r_break)
            ln = np.empty(int(inf.sum()))
            bond_lengths(self._x_all, t.i[inf], t.j[inf], self.box, self.per, ln)
            self._inf_len = allreduce(self.comm, [ln.max() if len(ln) else 0.0],
                                      "max")[0]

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

    # ----------------------------------------------------------------- reductions
    def critical_timestep(self, atoms):
        """Global Gershgorin time step bound (collective); (dt, global id)."""
        if self._snap is None or self._f_all is None:
            self.get_forces(atoms)
        if self.scene.rotational:
            c = INERTIA_FACTOR[self.dim]
            inertia = c * self._m_all * self._r_all ** 2
            load = self._rotational_load(self._m_all, inertia,
                                         self._r_all)[:self.n_local]
        else:
            load = self._stiffness_load(self._m_all)[:self.n_local]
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

    def _global_sum(self, value):
        """Sum of a local scalar over all ranks (collective)."""
        return float(allreduce(self.comm, [value], "sum")[0])

    def _global_sums(self, values):
        """Element-wise sums of local scalars over all ranks (one collective)."""
        return np.asarray(allreduce(self.comm, list(values), "sum"), dtype=float)

    def get_number_of_broken_bonds(self):
        """Broken bonds in the whole system (no communication: kept by commit)."""
        return int(round(self._n_broken_global))

    @property
    def ghost_ids(self):
        return self._ids_all[self.n_local:] if self._ids_all is not None else None
