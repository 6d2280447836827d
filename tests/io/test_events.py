"""Break events: exact step, ids, position and released energy of every break."""
import numpy as np
import pytest

from ase_lsm.io import BreakEventLog


def test_events_match_the_bond_table_and_the_released_energy(lattice_run):
    # Given a run logging breaks every step
    atoms, dyn = lattice_run()
    log = BreakEventLog(atoms)
    dyn.attach(log, interval=1)
    # When bonds break
    dyn.run(60)
    ev = log.table()
    t = atoms.calc.bonds
    # Then each broken bond is logged once, with its break step
    assert len(ev["step"]) == t.n_broken > 100
    rows = np.flatnonzero(~t.intact)
    key = {(a, b): s for a, b, s in zip(t.id_i[rows], t.id_j[rows], t.break_step[rows])}
    assert {(a, b): s for a, b, s in zip(ev["id_i"], ev["id_j"], ev["step"])} == key
    assert np.all(np.diff(ev["step"]) >= 0)
    # and the energies are what the calculator released (k/2 s_prev s per bond,
    # docs/physics.md), summing to calc.energy_released
    assert ev["energy"].sum() == pytest.approx(atoms.calc.energy_released, rel=1e-12)
    # lengths exceed the breaking length, r_break = 1.02 r0 = 1.02
    assert np.all(ev["length"] > 1.02)
    # 0 < k/2 s_prev s <= k/2 s^2 with s = length - r0 (s_prev <= 0.02 < s)
    s = ev["length"] - 1.0
    assert np.all(ev["energy"] > 0) and np.all(ev["energy"] <= 0.5 * s * s)


def test_event_position_is_the_bond_midpoint_at_the_break(lattice_run):
    atoms, dyn = lattice_run()
    log = BreakEventLog(atoms)
    snaps = {}
    dyn.attach(log, interval=1)
    dyn.attach(lambda: snaps.__setitem__(atoms.calc.nsteps,
                                         atoms.positions.copy()), interval=1)
    dyn.run(30)
    ev = log.table()
    for s, i, j, pos, r in zip(ev["step"], ev["id_i"], ev["id_j"], ev["position"],
                               ev["length"]):
        x = snaps[s]
        assert np.allclose(pos, 0.5 * (x[i] + x[j]), rtol=0, atol=1e-14)
        assert r == pytest.approx(np.linalg.norm(x[j] - x[i]), rel=1e-15)


def test_sparse_logging_warns(lattice_run):
    atoms, dyn = lattice_run()
    log = BreakEventLog(atoms)
    dyn.attach(log, interval=7)
    with pytest.warns(RuntimeWarning, match="interval=1"):
        dyn.run(28)      # the last call is at step 28
    assert len(log) == atoms.calc.bonds.n_broken


def test_a_log_called_twice_per_step_logs_each_break_once(lattice_run):
    # Given a breaking run whose log is attached twice: the second call of a step
    # finds nothing new, and a step without breaks scans nothing
    atoms, dyn = lattice_run()
    log = BreakEventLog(atoms)
    dyn.attach(log, interval=1)
    dyn.attach(log, interval=1)
    dyn.run(60)
    ev = log.table()
    t = atoms.calc.bonds
    # Then each broken bond is logged once, with its break step
    rows = np.flatnonzero(~t.intact)
    key = {(a, b): s for a, b, s in zip(t.id_i[rows], t.id_j[rows], t.break_step[rows])}
    assert len(ev["step"]) == len(key) == t.n_broken > 100
    assert {(a, b): s for a, b, s in zip(ev["id_i"], ev["id_j"], ev["step"])} == key
    # and the steps without a break came in it (the run stops breaking)
    assert len(set(ev["step"].tolist())) < 60
