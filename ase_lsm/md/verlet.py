"""LSMVerlet: ASE velocity Verlet that commits the lattice solid state once per step.

It is an ``ase.md.md.MolecularDynamics``, so ``attach``, observers, ``Trajectory`` and
loggers work as with ASE's own ``VelocityVerlet``; its trajectory is bit-for-bit the same
as ``VelocityVerlet``'s. Two differences:

* it checks the time step against the calculator's provable stability bound at start
  (``LatticeSolid.critical_timestep``) and refuses an unstable dt unless
  ``allow_unstable_dt=True``;
* when the atoms have no ASE constraints it takes a fast path: the kicks and the drift
  run in numba directly on ``atoms.arrays`` and the calculator evaluates in place, which
  removes ASE's per-step array copies; with constraints it delegates to ASE's step.

Velocity-dependent effects see half-step momenta (as in ASE's VelocityVerlet).

Under MPI (``ase_lsm.parallel``) the same loop runs on every rank on its own particles;
the force call may migrate particles between ranks, so the step re-reads
``atoms.arrays`` after it, and the "did an observer move particles" test is collective
(``calc.needs_forces``).
"""
import numpy as np
from ase.md.verlet import VelocityVerlet

from ..calculator import LSMError
from ..kernels.integrate import kick_drift, kick


class LSMVerlet(VelocityVerlet):
    """Velocity Verlet for LatticeSolid scenes.

    Parameters
    ----------
    atoms : ase.Atoms with a LatticeSolid calculator
    timestep : float [time]
    allow_unstable_dt : bool
        Run even if ``timestep`` exceeds the provable stability bound.
    **kwargs : passed to ase.md.verlet.VelocityVerlet (trajectory, logfile, ...)
    """

    def __init__(self, atoms, timestep, allow_unstable_dt=False, **kwargs):
        super().__init__(atoms, timestep=timestep, **kwargs)
        calc = atoms.calc
        if calc is None or not hasattr(calc, "commit"):
            raise TypeError("LSMVerlet needs atoms.calc to be an ase_lsm.LatticeSolid")
        if not (timestep > 0 and np.isfinite(timestep)):
            raise ValueError(f"timestep must be positive and finite, got {timestep!r}")
        self.dt_crit, culprit = calc.critical_timestep(atoms)
        if timestep > self.dt_crit and not allow_unstable_dt:
            raise ValueError(
                f"timestep {timestep:.6g} exceeds the provable stability bound "
                f"dt_crit = {self.dt_crit:.6g} (Gershgorin bound, set by particle with "
                f"global id {culprit}: its stiffest springs and mass). Use "
                f"timestep <= {self.dt_crit:.6g} (0.1-0.3 x dt_crit for accurate waves), "
                "or pass allow_unstable_dt=True if you know the bound is too strict")

    def _refresh_properties(self):
        # The fast step leaves the calculator's results valid for the new positions.
        if self.atoms.constraints:
            super()._refresh_properties()

    def step(self, forces=None):
        atoms = self.atoms
        calc = atoms.calc
        if atoms.constraints or forces is not None:
            f = super().step(forces)
            calc.commit()
            return f
        a = atoms.arrays
        x = a["positions"]
        if "momenta" not in a:
            atoms.set_momenta(np.zeros_like(x))
        if calc.needs_forces(atoms):    # an observer moved particles
            atoms.get_forces(md=True)
        p = a["momenta"]
        f = calc._f
        m = a["masses"] if "masses" in a else atoms.get_masses()
        dim = calc.dim
        kick_drift(x, p, f, m, self.dt, dim)
        calc.calculate(atoms, ["forces"], [])
        # Under MPI the force call may migrate particles (len(atoms) changes and every
        # array of atoms.arrays is replaced): fetch the momenta again.
        p = a["momenta"]
        if not kick(p, calc._f, self.dt, dim):
            raise LSMError(f"non-finite forces at step {calc.nsteps}: the run has gone "
                           "unstable")
        calc.commit()
        return calc._f
