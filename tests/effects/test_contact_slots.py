"""Contact history in slots (state/contacts.py): the history columns hold the pairs
that touch, not every row of the pair list, and the room they need is found while
the contact loop runs (kernels/law_loop.py returns -2 and the table grows).

The expected values are the default room's own results: growing the columns in the
middle of an evaluation, as often as possible (no spare room at all), must give the
same trajectories, forces and dissipation bit for bit."""
import numpy as np
import pytest

import ase_lsm as lsm
import ase_lsm.bench.lammps as scenes
from ase_lsm.state import contacts


def _run(scene, size, steps):
    atoms, dt, kind = scenes.build(scene, size)
    cls = lsm.md.RotationalVerlet if kind == "rot" else lsm.md.LSMVerlet
    cls(atoms, timestep=dt).run(steps)
    return atoms


def _no_room(monkeypatch):
    """No spare room in the history columns; returns the list of the grow() calls
    (the slots asked for)."""
    monkeypatch.setattr(contacts, "_ROOM", 1.0)
    monkeypatch.setattr(contacts, "_ROOM_MIN", 0)
    calls, real = [], contacts.ContactTable.grow

    def grow(table, need):
        calls.append(need)
        real(table, need)
    monkeypatch.setattr(contacts.ContactTable, "grow", grow)
    return calls


def _outcome(atoms):
    c = atoms.calc
    out = {"positions": atoms.positions.copy(), "momenta": atoms.get_momenta(),
           "forces": c.force_buffer.copy(), "ft": c.contacts.ft,
           "active": c.contacts.active,
           "dissipated": c.energy_budget(atoms)["dissipated"]}
    if c.torque_buffer is not None:
        out["torques"] = c.torque_buffer.copy()
    return out


@pytest.mark.parametrize("scene,size,steps", [
    ("granular", 7, 120),           # contacts made and lost, lists rebuilt
    ("rotating", 6, 120),           # the rotating law's loop
    ("hertz", 6, 80),               # the Hertz-Mindlin law's loop
    ("bpm_break", 10, 120),         # bonds break: their pairs become contacts
])
def test_growing_the_columns_in_an_evaluation_changes_nothing(scene, size, steps,
                                                              monkeypatch):
    # Given a run with the default room for new contacts
    want = _outcome(_run(scene, size, steps))
    # When the same run has no room to spare (every new contact grows the columns,
    # in the middle of the contact loop)
    grown = _no_room(monkeypatch)
    atoms = _run(scene, size, steps)
    got = _outcome(atoms)
    # Then every outcome is the same bit for bit, and the columns were grown
    assert set(got) == set(want)
    for k in want:
        assert np.array_equal(got[k], want[k]), k
    assert atoms.calc.contacts.n_active > 50 and len(grown) >= 3


def test_proposals_superseded_without_a_commit_leave_no_trace(monkeypatch):
    # Given committed contact history, and two evaluations without a commit between
    # them (no momenta: nothing is a step), the second with more contacts than the
    # columns have room for
    grown = _no_room(monkeypatch)
    atoms = _run("granular", 7, 2)
    atoms.set_momenta(np.zeros((len(atoms), 3)))
    d = atoms.calc.state_dict()
    x0 = atoms.positions.copy()
    rng = np.random.default_rng(3)
    x1 = x0 + rng.normal(0.0, 0.004, x0.shape)
    centre = x0.mean(axis=0)
    x2 = centre + (x0 - centre) * 0.99           # compressed: new contacts
    n_before = atoms.calc.contacts.n_active
    builds = atoms.calc.nlist.nbuilds
    atoms.positions = x1
    atoms.get_forces()
    grown.clear()
    atoms.positions = x2
    f2 = atoms.get_forces().copy()
    assert grown and atoms.calc.nlist.nbuilds == builds   # grown, not rebuilt
    # When a fresh calculator loads the committed state and evaluates x2 alone
    b = atoms.copy()
    b.calc = scenes.calculator("granular")
    b.positions = x0
    b.calc.load_state_dict(d, b)
    b.positions = x2
    # Then its forces are the same bit for bit: the first evaluation's proposals
    # (the rows it touched, the slots it took) do not leak into the second's
    assert np.array_equal(b.get_forces(), f2)
    assert atoms.calc.nsteps == b.calc.nsteps
    assert np.array_equal(atoms.calc.contacts.new_active, b.calc.contacts.new_active)
    assert n_before > 50


def test_a_bonded_rock_keeps_no_history_for_its_bonds():
    # Given an FCC rock (ElasticBond + Friction): every pair row is a bond
    atoms = lsm.lattice.fcc(8, 8, 8)
    atoms.calc = lsm.LatticeSolid([
        lsm.effects.ElasticBond(k=1.0, r_cut=1.05),
        lsm.effects.Friction(k_n=1.0, k_s=0.3, mu_s=0.5, mu_d=0.5)])
    atoms.set_momenta(np.random.default_rng(0).normal(0.0, 0.002, (len(atoms), 3)))
    lsm.md.LSMVerlet(atoms, timestep=0.05).run(20)
    c = atoms.calc.contacts
    # Then no row has a contact, and the columns hold only the empty slot and the
    # default room (64 slots), not one slot per row (10,800 rows)
    assert len(c) == atoms.calc.nlist.npairs == 10800
    assert c.n_active == 0 and int(c.count[0]) == 1
    assert c.capacity <= 1 + 64 + 1
    assert c.nbytes < 30 * len(c)       # the slot map (4 B) and the pair rows (16 B)


def test_the_per_row_views_of_the_history_refuse_writes():
    # the views are copies made from the slots: a write into one would change
    # nothing, so it raises
    atoms = _run("granular", 5, 20)
    c = atoms.calc.contacts
    assert c.active.any()
    for name in ("ft", "d0", "slip", "active", "new_active", "new_ft"):
        with pytest.raises(ValueError, match="read-only"):
            getattr(c, name)[0] = 1
