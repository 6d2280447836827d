"""Everything io/ needs from a LatticeSolid calculator, in one place.

The calculator has no public "state dict" or "side-effect free energies" API yet, so the
few private attributes that I/O must touch are confined to this module (see
docs/io.md, "Calculator hooks wanted"):

* an evaluation requested by an observer (per-particle energies) re-arms the
  auto-commit (``_pending``: an extra step would be counted and every later
  ``break_step`` shifted), and after an observer moved a wall it replaces the forces
  ``LSMVerlet`` reuses for its next kick; :func:`no_trace` puts everything back;
* a bit-for-bit restart needs the Verlet pair list in the order it had (the order of
  summation of contact forces); :func:`install_pairs` puts it back.
"""
from contextlib import contextmanager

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


_SCALARS = ("_pending", "_staged", "_staged_energy", "_staged_count", "_staged_each",
            "nevaluations", "_warned_overlap", "_n_broken_global")


def _copy(v):
    if isinstance(v, np.ndarray):
        return v.copy()
    if isinstance(v, dict):
        return {k: _copy(x) for k, x in v.items()}
    return v


@contextmanager
def no_trace(calc):
    """Evaluate inside without leaving a trace in the run.

    An evaluation stages proposals (re-arming the auto-commit), overwrites the forces
    the integrator will use (``LSMVerlet`` reuses them when positions did not change,
    even if an observer moved a wall), updates wall forces, books wall work and stages
    contact history. All of that is put back afterwards, so an observer that asks for
    energies does not change the trajectory. (If the evaluation had to rebuild the
    pair list, the contact rows are left as rebuilt: they are remapped by id anyway.)
    """
    saved = {k: _copy(getattr(calc, k)) for k in _SCALARS if hasattr(calc, k)}
    f = None if calc._f is None else calc._f.copy()
    results = dict(calc.results)
    p_eval = _copy(getattr(calc, "_p_eval", None))
    snap = _copy(calc._snap)
    walls = {k: (w.force.copy(), w.energy, w.work)
             for k, w in getattr(calc, "walls", {}).items()}
    c = getattr(calc, "contacts", None)
    hist = None if c is None else (c.new_ft.copy(), c.new_d0.copy(),
                                   c.new_slip.copy(), c.new_active.copy(),
                                   c._staged_diss)
    r_now = None if calc.bonds is None else calc.bonds.r_now.copy()
    nbuilds = None if calc.nlist is None else calc.nlist.nbuilds
    try:
        yield
    finally:
        for k, v in saved.items():
            setattr(calc, k, v)
        if f is not None and calc._f is not None and calc._f.shape == f.shape:
            calc._f[:] = f
        calc.results = results
        calc._p_eval = p_eval
        calc._snap = snap
        for k, (wf, we, ww) in walls.items():
            w = calc.walls[k]
            w.force, w.energy, w.work = wf, we, ww
        rebuilt = calc.nlist is not None and calc.nlist.nbuilds != nbuilds
        if hist is not None and not rebuilt and len(c.new_ft) == len(hist[0]):
            c.new_ft[:], c.new_d0[:], c.new_slip[:], c.new_active[:] = hist[:4]
            c._staged_diss = hist[4]
        if r_now is not None and len(calc.bonds.r_now) == len(r_now):
            calc.bonds.r_now[:] = r_now


def peek_energies(atoms):
    """Per-particle potential energies at the current state, leaving no trace.

    Returns
    -------
    (N,) float64 [energy]; each bond/contact energy split half to each particle.
    """
    calc = atoms.calc
    if "energies" in calc.results and not calc.check_state(atoms):
        return calc.results["energies"].copy()
    with no_trace(calc):
        e = np.array(calc.get_potential_energies(atoms), dtype=float)
    return e


def peek_forces(atoms):
    """The forces the integrator holds (last evaluation); evaluates only if none."""
    calc = atoms.calc
    f = calc.results.get("forces")
    if f is None:
        with no_trace(calc):
            f = calc.get_forces(atoms)
    return np.array(f, dtype=float)


def positions_with_ghosts(atoms):
    """Positions that bond rows index: local rows, then the ghost rows of a parallel
    calculator (``ParallelLatticeSolid`` keeps them in its position buffer)."""
    x_all = getattr(atoms.calc, "_x_all", None)
    if x_all is not None and len(x_all) >= len(atoms):
        return x_all
    return atoms.arrays["positions"]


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
    # no proposals pending <=> the current positions' proposals were committed
    calc._positions_committed = not bool(pending)


