"""LSMVerlet: ASE velocity Verlet that commits the lattice solid state once per step.

It is an ``ase.md.md.MolecularDynamics``, so ``attach``, observers, ``Trajectory`` and
loggers work as with ASE's own ``VelocityVerlet``; its trajectory is bit-for-bit the same
as ``VelocityVerlet``'s. Two differences:

* it checks the time step against the calculator's provable stability bound at start
  (``LatticeSolid.critical_timestep``) and refuses an unstable dt unless
  ``allow_unstable_dt=True``;
* it takes a fast path: the kicks and the drift run in numba directly on
  ``atoms.arrays`` and the calculator evaluates in place, which removes ASE's per-step
  array copies. ``FixAtoms`` is handled there (fixed particles keep p = 0 and do not
  move); other ASE constraints delegate to ASE's own step;
* it applies the scene's damping effects (ASE's dynamics cannot): viscous damping
  exactly, ``p <- p exp(-nu dt)`` after each step, and local (Cundall) damping inside
  both kicks; the kinetic energy they remove is added to ``calc.energy_dissipated``.

Velocity-dependent effects see half-step momenta (as in ASE's VelocityVerlet).

Under MPI (``ase_lsm.parallel``) the same loop runs on every rank on its own particles;
the force call may migrate particles between ranks, so the step re-reads
``atoms.arrays`` after it, and the state check after an observer ran is collective
(``calc.check_state``).
"""
import numpy as np
from ase.md.verlet import VelocityVerlet

from ..errors import LSMError, HaltRequested
from .guard import StabilityGuard
from ..effects.selection import mask_of
from ..kernels.integrate import (kick_drift, kick, damped_kick, damped_kick_viscous,
                                 drift, rot_kick,
                                 rot_kick_plain, rot_kick_drift, inverse_inertia,
                                 rotate_drift, NO_QUAT)
from ..lattice.particles import DIM, INERTIA_FACTOR, QUAT, OMEGA, RADIUS
from ..kernels.particle_loop import viscous_damping, rot_viscous_damping


def declared_changes(observer):
    """What an observer says it changes, with a ``changes`` attribute:
    ``("inputs",)``, only inputs outside the Atoms (a wall's position: the loaders
    of ``ase_lsm.loading``), or ``()``, nothing (the loggers and writers of
    ``ase_lsm.io``); None (no attribute): anything. After observers that change
    only inputs the next step compares no arrays (``LatticeSolid.input_changes``);
    after ones that change nothing it compares nothing."""
    c = getattr(observer, "changes", None)
    return None if c is None else tuple(c)


def reads_energy(observer):
    """Does an observer read energies? Unless it says otherwise with a
    ``reads_energy = False`` attribute (the loaders of ``ase_lsm.loading``): then a
    step after which only such observers are due computes forces only."""
    return getattr(observer, "reads_energy", True) is not False


