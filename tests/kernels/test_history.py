"""Contact history carried to a rebuilt pair list (kernels/history.py) against a
direct reference: for each new row, the old active row with the same unordered id
pair, its vectors turned by old_sign * new_sign. Both paths: particle rows as at
the last remap (bucketed by row) and rows renumbered (hashed global ids)."""
import numpy as np
import pytest

from ase_lsm.state.contacts import ContactTable


def reference(old_keys, old_sign, ft, d0, slip, active, id_i, id_j):
    index = {}
    for k in range(len(old_keys)):
        if active[k]:
            index.setdefault((int(old_keys[k, 0]), int(old_keys[k, 1])), k)
    n = len(id_i)
    out = {"ft": np.zeros((n, 3)), "d0": np.zeros((n, 3)),
           "slip": np.zeros(n, bool), "active": np.zeros(n, bool),
           "keys": np.zeros((n, 2), np.int64), "sign": np.zeros(n)}
    for m in range(n):
        lo, hi = sorted((int(id_i[m]), int(id_j[m])))
        sg = 1.0 if id_i[m] <= id_j[m] else -1.0
        out["keys"][m] = lo, hi
        out["sign"][m] = sg
        k = index.get((lo, hi))
        if k is not None:
            out["ft"][m] = ft[k] * (old_sign[k] * sg)
            out["d0"][m] = d0[k] * (old_sign[k] * sg)
            out["slip"][m] = slip[k]
            out["active"][m] = True
    return out


def random_rows(rng, n, npairs):
    pairs = {tuple(sorted(rng.choice(n, 2, replace=False))) for _ in range(npairs)}
    return np.array(sorted(pairs), dtype=np.int64)


@pytest.mark.parametrize("renumber", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_remap_matches_reference(seed, renumber):
    rng = np.random.default_rng(seed)
    n = 400
    ids = rng.choice(10 ** 9, size=n, replace=False)       # sparse global ids
    rows = random_rows(rng, n, 3000)
    old = rows[rng.random(len(rows)) < 0.6]
    c = ContactTable()
    c.remap(ids, old[:, 0], old[:, 1])            # rows, no history yet
    assert not c.active.any()
    m = len(old)
    c.ft[:] = rng.normal(size=(m, 3))
    c.d0[:] = rng.normal(size=(m, 3))
    c.slip[:] = rng.random(m) < 0.3
    c.active[:] = rng.random(m) < 0.7
    # the new list: a random subset of all pairs, each in a random orientation
    new = rows[rng.random(len(rows)) < 0.7]
    flip = rng.random(len(new)) < 0.5
    pi = np.where(flip, new[:, 1], new[:, 0])
    pj = np.where(flip, new[:, 0], new[:, 1])
    if renumber:            # the particles change rows (a migration, a reload)
        perm = rng.permutation(n)
        inv = np.argsort(perm)
        ids = ids[perm]
        pi, pj = inv[pi], inv[pj]
    want = reference(c.keys, c.sign, c.ft, c.d0, c.slip, c.active, ids[pi], ids[pj])
    assert want["active"].sum() > 100           # the case is not trivial
    assert (want["sign"] < 0).any() and (c.sign < 0).any()
    c.remap(ids, pi, pj)
    for name in ("ft", "d0", "slip", "active", "keys", "sign"):
        np.testing.assert_array_equal(getattr(c, name), want[name], err_msg=name)


def test_remap_of_an_empty_table_and_list():
    c = ContactTable()
    ids = np.array([7, 3, 9, 1, 2])
    c.remap(ids, np.zeros(0, np.int64), np.zeros(0, np.int64))
    assert len(c) == 0
    c.remap(ids, np.array([1, 2]), np.array([3, 4]))
    np.testing.assert_array_equal(c.keys, [[1, 3], [2, 9]])
    np.testing.assert_array_equal(c.sign, [-1.0, -1.0])
    assert not c.active.any()
