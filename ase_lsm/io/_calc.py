"""The calculator calls the writers share (public calculator API only)."""
import numpy as np


def ensure_evaluated(atoms):
    """Make the calculator build its state (bond table) if it has not evaluated yet."""
    calc = atoms.calc
    if calc is None or not hasattr(calc, "state_dict"):
        raise TypeError("atoms.calc must be an ase_lsm.LatticeSolid")
    if calc.scene.bond is not None and "bond_table" not in calc.built:
        atoms.get_forces()
    return calc


def peek_energies(atoms):
    """Per-particle potential energies at the current state, leaving no trace.

    Returns
    -------
    (N,) float64 [energy]; each bond/contact energy split half to each particle.
    """
    return np.array(atoms.calc.peek(atoms, ["energies"])["energies"], dtype=float)


def peek_forces(atoms):
    """The forces the integrator holds (last evaluation); evaluates only if none."""
    calc = atoms.calc
    f = calc.force_buffer
    if f is None:
        f = calc.peek(atoms, ["forces"])["forces"]
    return np.array(f, dtype=float)

