"""The calculator's state in its compact layout (issue 12, memory): the bond table's
break records take no memory until a bond breaks, and the pair list, its pair -> bond
map and a contact table's rows are int32. Every run is the same as before bit for bit
(the equivalence tests elsewhere); these check the layout and what it must keep."""
import numpy as np
import pytest

import ase_lsm as lsm
from ase_lsm.state.bonds import BondTable, stored_nbytes
from ase_lsm.state.neighbors import NeighborList


def _rock(n=5, r_cut=1.05, seed=0, speed=0.002):
    """A small 3D rock (FCC, ElasticBond + Friction), thermal speeds ``speed``."""
    atoms = lsm.lattice.fcc(n, n, n)
    atoms.calc = lsm.LatticeSolid([
        lsm.effects.ElasticBond(k=1.0, r_cut=r_cut),
        lsm.effects.Friction(k_n=1.0, k_s=0.3, mu_s=0.5, mu_d=0.5)])
    atoms.set_momenta(np.random.default_rng(seed).normal(0.0, speed,
                                                         (len(atoms), 3)))
    return atoms


def test_break_records_take_no_memory_until_a_bond_breaks():
    atoms = _rock()
    lsm.md.LSMVerlet(atoms, timestep=0.05).run(5)
    t = atoms.calc.bonds
    assert len(t) > 1000 and t.n_broken == 0
    for c in ("break_step", "e_released"):
        col = getattr(t, c)
        assert col.strides == (0,) and not col.flags.writeable
        assert stored_nbytes(col) == col.itemsize
    assert np.all(t.break_step == -1) and np.all(t.e_released == 0.0)
    # what the table holds: 8 B per bond for each of id_i, id_j, i, j (i, j are
    # id_i, id_j here, as ids are the rows, but counted apart), r0, r_break,
    # r_now, r_prev, 1 for intact, and one value for the stiffness and each break
    # record (the step an int32)
    assert t.nbytes == (8 * 8 + 1) * len(t) + 8 + 4 + 8


def test_first_break_makes_the_records_arrays_with_the_committed_values():
    # r_cut 1.02 at thermal speeds 0.01: the first bond breaks at step 11, and 9
    # of 2,430 by step 60 (measured)
    atoms = _rock(r_cut=1.02, speed=0.01)
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.05)
    seen = []

    def watch():
        t = atoms.calc.bonds
        seen.append((dyn.nsteps, t.n_broken, t.break_step.strides == (0,)))
    dyn.attach(watch, interval=1)
    dyn.run(60)
    t = atoms.calc.bonds
    assert t.n_broken > 0
    # compact exactly while nothing had broken
    assert all(compact == (nb == 0) for _, nb, compact in seen)
    assert t.break_step.flags.writeable and t.e_released.flags.writeable
    broken = ~t.intact
    assert np.all(t.break_step[broken] >= 0) and np.all(t.break_step[~broken] == -1)
    assert np.all(t.e_released[~broken] == 0.0)
    # the released energies are the table's record of calc.energy_released
    assert t.e_released.sum() == pytest.approx(atoms.calc.energy_released, rel=1e-12)
    first = min(s for s, nb, _ in seen if nb > 0)
    assert first > 5       # compact over several steps before it
    assert t.break_step[broken].min() == first


def test_columns_round_trip_compact_and_keep_negative_zero():
    t = BondTable(np.arange(4), np.arange(1, 5), 1.0, 2.0, np.inf)
    cols = t.as_dict()
    # as_dict hands out full writable copies (what a checkpoint writes)
    assert cols["break_step"].strides == (4,) and cols["break_step"].flags.writeable
    back = BondTable.from_columns(cols)
    assert back.break_step.strides == (0,) and back.e_released.strides == (0,)
    # a record that is not the unset value in every row is kept as an array, bit
    # for bit: -0.0 is not +0.0 there
    cols["e_released"][2] = -0.0
    back = BondTable.from_columns(cols)
    assert back.e_released.strides == (8,)
    assert np.signbit(back.e_released[2]) and not np.signbit(back.e_released[1])
    cols["break_step"][1] = 7
    back = BondTable.from_columns(cols)
    assert back.break_step.tolist() == [-1, 7, -1, -1]
    assert back.break_step.dtype == np.int32
    # an int64 column (a checkpoint written before the steps were int32) stays so
    back = BondTable.from_columns(dict(cols, break_step=cols["break_step"].astype(
        np.int64)))
    assert back.break_step.dtype == np.int64 and back.break_step[1] == 7
    with pytest.raises(ValueError, match="entries for 4 bonds"):
        BondTable.from_columns(dict(cols, break_step=np.full(3, -1)))


