"""``bond_loop_2d`` (planar models) is bit for bit ``bond_loop`` on a planar model,
and the forces-only loops (``bond_forces``, ``bond_forces_2d``) are bit for bit the
forces, lengths and breaks of the tallying ones.

In a planar model every z is equal, so dz = 0 and every z term the 3D kernel adds
is an exact 0: forces (x, y), energy, per-particle energies, the xx, yy, xy virial,
lengths and the staged breaks must be identical, not merely close.
"""
import numpy as np
import pytest

import ase_lsm as lsm
from ase_lsm.kernels.bond_loop import (bond_forces, bond_forces_2d, bond_loop,
                                      bond_loop_2d)


def run(kernel, x, t, box, per, n_local):
    f = np.zeros_like(x)
    e_atom = np.zeros(len(x))
    vir = np.zeros(6)
    broken = np.zeros(len(t), np.int64)
    r_now = np.zeros(len(t))
    e, nb, bad = kernel(x, t.i, t.j, t.r0, t.k, t.r_break, t.intact, box, per, f,
                        e_atom, True, vir, True, broken, n_local, r_now)
    return e, nb, bad, f, e_atom, vir, broken[:nb], r_now


def stretched_table(planar, every, seed):
    """(bond table, positions, box, per): a 2D lattice (planar kernels) or an FCC
    block (3D) with every ``every``-th bond already broken, shaken so that some
    bonds are stretched beyond breaking."""
    atoms = (lsm.lattice.triangular(24, 20, pbc=True) if planar
             else lsm.lattice.fcc(6, 5, 4))
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.3, r_cut=1.01)])
    atoms.get_forces()
    t = atoms.calc.bonds
    t.intact[::every] = False
    rng = np.random.default_rng(seed)
    x = atoms.positions.copy()
    x[:, :2 if planar else 3] += rng.normal(0.0, 0.01, (len(x), 2 if planar else 3))
    return t, x, atoms.calc.box, atoms.calc.per


@pytest.mark.parametrize("pbc", [False, True])
@pytest.mark.parametrize("ghosts", [False, True])
def test_bond_loop_2d_is_bond_loop_bit_for_bit(pbc, ghosts):
    atoms = lsm.lattice.triangular(24, 20, pbc=pbc)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.3, r_cut=1.01)])
    atoms.get_forces()
    t = atoms.calc.bonds
    t.intact[::17] = False                       # some bonds already broken
    rng = np.random.default_rng(4)
    x = atoms.positions.copy()
    x[:, :2] += rng.normal(0.0, 0.01, (len(x), 2))   # some stretched beyond r_cut
    box, per = atoms.calc.box, atoms.calc.per
    n_local = len(x) - 40 if ghosts else len(x)   # last rows as if ghosts
    ref = run(bond_loop, x, t, box, per, n_local)
    new = run(bond_loop_2d, x, t, box, per, n_local)
    assert ref[1] > 0                             # breaks are staged
    assert ref[0] == new[0] and ref[1:3] == new[1:3]
    np.testing.assert_array_equal(ref[3][:, :2], new[3][:, :2])
    assert np.all(new[3][:, 2] == 0.0)
    np.testing.assert_array_equal(ref[4], new[4])
    np.testing.assert_array_equal(ref[5][[0, 1, 5]], new[5][[0, 1, 5]])
    assert np.all(new[5][[2, 3, 4]] == 0.0)
    np.testing.assert_array_equal(ref[6], new[6])
    np.testing.assert_array_equal(ref[7][t.intact], new[7][t.intact])


def test_intact_reach_is_the_largest_finite_break_length_of_intact_bonds():
    from ase_lsm.kernels.bond_loop import intact_reach
    rng = np.random.default_rng(5)
    r_break = rng.uniform(1.0, 2.0, 1000)
    intact = rng.random(1000) < 0.7
    k = int(np.argmax(np.where(intact, -np.inf, r_break)))   # longest broken one
    r_break[k] = 5.0                                        # does not count
    assert intact_reach(intact, r_break) == (r_break[intact].max(), False)
    r_break[np.flatnonzero(intact)[3]] = np.inf             # an unbreakable bond
    assert intact_reach(intact, r_break) == (r_break[intact & np.isfinite(r_break)]
                                             .max(), True)
    assert intact_reach(np.zeros(0, bool), np.zeros(0)) == (0.0, False)


@pytest.mark.parametrize("planar", [False, True])
@pytest.mark.parametrize("ghosts", [False, True])
def test_forces_only_loops_are_the_tallying_loops_bit_for_bit(planar, ghosts):
    # a 2D lattice (planar kernels) or an FCC block (3D), stretched so that some
    # bonds break, some already broken, and with the last rows as if ghosts
    t, x, box, per = stretched_table(planar, 13, 8)
    n_local = len(x) - 30 if ghosts else len(x)
    tally, plain = (bond_loop_2d, bond_forces_2d) if planar else (bond_loop, bond_forces)
    ref = run(tally, x, t, box, per, n_local)
    new = run(plain, x, t, box, per, n_local)
    assert ref[1] > 0 and ref[0] > 0.0            # breaks staged, energy tallied
    assert new[0] == 0.0                          # (nothing tallied)
    assert ref[1:3] == new[1:3]
    np.testing.assert_array_equal(ref[3], new[3])
    np.testing.assert_array_equal(ref[6], new[6])
    np.testing.assert_array_equal(ref[7][t.intact], new[7][t.intact])
    assert np.all(new[4] == 0.0) and np.all(new[5] == 0.0)