def install_pairs(atoms, saved, contacts=None):
    """Put a saved pair list (global ids, list order) back into the calculator.

    The calculator must have evaluated once (so its list exists). ``contacts``
    (canonical rows from :func:`contact_rows`) is re-attached to the saved rows.
    Afterwards the forces are re-evaluated with the saved list so that ``calc._f``
    holds exactly what the uninterrupted run held.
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
    if contacts is not None and getattr(calc, "contacts", None) is not None:
        install_contacts(calc, contacts, (saved["pair_i"], saved["pair_j"]))
    reevaluate(atoms)


def reevaluate(atoms):
    """Evaluate again at the same positions (restored history), without a commit."""
    calc = atoms.calc
    committed = getattr(calc, "_positions_committed", False)
    calc._pending = False     # re-evaluating the same positions is not a new step
    calc.calculate(atoms, ["forces"], ["positions"])
    calc._positions_committed = committed
    calc._pending = False


# ------------------------------------------------------ history beyond the bonds
def _merge_keyed(parts, keys):
    """Concatenate row dicts and keep one row per key tuple (sorted by key)."""
    parts = [p for p in parts if p is not None]
    if not parts:
        return None
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    order = np.lexsort(tuple(cat[k] for k in reversed(keys)))
    cat = {k: v[order] for k, v in cat.items()}
    n = len(cat[keys[0]])
    if n > 1:
        new = np.zeros(n, dtype=bool)
        new[0] = True
        for k in keys:
            new[1:] |= cat[k][1:] != cat[k][:-1]
        cat = {k: v[new] for k, v in cat.items()}
    return cat


def _gather(rows, comm, keys):
    if comm is None or getattr(comm, "size", 1) == 1:
        return _merge_keyed([rows], keys) if rows is not None else None
    parts = comm.gather(rows, root=0)
    return _merge_keyed(parts, keys) if comm.rank == 0 else None


def contact_rows(calc, comm=None):
    """Committed friction history of touching pairs, canonical (lower id -> higher id).

    Returns (rank 0) a dict ``lo, hi`` (int64), ``ft, d0`` ((C, 3) float64, turned to
    the lo -> hi orientation), ``slip`` (bool), or None without a contact table.
    """
    c = getattr(calc, "contacts", None)
    rows = None
    if c is not None:
        act = np.flatnonzero(c.active)
        sg = c.sign[act][:, None]
        rows = {"lo": c.keys[act, 0].copy(), "hi": c.keys[act, 1].copy(),
                "ft": c.ft[act] * sg, "d0": c.d0[act] * sg,
                "slip": c.slip[act].copy()}
    return _gather(rows, comm, ("lo", "hi"))


def install_contacts(calc, rows, pair_ids):
    """Put canonical contact history back, attached to the current pair list rows.

    ``pair_ids`` = (ids of pi, ids of pj) of the current list in its order.
    """
    c = calc.contacts
    n = len(rows["lo"])
    c._alloc(n)
    c.keys = np.stack([rows["lo"], rows["hi"]], axis=1).astype(np.int64)
    c.sign = np.ones(n)
    c.ft[:] = rows["ft"]
    c.d0[:] = rows["d0"]
    c.slip[:] = rows["slip"]
    c.active[:] = True
    c.remap(pair_ids[0], pair_ids[1])


def current_pair_ids(atoms):
    calc = atoms.calc
    nl = calc.nlist
    ids = getattr(calc, "_ids_all", None)
    if ids is None or len(ids) < len(atoms):
        ids = np.asarray(atoms.arrays[ID], dtype=np.int64)
    return ids[nl.pi[:nl.npairs]], ids[nl.pj[:nl.npairs]]


def wall_state(calc, comm=None):
    """Wall positions and bookkeeping, and the particles each BondedWall holds.

    Returns (rank 0) ``{"walls": {label: {origin, velocity, work}}, "hold": {label:
    {"id", "x0"}}, "e_damp": float, "e_dissipated": float}``. Wall states and the
    dissipated energies are global (the same on every rank); held particles are
    gathered by id.
    """
    snap = calc._snap["walls"] if calc._snap is not None else {}
    walls = {k: {"origin": w.origin.copy(),
                 "velocity": np.asarray(w.velocity, float).copy(),
                 "work": float(w.work), "force": np.asarray(w.force, float).copy(),
                 "energy": float(w.energy),
                 # where the wall was at the last evaluation (an observer may have
                 # moved it since; the next evaluation books the work of that move)
                 "evaluated_at": np.asarray(snap.get(k, w.origin), float).copy()}
             for k, w in getattr(calc, "walls", {}).items()}
    hold = {}
    for label, (hid, x0) in getattr(calc, "_wall_hold", {}).items():
        hold[label] = _gather({"id": np.asarray(hid, np.int64), "x0": np.asarray(x0)},
                              comm, ("id",))
    c = getattr(calc, "contacts", None)
    return {"walls": walls, "hold": hold,
            "e_damp": float(getattr(calc, "_e_damp", 0.0)),
            "e_dissipated": float(c.e_dissipated) if c is not None else 0.0}


def restore_walls_before(calc, state, local_ids=None):
    """Set wall positions and held particles before the first evaluation."""
    for k, s in state["walls"].items():
        w = calc.walls[k]
        w.origin[:] = s["origin"]
        w.velocity = np.array(s["velocity"], dtype=float)
    for label, h in state["hold"].items():
        hid, x0 = h["id"], h["x0"]
        if local_ids is not None:
            keep = np.isin(hid, local_ids)
            hid, x0 = hid[keep], x0[keep]
        calc._wall_hold[label] = (hid.copy(), x0.copy())


def restore_after(calc, state, forces=None):
    """After the evaluations of a restore: put back what the run held at the
    checkpoint, which an evaluation at the current state would not reproduce (a wall
    moved by an observer after the last evaluation): the forces the integrator will
    use, wall forces and energies, the wall positions of the last evaluation, and the
    accumulated energies."""
    if forces is not None:
        calc._f[:] = forces
    for k, s in state["walls"].items():
        w = calc.walls[k]
        w.work = float(s["work"])
        if "force" in s:
            w.force = np.array(s["force"], dtype=float)
            w.energy = float(s["energy"])
            calc._snap["walls"][k] = np.array(s["evaluated_at"], dtype=float)
    if hasattr(calc, "_e_damp"):
        calc._e_damp = float(state["e_damp"])
    if getattr(calc, "contacts", None) is not None:
        calc.contacts.e_dissipated = float(state["e_dissipated"])
