"""Stability guard: detect numerical blow-up early, stop cleanly, keep the last good state.

:class:`ase_lsm.md.LSMVerlet` runs one by default. It checks

* every step, after the drift and before the force call: no particle moving more
  than ``max_step_fraction`` x its radius in one step (``|v| dt``; beyond ~R
  particles tunnel through each other, lsm-physics.md 5.9; moving more than the skin
  is fine, the neighbour list is checked before every evaluation) and no NaN
  velocity (under MPI the verdict rides in the calculator's first reduction);
* every step, after it: all forces finite (NaN/inf; under MPI the verdict rides in
  the next force call's flags reduction, like the speed check's: no reduction of
  the guard's own);
* every ``every`` steps: the energy budget total (kinetic + potential + released +
  dissipated - wall work, a constant of the dynamics) has not grown by more than
  ``energy_growth`` x the largest energy scale seen so far (an unstable mode grows
  exponentially, so this trips within a few checks; a source-free run cannot grow).

Every ``snapshot_every`` steps whose energy check passed, it keeps an in-memory copy
of the state (the arrays the dynamics change, under MPI the rank's whole share, and the
calculator's ``state_dict()``). On a failure it
puts that last good state back into the Atoms and the calculator, writes it as a
checkpoint (``ase_lsm.io.write_checkpoint``; resumable with ``read_checkpoint``) to a
file that does not exist yet (never overwriting one), and raises ``LSMError`` saying
what happened, where, and where the state is.
"""
import os

import numpy as np

from ..errors import LSMError, HaltRequested
from ..io.checkpoint import write_checkpoint
from ..lattice.particles import ID, RADIUS