class LSMVerlet(VelocityVerlet):
    """Velocity Verlet for LatticeSolid scenes.

    Parameters
    ----------
    atoms : ase.Atoms with a LatticeSolid calculator
    timestep : float [time]
    allow_unstable_dt : bool
        Run even if ``timestep`` exceeds the provable stability bound.
    guard : bool
        Watch for numerical blow-up (``ase_lsm.md.guard``): non-finite forces, a
        particle moving more than half its radius in a step, energy growing without a
        source; on failure the last good state is restored and written to ``rescue``.
    check_interval : int or None
        Steps between the guard's energy checks (default 10).
    snapshot_interval : int or None
        Steps between the guard's in-memory copies of the good state, the state a
        failure falls back to (a multiple of check_interval; default 5 x
        check_interval).
    rescue : str or None
        Checkpoint file for the last good state on failure (never overwritten: a
        numeric suffix is added if it exists).
    **kwargs : passed to ase.md.verlet.VelocityVerlet (trajectory, logfile, ...)
    """

    #: whether step() integrates orientations and angular velocities
    integrates_rotation = False

    def __init__(self, atoms, timestep, allow_unstable_dt=False, guard=True,
                 check_interval=None, rescue="lsm_rescue.h5", snapshot_interval=None,
                 **kwargs):
        super().__init__(atoms, timestep=timestep, **kwargs)
        self._yields = False       # inside irun(): the caller may read anything
        calc = atoms.calc
        if calc is None or not hasattr(calc, "commit"):
            raise TypeError("LSMVerlet needs atoms.calc to be an ase_lsm.LatticeSolid")
        if calc.scene.rotational and not self.integrates_rotation:
            names = ", ".join(e.name for e in calc.scene.effects if e.rotational)
            raise LSMError(f"{names} exert torques, which {type(self).__name__} would "
                           "ignore: use ase_lsm.md.RotationalVerlet")
        if not (timestep > 0 and np.isfinite(timestep)):
            raise ValueError(f"timestep must be positive and finite, got {timestep!r}")
        self.dt_crit, culprit = calc.stability_bound(atoms)
        if timestep > self.dt_crit and not allow_unstable_dt:
            raise ValueError(
                f"timestep {timestep:.6g} exceeds the provable stability bound "
                f"dt_crit = {self.dt_crit:.6g} (Gershgorin bound, set by particle with "
                f"global id {culprit}: its stiffest springs and mass). Use "
                f"timestep <= {self.dt_crit:.6g} (0.1-0.3 x dt_crit for accurate waves), "
                "or pass allow_unstable_dt=True if you know the bound is too strict")
        self._outside_change = True
        if guard and check_interval is None:
            check_interval = 10       # (serial and MPI alike: see the docstring)
        self.guard = StabilityGuard(self, every=check_interval, rescue=rescue,
                                    snapshot_every=snapshot_interval) \
            if guard else None
        if self.guard is not None:
            self.guard.start()     # reference energy and the first good state

    def irun(self, steps=50):
        """ASE's generator: the caller's code runs at every yield, so the calculator's
        records are completed before each (see :meth:`run`)."""
        self._yields = True
        try:
            for converged in self._irun(steps):
                self.atoms.calc.sync(self.atoms)
                yield converged
                # (the caller's code ran: it may have changed anything, whatever
                # the observers said of themselves)
                self._outside_change = True
        finally:
            self._yields = False

    def run(self, steps=50):
        """As ASE's, without handing control out between steps: the calculator's
        per-step records (snapshot of the evaluated positions and momenta) are
        completed only before an observer runs and when the run ends, not copied at
        every step (issue 12: no per-step copies in the fast path)."""
        converged = steps == 0
        try:
            for converged in self._irun(steps):
                pass
        finally:
            self.atoms.calc.sync(self.atoms)
        return converged

    def _energy_due(self):
        """Will anybody read the energy of the step being taken? An observer due
        after it, the guard's energy check, the run's last step, or a caller of
        :meth:`irun` (it gets control after every step). Otherwise the force call
        skips the energy sums (LAMMPS computes energies only on ``thermo`` steps);
        an energy asked for anyway is evaluated then, without perturbing the run
        (``LatticeSolid.get_property``)."""
        if self._yields:
            return True
        nxt = self.nsteps + 1
        if nxt >= getattr(self, "max_steps", nxt):   # (set by ASE's irun)
            return True
        for fn, interval, _, _ in self.observers:
            if ((interval > 0 and nxt % interval == 0) or (
                    interval <= 0 and nxt == abs(interval))) and reads_energy(fn):
                return True
        guard = self.guard
        return guard is not None and nxt % guard.every == 0

    def _irun(self, steps):
        if self.guard is not None:
            # the user may have changed the state between runs: new reference
            self.guard.rebase()
        self._outside_change = True     # positions may have been changed since
        yield from super().irun(steps)

    def call_observers(self):
        # an observer about to run may change anything (positions, radii, masses,
        # ids, cell, tags, orientations, walls): the next step checks the whole state,
        # unless every one that runs changes only inputs outside the Atoms (loaders)
        due = [fn for fn, interval, _, _ in self.observers
               if (interval > 0 and self.nsteps % interval == 0)
               or (interval <= 0 and self.nsteps == abs(interval))]
        if due:
            said = [declared_changes(fn) for fn in due]
            if any(c is None or set(c) - {"inputs"} for c in said):
                self._outside_change = True
            elif any(said) and self._outside_change is not True:
                self._outside_change = "inputs"
            self.atoms.calc.sync(self.atoms)
        super().call_observers()

    def _may_have_moved(self):
        """Could anything have changed since our last evaluation? Only an observer
        that ran (between steps) or the user between two run() calls; otherwise the
        (collective under MPI) state check is skipped. Returns False, ``"inputs"``
        (only observers that change inputs outside the Atoms ran) or True."""
        changed = self._outside_change
        self._outside_change = False
        return changed

    def _refresh(self, atoms, calc):
        """Before a step: commit proposals still pending (the first evaluation's:
        ASE's VelocityVerlet commits them at its first force call, the same step
        numbering), then, if anything may have changed, compare the whole state as
        ASE's cache check would (positions, radii, masses, ids, cell, pbc, tags,
        orientations, wall positions; collective under MPI) and evaluate first: the
        calculator validates what changed and rebuilds what depends on it."""
        if calc.pending:
            calc.commit(count=False)
        moved = self._may_have_moved()
        if not moved:
            return
        changes = (calc.input_changes(atoms) if moved == "inputs"
                   else calc.check_state(atoms))
        if changes:
            if self.guard is not None:
                self.guard.note_change(changes)
            # (forces only: the step starts from them at once, and nobody reads this
            # state's energy in between; one asked for later is evaluated then)
            calc.evaluate_changes(atoms, changes, energy=False)
            if calc.pending:
                # proposals at the state an observer set: part of this step
                calc.commit(count=False)

    def _refresh_properties(self):
        # The fast step leaves the calculator's results valid for the new positions.
        if self._generic():
            super()._refresh_properties()

    def _generic(self):
        """True when a constraint other than FixAtoms needs ASE's own step."""
        return any(type(c).__name__ != "FixAtoms" for c in self.atoms.constraints)

    def _masks(self, calc):
        n = len(self.atoms)
        fixed = np.zeros(n, dtype=np.bool_)
        for c in self.atoms.constraints:
            fixed[c.get_indices()] = True
        damped = np.zeros(n, dtype=np.bool_)
        alpha = 0.0
        viscous = []
        tags = self.atoms.get_tags()
        for e in calc.scene.damping:
            sel = mask_of(e.tags, tags)
            if e.mode == "local":
                damped |= sel
                alpha = e.alpha
            else:
                viscous.append((e.nu, sel & ~fixed))
        return fixed, damped, alpha, viscous

    def step(self, forces=None):
        atoms = self.atoms
        calc = atoms.calc
        if forces is not None or self._generic():
            if any(e.mode == "local" for e in calc.scene.damping):
                raise NotImplementedError(
                    "LocalDamping with ASE constraints other than FixAtoms is not "
                    "supported; fix particles with FixAtoms")
            f = super().step(forces)
            calc.energy_damped += self._viscous(calc, self._masks(calc)[3])
            calc.commit(new_step=True)
            return f
        a = atoms.arrays
        x = a["positions"]
        if "momenta" not in a:
            atoms.set_momenta(np.zeros_like(x))
        self._refresh(atoms, calc)
        x = a["positions"]          # (MPI: a re-preparation re-points the arrays)
        p = a["momenta"]
        m = a["masses"] if "masses" in a else atoms.get_masses()
        dim = calc.dim
        if not atoms.constraints and not calc.scene.damping:
            # bit-for-bit ASE VelocityVerlet
            ref = calc.skin_reference(x)
            vmax, d2 = kick_drift(x, p, calc.force_buffer, m, self.dt, dim, ref)
            self._forces(calc, vmax, (ref, d2))
            # Under MPI the force call may migrate particles (len(atoms) changes and
            # every array of atoms.arrays is replaced): fetch the momenta again.
            p = a["momenta"]
            ok = kick(p, calc.force_buffer, self.dt, dim)
        else:
            fixed, damped, alpha, viscous = self._masks(calc)
            h = 0.5 * self.dt
            e1, _ = damped_kick(p, calc.force_buffer, m, h, alpha, damped, fixed, dim)
            ref = calc.skin_reference(x)
            vmax, d2 = drift(x, p, m, self.dt, fixed, dim, ref)
            n = len(atoms)
            self._forces(calc, vmax, (ref, d2))
            p = a["momenta"]             # (MPI: migration replaces the arrays)
            if len(atoms) != n or not np.shares_memory(m, a.get("masses", m)):
                m = a["masses"] if "masses" in a else atoms.get_masses()
                fixed, damped, alpha, viscous = self._masks(calc)
            if len(viscous) == 1:
                # (the second kick and the viscous factor in one pass, bit for bit)
                nu, sel = viscous[0]
                e2, ok, e_v = damped_kick_viscous(
                    p, calc.force_buffer, m, h, alpha, damped, fixed, dim, sel,
                    np.exp(-nu * self.dt))
            else:
                e2, ok = damped_kick(p, calc.force_buffer, m, h, alpha, damped, fixed,
                                     dim)
                e_v = self._viscous(calc, viscous)
            # (MPI: the removed energy is summed over ranks, one reduction per step)
            calc.energy_damped += calc.global_sum(e1 + e2 + e_v)
        if self.guard is not None:
            calc.commit(new_step=True)
            self.guard.after_step(ok, vmax)
        elif not (ok and np.isfinite(vmax)):
            # (vmax: NaN or inf if a velocity is; without the guard nothing else
            # may see a particle no force reaches)
            raise LSMError(f"non-finite forces or velocities at step "
                           f"{calc.nsteps + 1}: the run has gone unstable")
        else:
            calc.commit(new_step=True)
        return calc.force_buffer

    def _forces(self, calc, vmax, moved=None, turned=None):
        """The in-place force evaluation. The guard first checks the drift's speed
        (under MPI the verdict rides in the calculator's first reduction, so every rank
        stops at the same point); a blow-up found inside goes to the guard.
        ``moved``: (skin reference, max squared displacement from it) measured by the
        drift (:meth:`~ase_lsm.LatticeSolid.skin_reference`); ``turned``: the
        rotations it measured (:meth:`~ase_lsm.LatticeSolid.rotation_reference`)."""
        try:
            if self.guard is not None:
                self.guard.before_forces(vmax)
            calc.evaluate_step(self.atoms, energy=self._energy_due(), moved=moved,
                               turned=turned)
        except HaltRequested as halt:
            self.guard.fail(str(halt))          # (collective: every rank is here)
        except LSMError as err:
            # under MPI such an error may be one rank's only: a collective rescue
            # would hang, so it propagates (the abort hook ends the job with it)
            if self.guard is None or self.guard.parallel:
                raise
            self.guard.fail(str(err))

    def _viscous(self, calc, viscous):
        """Exact viscous damping p <- p exp(-nu dt); returns the kinetic energy removed."""
        a = self.atoms.arrays
        m = a["masses"] if "masses" in a else self.atoms.get_masses()
        e = 0.0
        for nu, sel in viscous:
            e += viscous_damping(a["momenta"], m, sel, np.exp(-nu * self.dt))
        return e