def test_a_checkpointed_rock_without_breaks_restores_compact_records(tmp_path):
    atoms = _rock(n=4)
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.05)
    dyn.run(3)
    path = tmp_path / "rock.h5"
    lsm.io.write_checkpoint(path, atoms, dyn)
    restart = lsm.io.read_checkpoint(path)
    back = restart.atoms
    restart.dynamics().run(2)
    t = back.calc.bonds
    assert t.break_step.strides == (0,) and t.e_released.strides == (0,)
    dyn.run(2)
    assert np.array_equal(back.positions, atoms.positions)


def test_pair_rows_are_int32():
    atoms = _rock(n=4)
    lsm.md.LSMVerlet(atoms, timestep=0.05).run(2)
    calc = atoms.calc
    nl = calc.nlist
    assert nl.pi.dtype == np.int32 and nl.pj.dtype == np.int32
    assert calc.contacts.rows.dtype == np.int32


def test_pair_list_refuses_more_rows_than_int32_indexes():
    # a zero-stride view: 2**31 rows without their memory
    x = np.broadcast_to(np.zeros(3), (2 ** 31, 3))
    r = np.broadcast_to(np.ones(1), (2 ** 31,))
    with pytest.raises(ValueError, match=r"2\*\*31 - 1; use more MPI ranks"):
        NeighborList(0.1).build(x, r, np.ones(3), np.zeros(3, bool))


def _planar_sample():
    """A 2D triangular lattice of 900 discs, ElasticBond breaking at r_cut 1.02,
    thermal speeds 0.01 in the plane."""
    atoms = lsm.lattice.triangular(30, 30)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0, r_cut=1.02)])
    p = np.random.default_rng(1).normal(0.0, 0.01, (len(atoms), 3))
    p[:, 2] = 0.0
    atoms.set_momenta(p)
    return atoms


def _breaking_run(monkeypatch, room, sample=None, steps=40):
    """``sample`` (default the small 3D rock at r_cut 1.02, thermal speeds 0.01)
    stretched by 1.3% after its bonds are made: 347 bonds of the rock break in 40
    steps, up to 58 in one (measured); the bond loop's break buffer holds
    ``room(n)`` rows for n bonds."""
    atoms = _rock(r_cut=1.02, speed=0.01) if sample is None else sample()
    atoms.get_forces()                  # (the bonds, stress-free)
    atoms.positions *= 1.013
    atoms.cell *= 1.013
    monkeypatch.setattr(lsm.effects.bond.BondRuntime, "break_room",
                        lambda self, n: room(n))
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.05)
    per_step = []
    dyn.attach(lambda: per_step.append(atoms.calc.bonds.n_broken), interval=1)
    dyn.run(steps)
    return atoms, np.diff([0] + per_step)


@pytest.mark.parametrize("sample", [None, _planar_sample], ids=["3d", "planar"])
def test_a_cascade_beyond_the_break_buffer_breaks_the_same_bonds(monkeypatch, sample):
    # the break buffer holds min(n, 1024 + n / 64) rows; with more breaks in one
    # evaluation the rest are found from the recorded lengths: with a buffer of 3
    # rows the run is the one with a buffer of every bond, bit for bit (the 3D and
    # the planar bond loop)
    ref, per_step = _breaking_run(monkeypatch, lambda n: n, sample)
    assert per_step.max() > 3 and ref.calc.bonds.n_broken > 100
    small, _ = _breaking_run(monkeypatch, lambda n: 3, sample)
    t, u = ref.calc.bonds, small.calc.bonds
    assert np.array_equal(t.intact, u.intact)
    assert np.array_equal(t.break_step, u.break_step)
    assert np.array_equal(t.e_released, u.e_released)
    assert ref.calc.energy_released == small.calc.energy_released
    assert np.array_equal(ref.positions, small.positions)
    assert np.array_equal(ref.get_momenta(), small.get_momenta())
    assert np.array_equal(ref.get_stresses(), small.get_stresses())