@pytest.mark.parametrize("planar", [False, True])
@pytest.mark.parametrize("breakable", [False, True])
@pytest.mark.parametrize("ghosts", [False, True])
def test_energy_only_loops_are_the_tallying_loops_bit_for_bit(planar, breakable,
                                                              ghosts):
    # the loops without per-particle energy and virial code give the same forces,
    # energy (summed in the same order), lengths and breaks as the full ones, and
    # leave the per-particle energies and virial they are handed alone
    from ase_lsm.kernels.bond_loop import bond_kernel
    t, x, box, per = stretched_table(planar, 11, 12)
    n_local = len(x) - 30 if ghosts else len(x)
    ref = run(bond_kernel(planar, True, breakable), x, t, box, per, n_local)
    new = run(bond_kernel(planar, True, breakable, extra=False), x, t, box, per,
              n_local)
    assert ref[0] > 0.0 and ref[0] == new[0]
    assert ref[1:3] == new[1:3] and (ref[1] > 0) == breakable
    np.testing.assert_array_equal(ref[3], new[3])
    np.testing.assert_array_equal(ref[6], new[6])
    np.testing.assert_array_equal(ref[7], new[7])
    assert np.abs(ref[4]).max() > 0.0 and np.all(new[4] == 0.0)
    assert np.abs(ref[5]).max() > 0.0 and np.all(new[5] == 0.0)


@pytest.mark.parametrize("planar", [False, True])
@pytest.mark.parametrize("tally", [False, True])
def test_unbreakable_loops_are_the_breakable_ones_on_a_table_that_cannot_break(
        planar, tally):
    # the same table with every r_break = inf: the loops for tables that cannot
    # break give the same forces, energy, per-particle energies and virial bit for
    # bit, report no break and leave r_now alone (the breakable loop writes it)
    from ase_lsm.kernels.bond_loop import bond_kernel
    atoms = (lsm.lattice.triangular(24, 20, pbc=True) if planar
             else lsm.lattice.fcc(6, 5, 4))
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.3)])
    atoms.get_forces()
    t = atoms.calc.bonds
    assert np.all(np.isinf(t.r_break))
    t.intact[::13] = False
    rng = np.random.default_rng(9)
    x = atoms.positions.copy()
    x[:, :2 if planar else 3] += rng.normal(0.0, 0.05, (len(x), 2 if planar else 3))
    box, per = atoms.calc.box, atoms.calc.per
    ref = run(bond_kernel(planar, tally, True), x, t, box, per, len(x) - 30)
    new = run(bond_kernel(planar, tally, False), x, t, box, per, len(x) - 30)
    assert ref[1] == 0 and new[1] == 0 and ref[2] == new[2] == -1
    assert ref[0] == new[0] and (ref[0] > 0.0) == tally
    for a, b in zip(ref[3:6], new[3:6]):
        np.testing.assert_array_equal(a, b)
    assert np.all(ref[7][t.intact] > 0.0)          # the breakable loop wrote lengths
    assert np.all(new[7] == 0.0)                   # (run() hands in zeros)
    assert np.abs(ref[3]).max() > 0.0