class RotationalVerlet(LSMVerlet):
    """Velocity Verlet for translations and rotations of spherical particles.

    Splitting (symmetric, hence time-reversible and symplectic; Dullweber, Leimkuhler &
    McLachlan 1997 for the rotational free flow, exact here because a sphere's inertia
    tensor is isotropic and so free rotation is at constant omega)::

        p += dt/2 F;  omega += dt/2 T / I                     (half kicks)
        x += dt p / m;  q <- exp(omega dt) q, q <- q / |q|    (exact free flows)
        F, T at (x, q)                                        (one force call)
        p += dt/2 F;  omega += dt/2 T / I                     (half kicks)
        calc.commit()

    ``exp(omega dt)`` is the unit quaternion ``(cos(|omega| dt/2),
    sin(|omega| dt/2) omega/|omega|)`` applied on the left (omega in the world frame),
    so a free particle turns by exactly |omega| dt per step (ESyS's first-order update
    turns by 2 atan(|omega| dt / 2): lsm-physics.md 2.3). No gyroscopic term: for a
    sphere L = I omega is parallel to omega. State: ``atoms.arrays["lsm_quat"]``
    (N, 4) and ``atoms.arrays["lsm_omega"]`` (N, 3), angular *velocity* in the world
    frame (for spheres L = I omega, so storing omega loses nothing);
    I = 2/5 m R^2 (3D) or 1/2 m R^2 (2D), ``lattice.moment_of_inertia``.

    ``FixAtoms`` particles hold both position and orientation (a clamp); viscous
    damping also damps omega (``omega <- omega exp(-nu dt)``) and local damping also
    the torques, each counted in ``calc.energy_dissipated``. The time-step check uses
    the rotational Gershgorin bound (``LatticeSolid.critical_timestep``). Other ASE
    constraints are not supported.
    """
    integrates_rotation = True

    def __init__(self, atoms, timestep, allow_unstable_dt=False, **kwargs):
        if QUAT not in atoms.arrays or OMEGA not in atoms.arrays:
            raise ValueError("RotationalVerlet needs rotational particles: call "
                             "ase_lsm.lattice.add_rotation(atoms) first")
        scene = getattr(getattr(atoms, "calc", None), "scene", None)
        if scene is not None and not scene.rotational:
            raise ValueError("RotationalVerlet integrates the rotations that torques "
                             "drive, but no effect of this scene makes a torque: use "
                             "a rotational law (RotationalFriction, RotationalBond, "
                             "...) or LSMVerlet")
        super().__init__(atoms, timestep, allow_unstable_dt=allow_unstable_dt,
                         **kwargs)

    def step(self, forces=None):
        atoms = self.atoms
        calc = atoms.calc
        if forces is not None or self._generic():
            raise NotImplementedError("RotationalVerlet supports FixAtoms only (other "
                                      "ASE constraints do not know about rotations)")
        a = atoms.arrays
        if "momenta" not in a:
            atoms.set_momenta(np.zeros_like(a["positions"]))
        self._refresh(atoms, calc)
        x, p, q, w = a["positions"], a["momenta"], a[QUAT], a[OMEGA]
        m = a["masses"] if "masses" in a else atoms.get_masses()
        dim = calc.dim
        h = 0.5 * self.dt
        ref = calc.skin_reference(x)
        n = len(atoms)
        if not atoms.constraints and not calc.scene.damping:
            # nothing clamped or damped: the plain kicks, the translational kick and
            # drift in one pass, the rotational kick and turn in another (the same
            # arithmetic as the general path below)
            c_i = INERTIA_FACTOR[int(atoms.info.get(DIM, 3))]
            vmax, d2 = kick_drift(x, p, calc.force_buffer, m, self.dt, dim, ref)
            hint = calc.rotation_reference(q)
            q_ref, dq = hint if hint is not None else (NO_QUAT, NO_QUAT)
            rot_kick_drift(w, calc.torque_buffer, m, a[RADIUS], c_i, h, q, self.dt, dim,
                           q_ref, dq)
            self._forces(calc, vmax, (ref, d2),
                         None if hint is None else (q_ref, q, dq))
            if len(atoms) != n or not np.shares_memory(p, a["momenta"]):
                p, w = a["momenta"], a[OMEGA]           # (MPI: see below)
                m = a["masses"] if "masses" in a else atoms.get_masses()
            ok = kick(p, calc.force_buffer, self.dt, dim)
            ok_t = rot_kick_plain(w, calc.torque_buffer, m, a[RADIUS], c_i, h, dim)
            return self._finish(calc, ok, ok_t, vmax, 0.0)
        inv_i = self._inverse_inertia(atoms, m)
        fixed, damped, alpha, viscous = self._masks(calc)
        e1, _ = damped_kick(p, calc.force_buffer, m, h, alpha, damped, fixed, dim)
        r1, _ = rot_kick(w, calc.torque_buffer, inv_i, h, alpha, damped, fixed, dim)
        vmax, d2 = drift(x, p, m, self.dt, fixed, dim, ref)
        rotate_drift(q, w, self.dt, fixed)
        self._forces(calc, vmax, (ref, d2))
        # Under MPI the force call may migrate particles (len(atoms) changes and every
        # array of atoms.arrays is replaced): fetch the state again
        if len(atoms) != n or not np.shares_memory(p, a["momenta"]):
            p, w = a["momenta"], a[OMEGA]
            m = a["masses"] if "masses" in a else atoms.get_masses()
            inv_i = self._inverse_inertia(atoms, m)
            fixed, damped, alpha, viscous = self._masks(calc)
        e2, ok = damped_kick(p, calc.force_buffer, m, h, alpha, damped, fixed, dim)
        r2, ok_t = rot_kick(w, calc.torque_buffer, inv_i, h, alpha, damped, fixed, dim)
        e_d = e1 + e2 + r1 + r2 + self._viscous(calc, viscous)
        for nu, sel in viscous:
            e_d += rot_viscous_damping(w, inv_i, sel, np.exp(-nu * self.dt))
        return self._finish(calc, ok, ok_t, vmax, e_d)

    def _finish(self, calc, ok, ok_t, vmax, e_d):
        """End of a step: the damped energy (if damping), commit, the guard."""
        if calc.scene.damping:
            # (MPI: the removed energy is summed over ranks, one reduction per step)
            calc.energy_damped += calc.global_sum(e_d)
        if self.guard is not None:
            calc.commit(new_step=True)
            self.guard.after_step(ok and ok_t, vmax)
            return calc.force_buffer
        if not (ok and ok_t and np.isfinite(vmax)):
            raise LSMError(f"non-finite forces, torques or velocities at step "
                           f"{calc.nsteps + 1}: the run has gone unstable")
        calc.commit(new_step=True)
        return calc.force_buffer

    @staticmethod
    def _inverse_inertia(atoms, m):
        """1 / I per particle (``lattice.moment_of_inertia``), in one pass."""
        c = INERTIA_FACTOR[int(atoms.info.get(DIM, 3))]
        return inverse_inertia(m, atoms.arrays[RADIUS], c, np.empty(len(m)))