def test_the_guard_keeps_one_copy_of_the_ids():
    atoms = _rock(n=4)
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.05)
    dyn.run(3)
    good = dyn.guard.good
    assert good["ids"] is good["calc"]["particle"]["id"]
    assert np.array_equal(good["ids"], atoms.arrays["lsm_id"])


def test_a_uniform_stiffness_is_one_value_until_it_is_handed_out():
    atoms = _rock(n=4)
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.05)
    dyn.run(3)
    t = atoms.calc.bonds
    # held as one value (ElasticBond's k for every bond), in states too
    assert t.column("k").strides == (0,) and t.column("k")[0] == 1.0
    assert atoms.calc.state_dict()["effects"][0]["bond"]["k"].strides == (0,)
    # a saved column that is one value is held as one again, another is kept
    cols = t.as_dict()
    assert cols["k"].strides == (8,)
    assert BondTable.from_columns(cols).column("k").strides == (0,)
    cols["k"][3] = 2.0
    back = BondTable.from_columns(cols)
    assert back.column("k").strides == (8,) and back.column("k")[3] == 2.0


def test_per_bond_stiffness_written_into_the_handed_out_column_is_used():
    # bonds only (the forces are a function of the positions and the table)
    atoms = lsm.lattice.fcc(4, 4, 4)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)])
    x0 = atoms.positions.copy()
    atoms.get_forces()                      # (the bonds, stress-free at x0)
    x1 = x0 + np.random.default_rng(2).normal(0.0, 1e-3, x0.shape)
    atoms.positions = x1
    f_uniform = atoms.get_forces()
    t = atoms.calc.bonds
    k = t.k
    assert k.flags.writeable and k.strides == (8,) and np.all(k == 1.0)
    assert t.column("k") is k               # the run reads this array now
    k[:10] = 50.0
    atoms.positions = x0                    # (new positions: evaluated again)
    atoms.get_forces()
    atoms.positions = x1
    f_stiff = atoms.get_forces()
    assert np.abs(f_stiff - f_uniform).max() > 1e-3
    # back to the uniform stiffness: the first forces again, bit for bit
    t.k[:10] = 1.0
    atoms.positions = x0
    atoms.get_forces()
    atoms.positions = x1
    assert np.array_equal(atoms.get_forces(), f_uniform)


def test_an_empty_table_hands_out_a_writable_stiffness():
    # (every process's table: an MPI rank may hold no bond)
    t = BondTable(np.zeros(0, np.int64), np.zeros(0, np.int64), 0.0, 1.0, np.inf)
    t.k[:] = 2.0
    assert t.k.flags.writeable and len(t.k) == 0
    t.k = 3.0                                # (the setter: one value per bond)
    assert t.k.shape == (0,)


def _bond_vectors(atoms, t):
    """x_j - x_i of every bond of ``t``, minimum image (an orthorhombic cell)."""
    d = atoms.positions[t.j] - atoms.positions[t.i]
    box = np.diag(atoms.cell.array)
    for ax in range(3):
        if atoms.pbc[ax]:
            d[:, ax] -= box[ax] * np.rint(d[:, ax] / box[ax])
    return d


