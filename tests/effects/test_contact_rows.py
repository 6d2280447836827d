"""Contact history moved by rows (``ContactTable.rows_touching`` / ``absorb``, the
MPI migration of ``FrictionRuntime``): the rows that touch some particles are the
table's own canonical rows of those particles, and rows taken in by ``absorb``
attach at the next remap exactly as a table installed from all the rows would (the
migration's former path: export everything, merge, install).

The expected values are the former path's own results on the same history."""
import numpy as np
import pytest

import ase_lsm as lsm
import ase_lsm.bench.lammps as scenes
from ase_lsm.state import rows as keyed
from ase_lsm.state.contacts import ContactTable

KEYS = ("lo", "hi", "ft", "d0", "slip")


@pytest.fixture(scope="module")
def granular():
    """A settled granular scene: its contact history (canonical rows), particle
    ids and pair list, and a subset of the particles in contacts."""
    atoms, dt, _ = scenes.build("rotating", 7)
    lsm.md.RotationalVerlet(atoms, timestep=dt).run(80)
    c = atoms.calc
    hist = c.contacts.canonical_rows()
    ids = atoms.arrays["lsm_id"].copy()
    nl = c.nlist
    pi, pj = nl.pi[:nl.npairs].copy(), nl.pj[:nl.npairs].copy()
    some = np.unique(hist["lo"])[::3]
    assert len(hist["lo"]) > 300 and len(some) > 50
    return hist, ids, pi, pj, some


def _attached(hist, ids, pi, pj):
    t = ContactTable()
    t.install(hist)
    t.remap(ids, pi, pj)
    return t


def _touching(hist, ids):
    return keyed.take(hist, np.flatnonzero(keyed.touching("pair", hist, ids)))


def _moved(ids, pi, pj, seed=0):
    """The same pairs over particle rows in another order (as after a
    migration)."""
    perm = np.random.default_rng(seed).permutation(len(ids))
    inv = np.empty_like(perm)
    inv[perm] = np.arange(len(perm))
    return ids[perm], inv[pi], inv[pj]


def _same_table(a, b):
    assert np.array_equal(a.slot, b.slot)
    for k in ("ft", "d0", "slip", "active"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    assert int(a.count[0]) == int(b.count[0])


def test_rows_touching_are_the_canonical_rows_of_those_particles(granular):
    hist, ids, pi, pj, some = granular
    t = _attached(hist, ids, pi, pj)
    want = _touching(t.canonical_rows(), some)
    got = t.rows_touching(some)
    assert 0 < len(got["lo"]) < len(hist["lo"])
    for k in KEYS:
        assert got[k].dtype == want[k].dtype and np.array_equal(got[k], want[k]), k
    # an installed table (keys explicit) gives the attached table's rows
    u = ContactTable()
    u.install(hist)
    assert all(np.array_equal(u.rows_touching(some)[k], got[k]) for k in KEYS)
    # no particle: no row, with the columns' layout (the migration's message layout)
    empty = t.rows_touching(np.zeros(0, dtype=np.int64))
    assert [(k, v.dtype, v.shape[1:]) for k, v in empty.items()] == \
        [(k, want[k].dtype, want[k].shape[1:]) for k in KEYS]
    assert len(empty["lo"]) == 0


@pytest.mark.parametrize("held", ["new", "duplicate", "installed"])
def test_absorbed_rows_attach_as_an_installed_merge_would(granular, held):
    hist, ids, pi, pj, some = granular
    travel = _touching(hist, some)
    rest = keyed.take(hist, np.flatnonzero(~keyed.touching("pair", hist, some)))
    # Given a table that holds the other contacts ("new": the received rows are not
    # held here), or all of them ("duplicate": they were held here too), attached
    # to the pair list, or installed and not yet attached ("installed")
    if held == "installed":
        t = ContactTable()
        t.install(rest)
    else:
        t = _attached(rest if held == "new" else hist, ids, pi, pj)
    # and the former path's table: every row exported, merged, installed
    ref = ContactTable()
    ref.install(keyed.extend("pair", t.canonical_rows(), [travel]))
    # When the travelling rows are absorbed
    t.absorb(travel)
    # Then the table lists each contact once, as the merge
    got, want = t.canonical_rows(), ref.canonical_rows()
    order_g = np.lexsort((got["hi"], got["lo"]))
    order_w = np.lexsort((want["hi"], want["lo"]))
    for k in KEYS:
        assert np.array_equal(got[k][order_g], want[k][order_w]), k
    assert len(got["lo"]) == len(hist["lo"])
    # and both attach to a pair list over the particle rows in another order
    # bit for bit alike (slots, vectors, slip flags)
    moved = _moved(ids, pi, pj)
    t.remap(*moved)
    ref.remap(*moved)
    _same_table(t, ref)
    assert t.n_active == len(hist["lo"])
    assert len(t.canonical_rows()["lo"]) == len(hist["lo"])


def test_absorbed_rows_with_negative_ids_are_kept_apart():
    # (review) ids may be any distinct integers: two different pairs must not share
    # a key when the duplicates of absorbed rows are removed
    def rows(pairs):
        lo, hi = np.array(pairs, dtype=np.int64).T
        n = len(lo)
        return {"lo": lo, "hi": hi, "ft": np.arange(3.0 * n).reshape(n, 3),
                "d0": np.ones((n, 3)), "slip": np.zeros(n, dtype=bool)}
    t = ContactTable()
    t.install(rows([(-2, -1)]))
    t.absorb(rows([(-3, 5), (-2, -1)]))         # a new contact and a held one
    got = t.canonical_rows()
    assert sorted(zip(got["lo"].tolist(), got["hi"].tolist())) == [(-3, 5), (-2, -1)]
    assert len(t.rows_touching(np.array([5]))["lo"]) == 1