@pytest.mark.parametrize("ghosts", [False, True])
def test_rot_bond_loop_blocks_are_the_bonds_one_by_one(ghosts):
    # rot_bond_loop computes blocks of ROT_BOND_BLOCK bonds in columns. Each bond
    # evaluated alone (a block of one) gives its loads, energy, length and force and
    # torque terms; the whole table (several blocks, some bonds not intact, some
    # breaking, a zero-length one) must give exactly those, and the forces, torques,
    # energies and virial summed in bond order (the order of the additions is the
    # same, so the sums are equal bit for bit)
    from ase_lsm.kernels.bond_loop import ROT_BOND_BLOCK, rot_bond_loop
    atoms = lsm.lattice.fcc(4, 4, 3, pbc=True)
    lsm.lattice.add_rotation(atoms)
    atoms.calc = lsm.LatticeSolid([lsm.effects.RotationalBond(
        kn=1.0, ks=0.5, kb=0.1, kt=0.1, fn_max=0.05, fs_max=0.05, mt_max=0.05,
        mb_max=0.05)])
    atoms.get_forces()
    calc, t = atoms.calc, atoms.calc.bonds
    eff = calc.scene.effects[0]
    assert len(t) > 3 * ROT_BOND_BLOCK
    rng = np.random.default_rng(3)
    x = atoms.positions + rng.normal(0.0, 0.012, atoms.positions.shape)
    q = atoms.arrays["lsm_quat"] + rng.normal(0.0, 0.012, (len(atoms), 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    x[t.j[5]] = x[t.i[5]]                      # a bond of length zero
    intact = t.intact.copy()
    intact[::11] = False
    n = len(x)
    n_local = n - 20 if ghosts else n

    def run(mask):
        out = {"f": np.zeros((n, 3)), "tq": np.zeros((n, 3)), "vir": np.zeros(6),
               "e_atom": np.zeros(n), "broken": np.zeros(len(t), np.int64),
               "e_now": np.zeros(len(t)), "load": np.zeros((len(t), 4)),
               "r_now": np.zeros(len(t))}
        e, nb, bad = rot_bond_loop(
            x, q, t.i, t.j, t.r0, t.k, eff.ks, eff.kb, eff.kt,
            np.asarray(eff.inv_strengths), t.frame, mask, calc.box, calc.per,
            out["f"], out["tq"], out["e_atom"], True, out["vir"], True,
            out["broken"], n_local, out["e_now"], out["load"], out["r_now"])
        out["broken"] = out["broken"][:nb]
        return e, bad, out

    e, bad, whole = run(intact)
    assert bad == 5 and 0 < len(whole["broken"]) < intact.sum() // 2
    f = np.zeros((n, 3))
    tq = np.zeros((n, 3))
    e_atom = np.zeros(n)
    vir = np.zeros(6)
    e_sum = 0.0
    broken = []
    for b in np.flatnonzero(intact):
        one = np.zeros(len(t), dtype=bool)
        one[b] = True
        e_b, bad_b, alone = run(one)
        for col in ("e_now", "r_now"):
            assert alone[col][b].tobytes() == whole[col][b].tobytes()
        if bad_b == b:
            continue
        assert alone["load"][b].tobytes() == whole["load"][b].tobytes()
        if len(alone["broken"]):
            broken.append(b)
            continue
        f += alone["f"]                  # (other rows add exact zeros)
        tq += alone["tq"]
        e_atom += alone["e_atom"]
        vir += alone["vir"]
        e_sum += e_b
    np.testing.assert_array_equal(whole["broken"], broken)
    for name, got in (("f", f), ("tq", tq), ("e_atom", e_atom), ("vir", vir)):
        np.testing.assert_array_equal(whole[name], got, err_msg=name)
    assert e == e_sum


def test_longest_unbreakable_is_the_longest_intact_bond_without_a_break_length():
    from ase_lsm.kernels.bond_loop import bond_lengths, longest_unbreakable
    atoms = lsm.lattice.fcc(4, 4, 3, pbc=True)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)])
    atoms.get_forces()
    t, calc = atoms.calc.bonds, atoms.calc
    rng = np.random.default_rng(6)
    x = atoms.positions + rng.normal(0.0, 0.05, atoms.positions.shape)
    r = np.empty(len(t))
    bond_lengths(x, t.i, t.j, calc.box, calc.per, r)
    intact = rng.random(len(t)) < 0.8
    r_break = np.where(rng.random(len(t)) < 0.5, np.inf, 2.0)
    k = int(np.argmax(r))
    intact[k] = False                          # the longest bond, broken: not counted
    r_break[k] = np.inf
    unb = intact & ~np.isfinite(r_break)
    got = longest_unbreakable(x, t.i, t.j, intact, r_break, calc.box, calc.per)
    assert got == r[unb].max() and got < r.max()
    assert longest_unbreakable(x, t.i, t.j, np.zeros(len(t), bool), r_break,
                               calc.box, calc.per) == 0.0
    x[t.i[np.flatnonzero(unb)[0]]] = np.nan
    assert np.isnan(longest_unbreakable(x, t.i, t.j, intact, r_break, calc.box,
                                        calc.per))


def test_unbreakable_table_state_measures_its_committed_lengths():
    # a table that cannot break records no lengths while stepping; its state
    # measures them at the positions of its last evaluation (the numbers the loop
    # would have recorded: bond_lengths there). A state loaded into the runtime is
    # handed back as loaded until the next evaluation, whose rows the table then has
    from ase_lsm.kernels.bond_loop import bond_lengths
    from ase_lsm.effects.bond import BondRuntime
    atoms = lsm.lattice.fcc(3, 3, 3)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)])
    atoms.set_momenta(np.random.default_rng(2).normal(0.0, 0.01, (len(atoms), 3)))
    lsm.md.LSMVerlet(atoms, timestep=0.05).run(5)
    calc = atoms.calc
    rt = next(r for r in calc.runtimes if isinstance(r, BondRuntime))
    t = calc.bonds
    assert np.all(np.isnan(t.r_prev))               # nothing recorded while stepping
    want = np.empty(len(t))
    bond_lengths(atoms.positions, t.i, t.j, calc.box, calc.per, want)
    st = rt.state()
    np.testing.assert_array_equal(st["bond"]["r_prev"], want)
    loaded = {k: (dict(v) if isinstance(v, dict) else v) for k, v in st.items()}
    loaded["bond"]["r_prev"] = 2.0 * want
    rt.load_state(loaded)
    np.testing.assert_array_equal(rt.state()["bond"]["r_prev"], 2.0 * want)
