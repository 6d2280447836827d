"""Stability guard: detect numerical blow-up early, stop cleanly, keep the last good state.

:class:`ase_lsm.md.LSMVerlet` runs one by default. It checks

* every step (under MPI the flags are reduced every second step): all forces finite
  (NaN/inf), and no particle moving more than
  ``max_step_fraction`` x its radius in one step (``|v| dt``; beyond ~R particles tunnel
  through each other, lsm-physics.md 5.9; moving more than the skin is fine, the
  neighbour list is checked before every evaluation);
* every ``every`` steps: the energy budget total (kinetic + potential + released +
  dissipated - wall work, a constant of the dynamics) has not grown by more than
  ``energy_growth`` x the largest energy scale seen so far (an unstable mode grows
  exponentially, so this trips within a few checks; a source-free run cannot grow).

Every ``every`` steps that pass, it keeps an in-memory copy of the state that changes
(positions, momenta, bond states, contact history, walls, counters). On a failure it
puts that last good state back into the Atoms and the calculator, writes it as a
checkpoint (``ase_lsm.io.write_checkpoint``; resumable with ``read_checkpoint``) to a
file that does not exist yet (never overwriting one), and raises ``LSMError`` saying
what happened, where, and where the state is.
"""
import os

import numpy as np

from ..calculator import LSMError
from ..lattice.particles import ID, RADIUS


def _fresh_path(path):
    """``path``, or path with a numeric suffix if it exists (never overwrite)."""
    if not os.path.exists(path):
        return path
    root, ext = os.path.splitext(path)
    k = 1
    while os.path.exists(f"{root}.{k}{ext}"):
        k += 1
    return f"{root}.{k}{ext}"