def test_a_table_that_cannot_break_pays_nothing_for_breaking():
    # ElasticBond without r_cut: the breaking lengths (inf), the lengths of the
    # last evaluation and the committed ones (NaN: its loop records none) are held
    # as one value each; per-particle stresses and a state round trip keep it so
    atoms = lsm.lattice.fcc(4, 4, 4)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)])
    atoms.set_momenta(np.random.default_rng(3).normal(0.0, 0.002, (len(atoms), 3)))
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.05)
    dyn.run(5)
    t = atoms.calc.bonds
    compact = ("r_break", "r_now", "r_prev")
    assert all(getattr(t, c).strides == (0,) for c in compact)
    assert np.isinf(t.r_break[0]) and np.isnan(t.r_now[0])
    s = atoms.get_stresses()
    assert np.isfinite(s).all() and t.r_now.strides == (0,)
    # the state still gives the committed lengths, measured at the committed
    # positions (not at the unrolled rows the stresses evaluated), and a load keeps
    # them
    state = atoms.calc.state_dict()
    r_prev = state["effects"][0]["bond"]["r_prev"]
    assert r_prev.strides == (8,)
    lengths = np.linalg.norm(_bond_vectors(atoms, t), axis=1)
    assert np.allclose(r_prev, lengths, rtol=0, atol=1e-12)
    atoms.calc.load_state_dict(state)
    t = atoms.calc.bonds
    assert t.r_break.strides == (0,) and t.r_now.strides == (0,)
    assert np.array_equal(t.r_prev, r_prev)
    # after the next steps the loaded lengths are not held any more, and the
    # state measures them at the new committed positions
    dyn.run(2)
    t = atoms.calc.bonds
    assert all(getattr(t, c).strides == (0,) for c in compact)
    r_prev = atoms.calc.state_dict()["effects"][0]["bond"]["r_prev"]
    assert np.allclose(r_prev, np.linalg.norm(_bond_vectors(atoms, t), axis=1),
                       rtol=0, atol=1e-12)
    # a rotational bond's loop writes every length: its lengths stay per bond
    rot = lsm.lattice.fcc(3, 3, 3)
    lsm.lattice.add_rotation(rot)
    rot.calc = lsm.LatticeSolid([lsm.effects.RotationalBond(kn=1.0, ks=0.4,
                                                            kb=0.05, kt=0.05)])
    lsm.md.RotationalVerlet(rot, timestep=0.05).run(2)
    assert rot.calc.bonds.r_now.flags.writeable
    assert np.isfinite(rot.calc.bonds.r_now).all()


def test_break_steps_are_int32_until_a_step_does_not_fit_then_int64():
    # 4 B per bond in the table and in each state copying it (the guard's): the
    # commit of step 2**31 - 1 or later widens the column, keeping every record
    atoms = _rock(r_cut=1.02, speed=0.01)
    calc = atoms.calc
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.05)
    dyn.run(40)
    t = calc.bonds
    assert t.n_broken > 0 and t.break_step.dtype == np.int32
    st = calc.state_dict()
    assert st["effects"][0]["bond"]["break_step"].dtype == np.int32
    before = t.break_step.copy()
    calc.nsteps = 2**31 - 10
    dyn.run(60)
    t = calc.bonds
    assert t.break_step.dtype == np.int64
    old = before >= 0
    assert np.array_equal(t.break_step[old], before[old])
    late = t.break_step[~old & ~t.intact]
    assert len(late) and late.min() >= 2**31 - 9 and late.max() <= 2**31 + 50
    # a state of the widened table restores it as it is, records beyond int32
    s2 = calc.state_dict()
    steps = s2["effects"][0]["bond"]["break_step"]
    assert steps.dtype == np.int64 and steps.max() > 2**31
    other = _rock(r_cut=1.02, speed=0.01)
    other.calc.load_state_dict(s2, other)
    assert np.array_equal(other.calc.bonds.break_step, t.break_step)
    # an int64 column of one value (no break) widens and stays one value
    quiet = _rock()
    qd = lsm.md.LSMVerlet(quiet, timestep=0.05)
    qd.run(2)
    quiet.calc.nsteps = 2**31
    qd.run(2)
    col = quiet.calc.bonds.break_step
    assert col.dtype == np.int64 and col.strides == (0,) and np.all(col == -1)