def _interval(name, value):
    import numbers
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) \
            or value < 1:
        raise ValueError(f"{name} must be a whole number of steps >= 1, got "
                         f"{value!r}")
    return int(value)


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
        Steps between energy checks (``LSMVerlet(check_interval=...)``).
    snapshot_every : int or None
        Steps between in-memory snapshots of the good state (a multiple of
        ``every``; default 5 x every): the state a failure falls back to.
    rescue : str or None
        Checkpoint path for the last good state on failure (a numeric suffix is added
        if it exists); None keeps it in memory only (restored into the Atoms).
    energy_growth : float [1]
        Allowed growth of the energy total relative to the largest energy scale seen.
    max_step_fraction : float [1]
        Largest allowed |v| dt / R in one step.
    """

    def __init__(self, dyn, every=10, rescue="lsm_rescue.h5", energy_growth=1.0,
                 max_step_fraction=0.5, snapshot_every=None):
        self.dyn = dyn
        self.every = _interval("check_interval", every)
        self.snapshot_every = _interval(
            "snapshot_interval", 5 * self.every if snapshot_every is None
            else snapshot_every)
        if self.snapshot_every % self.every:
            raise ValueError(f"snapshot_interval ({self.snapshot_every}) must be a "
                             f"multiple of check_interval ({self.every}): a snapshot "
                             "is taken after an energy check passed")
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
        self.floor = 1e-300
        self.scale0 = 0.0
        self.scale = 0.0
        self.driven = False
        self._moved = False
        self._bad = None
        self.checks = 0

    # ------------------------------------------------------------------ checks
    def before_forces(self, vmax):
        """After the drift, before the force call: ``vmax`` = max |v| of this rank.

        A particle moving more than ``max_step_fraction`` x its radius per step (or a
        non-finite velocity) stops the run before its forces are evaluated, so the
        failure cannot first show as an error inside the force call (e.g. a bond
        beyond the MPI ghost halo). Serially it raises at once; under MPI the verdict
        is handed to the calculator, whose first reduction tells every rank, so all
        stop at the same point and the rescue is collective."""
        bad = self._speed_problem(vmax)
        if self.parallel:
            # (with a non-finite force of the last step, kept by after_step: both ride
            # in the same reduction)
            self.dyn.atoms.calc.halt_reason = self._bad or bad
            self._bad = None
        elif bad:
            raise HaltRequested(bad)

    def _speed_problem(self, vmax):
        dyn = self.dyn
        if not np.isfinite(vmax):
            return ("velocities are not finite (NaN or inf momenta): check the input "
                    "momenta, masses and forces")
        if vmax * dyn.dt <= self.max_step_fraction * self.r_min:
            return None
        atoms = dyn.atoms
        a = atoms.arrays
        m = a["masses"] if "masses" in a else atoms.get_masses()
        v = np.sqrt((a["momenta"] ** 2).sum(axis=1)) / m
        frac = v * dyn.dt / a[RADIUS]
        k = int(np.argmax(frac))
        if frac[k] <= self.max_step_fraction:
            return None
        return (f"particle {a[ID][k]} (global id) moves {frac[k]:.3g} x its radius in "
                f"one step (|v| = {v[k]:.3g}): particles would pass through each other")

    def after_step(self, forces_ok, vmax):
        """Called by the integrator after each committed step; vmax = max |v|."""
        dyn = self.dyn
        calc = dyn.atoms.calc
        bad = None if forces_ok else "non-finite forces (NaN or inf)"
        if self.parallel:
            # no reduction of its own: a non-finite force stops every rank at the next
            # force call, through the calculator's flags reduction (as the speed check
            # does; the rescue restores the last good state either way), and an
            # observer's change is already global (note_change); a non-finite energy
            # is seen by every rank through the calculator's own sum
            self._bad = self._bad or bad
            if self._moved:
                self.driven = True
                self._moved = False
        else:
            if bad:
                self.fail(bad)
            if self._moved:
                self.driven = True
                self._moved = False
        if calc.nsteps % self.every == 0:
            self._check_energy(evaluated=True)

    def start(self):
        """The reference energy and the first good state (at the run's start).

        The energy test's scale never falls below 1e-12 of the kinetic energy all
        particles would have moving one smallest radius per step (the speed the
        guard itself allows): below that, a growth is round-off (e.g. a scene at
        rest), never an instability."""
        calc = self.dyn.atoms.calc
        calc.get_forces(self.dyn.atoms)
        m_total = calc.global_sum(float(np.sum(self.dyn.atoms.get_masses())))
        r_min = getattr(calc, "r_min", self.r_min)
        self.floor = 1e-12 * m_total * (r_min / self.dyn.dt) ** 2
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

    def note_change(self, changes):
        """Before a step: an observer (or the user between runs) changed the state
        (``calc.check_state`` names what). Anything but momenta is an energy source
        the budget cannot see (a prescribed source, grown radii): the next energy
        check then re-bases instead of testing. (Under MPI the calculator's
        collective check tells whether that happened on any rank, so every rank
        decides alike.)"""
        if self.dyn.atoms.calc.changed_beyond_momenta(changes):
            self._moved = True

    def _check_energy(self, evaluated=False):
        """``evaluated``: called right after a step (its evaluation is the state)."""
        atoms = self.dyn.atoms
        b = atoms.calc.energy_budget(atoms, evaluated=evaluated)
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
                         + abs(b["dissipated"]), self.floor)
        growth = total - self._flows(b) - self.e_ref
        if growth > self.energy_growth * self.scale:
            self.fail(f"the energy total grew by {growth:.3g} (scale {self.scale:.3g}) "
                      "with no source: an unstable mode (time step above the stability "
                      "limit of the current contacts?)")
        self.checks += 1
        if self.good is None or self.dyn.atoms.calc.nsteps % self.snapshot_every == 0:
            self.snapshot()

    @staticmethod
    def _flows(b):
        return 0.0      # the budget total already includes every accounted flow

    # ------------------------------------------------------------ good state
    #: the arrays the dynamics change (serially only these are kept: radii, masses,
    #: ids, ... are the user's and stay as they are at a restore)
    DYNAMIC = ("positions", "momenta", "lsm_quat", "lsm_omega")

    def snapshot(self):
        """Keep the current state in memory: the arrays the dynamics change (under
        MPI every array of this rank's share: particles and their rows migrate) and
        the calculator's :meth:`~ase_lsm.LatticeSolid.state_dict`."""
        atoms = self.dyn.atoms
        calc = atoms.calc
        a = atoms.arrays
        keep = a if self.parallel else {k: a[k] for k in self.DYNAMIC if k in a}
        self.good = None        # (never two snapshots in memory at once)
        state = calc.state_dict()
        # the ids in the Atoms' order; the state's copy when they are in that order
        # already (its particle rows run in global-id order): one copy, not two
        own = state["particle"]["id"]
        ids = own if (own.shape == a[ID].shape and own.dtype == a[ID].dtype
                      and np.array_equal(own, a[ID])) else a[ID].copy()
        self.good = {"arrays": {k: v.copy() for k, v in keep.items()},
                     "ids": ids, "calc": state,
                     "dyn_nsteps": self.dyn.nsteps, "n": len(atoms)}

    def restore(self):
        """Put the last good state back into the Atoms and the calculator (collective
        under MPI: the failure decision is)."""
        g = self.good
        atoms = self.dyn.atoms
        if g is None or (not self.parallel and (
                len(atoms) != g["n"]
                or not np.array_equal(atoms.arrays[ID], g["ids"]))):
            return False          # the particles changed since: nothing to put back
        a = atoms.arrays
        if self.parallel:
            a.clear()
            a.update({k: v.copy() for k, v in g["arrays"].items()})
        else:
            for k, v in g["arrays"].items():
                if k in a and a[k].shape == v.shape:
                    a[k][...] = v      # in place: the integrator's views stay valid
                else:
                    a[k] = v.copy()
        atoms.calc.load_state_dict(g["calc"], atoms)
        self.dyn.nsteps = g["dyn_nsteps"]
        return True

    def fail(self, what):
        dyn = self.dyn
        calc = dyn.atoms.calc
        step = calc.nsteps
        where = ""
        if self.restore():
            if self.rescue is not None:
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
        if "not finite (NaN or inf momenta" in what:
            advice = "Check the input (momenta, masses and positions set by the user)"
        else:
            advice = (f"Reduce the time step (now {dyn.dt:.4g}; provable bound "
                      f"{getattr(dyn, 'dt_crit', float('nan')):.4g}) or check the setup")
        raise LSMError(f"the run went unstable at step {step}: {what}{where}. {advice}")