class StabilityGuard:
    """Blow-up detection with a rescue checkpoint.

    Parameters
    ----------
    dyn : LSMVerlet
    every : int
        Steps between energy checks and in-memory snapshots.
    rescue : str or None
        Checkpoint path for the last good state on failure (a numeric suffix is added
        if it exists); None keeps it in memory only (restored into the Atoms).
    energy_growth : float [1]
        Allowed growth of the energy total relative to the largest energy scale seen.
    max_step_fraction : float [1]
        Largest allowed |v| dt / R in one step.
    """

    def __init__(self, dyn, every=10, rescue="lsm_rescue.h5", energy_growth=1.0,
                 max_step_fraction=0.5):
        self.dyn = dyn
        self.every = int(every)
        if self.every < 1:
            raise ValueError(f"every must be >= 1, got {every!r}")
        self.rescue = rescue
        self.energy_growth = float(energy_growth)
        self.max_step_fraction = float(max_step_fraction)
        self.good = None
        atoms = dyn.atoms
        r = atoms.arrays[RADIUS]
        self.r_min = float(r.min()) if len(r) else np.inf   # this rank's particles
        comm = getattr(atoms.calc, "comm", None)
        self.parallel = comm is not None and getattr(comm, "size", 1) > 1
        self.e_ref = None
        self.scale0 = 0.0
        self.scale = 0.0
        self.driven = False
        self._moved = False
        self._bad = None
        self.checks = 0

    # ------------------------------------------------------------------ checks
    def after_step(self, forces_ok, vmax):
        """Called by the integrator after each committed step; vmax = max |v|."""
        dyn = self.dyn
        atoms = dyn.atoms
        calc = atoms.calc
        bad = None
        if not forces_ok:
            bad = "non-finite forces (NaN or inf)"
        elif not vmax * dyn.dt <= self.max_step_fraction * self.r_min:
            a = atoms.arrays
            m = a["masses"] if "masses" in a else atoms.get_masses()
            v = np.sqrt((a["momenta"] ** 2).sum(axis=1)) / m
            frac = v * dyn.dt / a[RADIUS]
            k = int(np.argmax(frac))
            if not frac[k] <= self.max_step_fraction:
                bad = (f"particle {a[ID][k]} (global id) moves {frac[k]:.3g} x its "
                       f"radius in one step (|v| = {v[k]:.3g}): particles would pass "
                       "through each other")
        if self.parallel:
            # one reduction every second step for both flags (a non-finite energy is
            # already seen by every rank through the calculator's own reduction)
            self._bad = self._bad or bad
            if calc.nsteps % 2 == 0 or calc.nsteps % self.every == 0:
                flags = calc._global_sums([1.0 if self._bad else 0.0,
                                           float(self._moved)])
                bad_local, self._bad, self._moved = self._bad, None, False
                if flags[0] > 0:
                    self.fail(bad_local or "another rank detected a blow-up")
                if flags[1] > 0:
                    self.driven = True
        else:
            if bad:
                self.fail(bad)
            if self._moved:
                self.driven = True
                self._moved = False
        if calc.nsteps % self.every == 0:
            self._check_energy()

    def rebase(self):
        """Take the current energy as the new reference (the user may have changed the
        state between runs); the last good state is kept (no copy here)."""
        if self.good is None:
            self._check_energy()
            return
        b = self.dyn.atoms.calc.energy_budget(self.dyn.atoms)
        self.e_ref = b["total"]
        self.scale0 = max(self.scale0, sum(abs(v) for k, v in b.items()
                                           if k not in ("total", "released",
                                                        "dissipated", "wall_work")))

    def note_observers(self, x):
        """Before a step: did an observer move particles since the last evaluation?
        That is an energy source the budget cannot see (e.g. a prescribed source): the
        next energy check then re-bases instead of testing. (Local; reduced with the
        step's other flags in :meth:`after_step`.)"""
        from ..kernels.integrate import same_positions
        snap = self.dyn.atoms.calc._snap
        if snap is None or not same_positions(x, snap["positions"]):
            self._moved = True

    def _check_energy(self):
        atoms = self.dyn.atoms
        b = atoms.calc.energy_budget(atoms)
        total = b["total"]
        if not np.isfinite(total):
            self.fail("the energy is not finite")
        if self.e_ref is None or self.driven:
            self.driven = False
            self.e_ref = total - self._flows(b)
            self.scale0 = max(self.scale0, sum(abs(v) for k, v in b.items()
                                               if k not in ("total", "released",
                                                            "dissipated", "wall_work")))
        # energy may legitimately flow in (walls) and out (breaks, friction, damping);
        # the total is conserved, so growth is measured against the start scale plus
        # those flows
        self.scale = max(self.scale0 + abs(b["wall_work"]) + abs(b["released"])
                         + abs(b["dissipated"]), 1e-300)
        growth = total - self._flows(b) - self.e_ref
        if growth > self.energy_growth * self.scale:
            self.fail(f"the energy total grew by {growth:.3g} (scale {self.scale:.3g}) "
                      "with no source: an unstable mode (time step above the stability "
                      "limit of the current contacts?)")
        self.checks += 1
        self.snapshot()

    @staticmethod
    def _flows(b):
        return 0.0      # the budget total already includes every accounted flow

    # ------------------------------------------------------------ good state
    def snapshot(self):
        atoms = self.dyn.atoms
        calc = atoms.calc
        a = atoms.arrays
        g = {"positions": a["positions"].copy(), "momenta": a["momenta"].copy(),
             "rot": {k: a[k].copy() for k in ("lsm_quat", "lsm_omega") if k in a},
             "nsteps": calc.nsteps, "dyn_nsteps": self.dyn.nsteps,
             "energy_released": calc.energy_released, "e_damp": calc._e_damp,
             "n": len(atoms)}
        t = calc.bonds
        if self.parallel:
            # particles and bond rows migrate between ranks: keep this rank's whole
            # share (every array, every bond column) so a restore is consistent. The
            # full copy is made only when rows changed (a rebuild, a break) since the
            # last snapshot; otherwise positions and momenta are the only new copies
            key = (getattr(calc, "nrebuilds", None), len(atoms),
                   t.n_broken if t is not None else None)
            prev = self.good if self.good is not None and \
                self.good.get("key") == key else None
            g["key"] = key
            if prev is None:
                g["arrays"] = {k: v.copy() for k, v in a.items()}
                g["bond_all"] = t.as_dict() if t is not None else None
                g["bond_rot"] = {k: getattr(t, k).copy() for k in
                                 ("frame", "load", "e_now", "e_prev")
                                 if t is not None and hasattr(t, k)}
            else:
                g["arrays"] = dict(prev["arrays"])
                for k in ("positions", "momenta", "lsm_quat", "lsm_omega"):
                    if k in a:
                        g["arrays"][k] = a[k].copy()
                g["bond_all"] = prev["bond_all"]
                g["bond_rot"] = prev["bond_rot"]
        elif t is not None:
            prev = self.good.get("bond_cols") if self.good else None
            if prev is not None and prev[0] == t.n_broken and len(prev[1]) == len(t):
                g["bond_cols"] = prev              # unchanged since: no copy
            else:
                g["bond_cols"] = (t.n_broken, t.intact.copy(), t.break_step.copy(),
                                  t.e_released.copy())
        c = calc.contacts
        if c is not None:
            nl = calc.nlist
            g["contacts"] = {k: getattr(c, k).copy() for k in
                             ("ft", "d0", "slip", "active", "keys", "sign")}
            g["e_fric"] = c.e_dissipated
            g["pairs"] = (nl.pi.copy(), nl.pj.copy(), nl.npairs,
                          None if nl.x_build is None else nl.x_build.copy())
        g["walls"] = {k: (w.origin.copy(), w.work) for k, w in calc.walls.items()}
        self.good = g

    def restore(self):
        """Put the last good state back into the Atoms and the calculator."""
        g = self.good
        atoms = self.dyn.atoms
        calc = atoms.calc
        if g is None:
            return False
        if self.parallel:
            return self._restore_parallel(g)
        if len(atoms) != g["n"]:
            return False
        a = atoms.arrays
        a["positions"][:] = g["positions"]
        a["momenta"][:] = g["momenta"]
        for k, v in g["rot"].items():
            a[k][:] = v
        if g["rot"] and hasattr(calc, "_q_ref"):
            calc._q_ref = None      # rotation increments restart from here
        t = calc.bonds
        if t is not None and "bond_cols" in g:
            _, intact, step, e_rel = g["bond_cols"]
            t.intact[:] = intact
            t.break_step[:] = step
            t.e_released[:] = e_rel
            t.r_now[:] = np.nan
            t.r_prev[:] = np.nan
        if self._restore_contacts(g):
            nl = calc.nlist
            nl.pi, nl.pj, nl.npairs, nl.x_build = g["pairs"]
            calc._nlist_bonds_stale = True
        self._finish_restore(g)
        return True

    def _restore_parallel(self, g):
        """Every rank puts back its whole share as it was (collective: the failure
        decision is); the calculator then re-prepares (migration, ghosts, pairs)."""
        from ..state import BondTable
        atoms = self.dyn.atoms
        calc = atoms.calc
        atoms.arrays.clear()
        atoms.arrays.update({k: v.copy() for k, v in g["arrays"].items()})
        if g["bond_all"] is not None:
            calc.bonds = BondTable.from_columns(g["bond_all"])
            calc.bonds.r_now[:] = np.nan        # the break accounting restarts
            calc.bonds.r_prev[:] = np.nan
            for k, v in g["bond_rot"].items():      # RotationalBond attributes
                setattr(calc.bonds, k, v.copy())
        if hasattr(calc, "_q_ref"):
            calc._q_ref = None      # rotation increments restart from here
        self._restore_contacts(g)
        calc._f_all = None          # full re-preparation at the next evaluation
        self._finish_restore(g)
        return True

    def _restore_contacts(self, g):
        calc = self.dyn.atoms.calc
        if calc.contacts is None or "contacts" not in g:
            return False
        c = calc.contacts
        for k, v in g["contacts"].items():
            setattr(c, k, v.copy())
        for k in ("ft", "d0", "slip", "active"):
            setattr(c, "new_" + k, np.zeros_like(getattr(c, k)))
        c.e_dissipated = g["e_fric"]
        c._staged_diss = 0.0
        return True

    def _finish_restore(self, g):
        """Counters and walls back; re-evaluate the good state (committed: this
        evaluation proposes nothing, and the integrator's forces are its forces)."""
        atoms = self.dyn.atoms
        calc = atoms.calc
        calc.nsteps = g["nsteps"]
        self.dyn.nsteps = g["dyn_nsteps"]
        calc.energy_released = g["energy_released"]
        calc._e_damp = g["e_damp"]
        for k, (origin, work) in g["walls"].items():
            calc.walls[k].origin[:] = origin
            calc.walls[k].work = work
        calc._staged = np.zeros(0, dtype=np.int64)
        calc._staged_energy = 0.0
        calc._snap = None
        calc.results = {}
        calc.get_forces(atoms)
        calc._pending = False
        calc._positions_committed = True

    def fail(self, what):
        dyn = self.dyn
        calc = dyn.atoms.calc
        step = calc.nsteps
        where = ""
        if self.restore():
            if self.rescue is not None:
                from ..io import write_checkpoint
                comm = getattr(calc, "comm", None)
                path = _fresh_path(os.fspath(self.rescue))
                try:
                    write_checkpoint(path, dyn.atoms, dyn, comm=comm)
                    where = (f"; the last good state (step {calc.nsteps}) is in the "
                             f"Atoms and in {path} (ase_lsm.io.read_checkpoint resumes "
                             "it)")
                except (LSMError, NotImplementedError, ValueError, TypeError) as err:
                    where = (f"; the last good state (step {calc.nsteps}) is back in "
                             f"the Atoms (it could not be written to {path}: {err})")
            else:
                where = f"; the last good state (step {calc.nsteps}) is back in the Atoms"
        else:
            where = "; no good state was recorded yet (it failed within the first check)"
        raise LSMError(f"the run went unstable at step {step}: {what}{where}. Reduce "
                       f"the time step (now {dyn.dt:.4g}; provable bound "
                       f"{getattr(dyn, 'dt_crit', float('nan')):.4g}) or check the setup")
