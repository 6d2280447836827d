"""Everything io/ needs from a LatticeSolid calculator, in one place.

The calculator has no public "state dict" or "side-effect free energies" API yet, so the
few private attributes that I/O must touch are confined to this module (see
docs/io.md, "Calculator hooks wanted"):

* an ``energies`` request after ``commit()`` re-evaluates and re-arms the calculator's
  auto-commit (``_pending``), which would count an extra step at the next force call
  and shift every later ``break_step``; :func:`peek_energies` undoes that when the
  re-evaluation staged nothing;
* a bit-for-bit restart needs the Verlet pair list in the order it had (the order of
  summation of contact forces); :func:`install_pairs` puts it back.
"""
import numpy as np

from ..lattice.particles import ID


def ensure_evaluated(atoms):
    """Make the calculator build its state (bond table) if it has not evaluated yet."""
    calc = atoms.calc
    if calc is None or not hasattr(calc, "commit"):
        raise TypeError("atoms.calc must be an ase_lsm.LatticeSolid")
    if calc.scene.bond is not None and calc.bonds is None:
        atoms.get_forces()
    return calc


def peek_energies(atoms):
    """Per-particle potential energies without disturbing the step bookkeeping.

    Returns
    -------
    (N,) float64 [energy]; each bond/contact energy split half to each particle.
    """
    calc = atoms.calc
    if "energies" in calc.results and not calc.check_state(atoms):
        return calc.results["energies"].copy()
    was_pending = getattr(calc, "_pending", True)
    e = calc.get_potential_energies(atoms)
    if not was_pending and len(getattr(calc, "_staged", ())) == 0:
        calc._pending = False        # nothing new was proposed: stay committed
    return np.array(e, dtype=float)


def positions_with_ghosts(atoms):
    """Positions that bond rows index: local rows, then the ghost rows of a parallel
    calculator (``ParallelLatticeSolid`` keeps them in its position buffer)."""
    x_all = getattr(atoms.calc, "_x_all", None)
    if x_all is not None and len(x_all) >= len(atoms):
        return x_all
    return atoms.arrays["positions"]


def peek_forces(atoms):
    """Forces at the current positions, from the cache when it is valid."""
    calc = atoms.calc
    if "forces" in calc.results and not calc.check_state(atoms):
        return calc.results["forces"].copy()
    was_pending = getattr(calc, "_pending", True)
    f = calc.get_forces(atoms)
    if not was_pending and len(getattr(calc, "_staged", ())) == 0:
        calc._pending = False
    return np.array(f, dtype=float)


def pair_list_by_id(calc, ids):
    """The Verlet pair list as global-id pairs in list order, or None if none."""
    nl = calc.nlist
    if nl is None or nl.x_build is None:
        return None
    n = nl.npairs
    return {"pair_i": ids[nl.pi[:n]], "pair_j": ids[nl.pj[:n]],
            "x_build": nl.x_build[np.argsort(ids, kind="stable")],
            "nbuilds": nl.nbuilds}


def is_pending(calc):
    """True if the calculator holds uncommitted proposals (plain ASE dynamics)."""
    return bool(getattr(calc, "_pending", False))


def set_pending(calc, pending):
    calc._pending = bool(pending)


def install_pairs(atoms, saved):
    """Put a saved pair list (global ids, list order) back into the calculator.

    The calculator must have evaluated once (so its list exists). Afterwards the forces
    are re-evaluated with the saved list so that ``calc._f`` holds exactly what the
    uninterrupted run held.
    """
    calc = atoms.calc
    nl = calc.nlist
    ids = np.asarray(atoms.arrays[ID], dtype=np.int64)
    order = np.argsort(ids)
    pi = order[np.searchsorted(ids, saved["pair_i"], sorter=order)]
    pj = order[np.searchsorted(ids, saved["pair_j"], sorter=order)]
    m = len(pi)
    if len(nl.pi) < m:
        nl._grow(int(1.25 * m) + 16)
    nl.pi[:m] = pi
    nl.pj[:m] = pj
    nl.npairs = m
    # x_build is stored in id order; back to the local order
    nl.x_build = np.empty_like(saved["x_build"])
    nl.x_build[order] = saved["x_build"]
    nl.nbuilds = int(saved["nbuilds"])
    calc._nlist_bonds_stale = True
    calc._pending = False     # re-evaluating the same positions is not a new step
    calc.calculate(atoms, ["forces"], ["positions"])
