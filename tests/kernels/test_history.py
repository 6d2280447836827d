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


@pytest.mark.parametrize("ids_kind", ["sparse", "dense"])
@pytest.mark.parametrize("renumber", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_remap_matches_reference(seed, renumber, ids_kind):
    # renumbered rows: sparse ids are matched by hashing, dense ids (a rank's local
    # and ghost ids) by translating the old rows through an id -> row table
    rng = np.random.default_rng(seed)
    n = 400
    if ids_kind == "sparse":
        ids = rng.choice(10 ** 9, size=n, replace=False)
    else:
        ids = rng.permutation(2 * n)[:n] + 1000
    rows = random_rows(rng, n, 3000)
    old = rows[rng.random(len(rows)) < 0.6]
    c = ContactTable()
    c.remap(ids, old[:, 0], old[:, 1])            # rows, no history yet
    assert not c.active.any()
    m = len(old)
    c.set_rows(rng.normal(size=(m, 3)), rng.normal(size=(m, 3)),
               rng.random(m) < 0.3, rng.random(m) < 0.7)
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


def test_remap_translates_rows_only_when_every_id_is_held_once(monkeypatch):
    # a renumbering that drops particles and holds one id twice (a periodic image):
    # the translation refuses it and the ids are hashed; without the duplicate the
    # rows are translated; both give the reference's history
    import copy
    from ase_lsm.state import contacts
    trusted, real = [], contacts.localize_dense
    def spy(*a):                              # -2: an id held twice, rows refused
        found = real(*a)
        trusted.append(found != -2)
        return found
    monkeypatch.setattr(contacts, "localize_dense", spy)
    rng = np.random.default_rng(11)
    n = 300
    ids = np.arange(n) + 50
    rows = random_rows(rng, n, 2000)
    c = ContactTable()
    c.remap(ids, rows[:, 0], rows[:, 1])
    m = len(rows)
    c.set_rows(rng.normal(size=(m, 3)), rng.normal(size=(m, 3)),
               rng.random(m) < 0.3, rng.random(m) < 0.7)
    trusted.clear()
    for dup in (False, True):
        keep = np.flatnonzero(rng.random(n) < 0.8)          # some particles left
        new_ids = ids[rng.permutation(keep)]
        if dup:
            new_ids = np.r_[new_ids, new_ids[0]]             # an id held twice
        k = len(new_ids)
        pairs = random_rows(rng, k, 1500)
        d = copy.deepcopy(c)
        want = reference(c.keys, c.sign, c.ft, c.d0, c.slip, c.active,
                         new_ids[pairs[:, 0]], new_ids[pairs[:, 1]])
        assert want["active"].sum() > 20
        d.remap(new_ids, pairs[:, 0], pairs[:, 1])
        for name in ("ft", "d0", "slip", "active", "keys", "sign"):
            np.testing.assert_array_equal(getattr(d, name), want[name], err_msg=name)
    assert trusted == [True, False]          # translated, then refused (hashed)
    # a table installed from canonical rows (a loaded state: explicit keys) is
    # translated through its keys
    keep = np.flatnonzero(rng.random(n) < 0.8)
    new_ids = ids[rng.permutation(keep)]
    pairs = random_rows(rng, len(new_ids), 1500)
    flip = rng.random(len(pairs)) < 0.5
    pi = np.where(flip, pairs[:, 1], pairs[:, 0])
    pj = np.where(flip, pairs[:, 0], pairs[:, 1])
    e = ContactTable()
    e.install(c.canonical_rows())
    want = reference(e.keys, e.sign, e.ft, e.d0, e.slip, e.active,
                     new_ids[pi], new_ids[pj])
    assert want["active"].sum() > 20 and (want["sign"] < 0).any()
    trusted.clear()
    e.remap(new_ids, pi, pj)
    assert trusted == [True]
    for name in ("ft", "d0", "slip", "active", "keys", "sign"):
        np.testing.assert_array_equal(getattr(e, name), want[name], err_msg=name)


def test_remap_of_an_empty_table_and_list():
    c = ContactTable()
    ids = np.array([7, 3, 9, 1, 2])
    c.remap(ids, np.zeros(0, np.int64), np.zeros(0, np.int64))
    assert len(c) == 0
    c.remap(ids, np.array([1, 2]), np.array([3, 4]))
    np.testing.assert_array_equal(c.keys, [[1, 3], [2, 9]])
    np.testing.assert_array_equal(c.sign, [-1.0, -1.0])
    assert not c.active.any()


def test_canonical_rows_of_derived_and_installed_keys_agree():
    # canonical_rows: the active rows turned to lo -> hi. A table attached to rows
    # (keys derived from the rows' ids, one numba pass) and the same history
    # installed from those canonical rows (explicit keys, numpy) give the same rows
    rng = np.random.default_rng(5)
    n = 300
    ids = rng.choice(10 ** 6, size=n, replace=False)
    rows = random_rows(rng, n, 2000)
    flip = rng.random(len(rows)) < 0.5
    pi = np.where(flip, rows[:, 1], rows[:, 0])
    pj = np.where(flip, rows[:, 0], rows[:, 1])
    c = ContactTable()
    c.remap(ids, pi, pj)
    m = len(pi)
    c.set_rows(rng.normal(size=(m, 3)), rng.normal(size=(m, 3)),
               rng.random(m) < 0.3, rng.random(m) < 0.6)
    got = c.canonical_rows()
    act = np.flatnonzero(c.active)
    a, b = ids[pi[act]], ids[pj[act]]
    sg = np.where(a <= b, 1.0, -1.0)[:, None]
    want = {"lo": np.minimum(a, b), "hi": np.maximum(a, b), "ft": c.ft[act] * sg,
            "d0": c.d0[act] * sg, "slip": c.slip[act]}
    assert (sg < 0).any() and len(act) > 500
    for k in want:
        np.testing.assert_array_equal(got[k], want[k], err_msg=k)
    c2 = ContactTable()
    c2.install(got)
    for k, v in c2.canonical_rows().items():
        np.testing.assert_array_equal(v, want[k], err_msg=k)


def test_fresh_keys_against_a_python_set():
    from ase_lsm.kernels.history import fresh_keys
    rng = np.random.default_rng(9)
    for nb, nr in ((0, 0), (0, 50), (40, 0), (500, 300), (3000, 2000)):
        kb = rng.choice(10 ** 12, size=nb, replace=False).astype(np.int64)
        pool = np.r_[kb, rng.integers(0, 10 ** 12, nr)]
        kr = rng.choice(pool, size=nr) if len(pool) else np.zeros(0, np.int64)
        seen, want = set(kb.tolist()), []
        for t, v in enumerate(kr.tolist()):
            if v not in seen:
                seen.add(v)
                want.append(t)
        got = fresh_keys(kb, kr.astype(np.int64))
        assert got.tolist() == want
        if nb and nr:
            assert 0 < len(want) < nr          # both kinds of entry occur


def test_consecutive_remaps_reuse_buffers_without_aliasing():
    # rebuilds write the carried history into a buffer set the committed columns do
    # not use and stage into the other; with commits in between (so the committed
    # columns are such views when the next rebuild reads them), every remap must
    # still give the reference's history, and a stash taken before a rebuild must
    # give back exactly what it saw
    rng = np.random.default_rng(21)
    n = 300
    ids = np.arange(n)
    pool = random_rows(rng, n, 3000)
    c = ContactTable()
    rows = pool[rng.random(len(pool)) < 0.7]
    c.remap(ids, rows[:, 0], rows[:, 1])
    reused = []
    for step in range(6):
        m = len(c)
        # an evaluation's proposals, committed
        c.set_rows(rng.normal(size=(m, 3)), rng.normal(size=(m, 3)),
                   rng.random(m) < 0.3, rng.random(m) < 0.7, staged=True)
        c.commit()
        saved = c.stash()
        before = {k: getattr(c, k).copy() for k in ("ft", "d0", "slip", "active")}
        rows = pool[rng.random(len(pool)) < 0.7]
        want = reference(c.keys, c.sign, c.ft, c.d0, c.slip, c.active,
                         ids[rows[:, 0]], ids[rows[:, 1]])
        assert want["active"].sum() > 100
        staged = c.h_new_ft
        c.remap(ids, rows[:, 0], rows[:, 1])
        for name in ("ft", "d0", "slip", "active"):
            np.testing.assert_array_equal(getattr(c, name), want[name], err_msg=name)
        # the carried history went into the staged columns (no new memory), and
        # only the touching rows have slots, 1, 2, ... in row order
        reused.append(c.h_ft is staged)
        assert not np.shares_memory(c.h_ft, c.h_new_ft)
        assert int(c.count[0]) == want["active"].sum() + 1
        assert np.array_equal(c.slot[c.slot != 0], np.arange(1, c.count[0]))
        if step == 2:           # a peek that rebuilt and evaluated: put back
            c.h_new_ft[:] = 7.0     # what was stashed (the staged columns reuse
            c.new_slot[:] = 1           # the buffers the committed ones were in)
            c.unstash(saved)
            for k, v in before.items():
                np.testing.assert_array_equal(getattr(c, k), v, err_msg=k)
            c.remap(ids, rows[:, 0], rows[:, 1])
    assert reused[1:] == [True] * 5     # (the first remap grew them)


def _canonical(pairs, key):
    from ase_lsm.kernels.neighbors import canonical_pair_order
    m = len(pairs)
    oi, oj = np.empty(m, np.int64), np.empty(m, np.int64)
    canonical_pair_order(pairs[:, 0].copy(), pairs[:, 1].copy(), m, key,
                         int(key.min()), int(key.max() - key.min() + 1), oi, oj)
    return oi, oj


@pytest.mark.parametrize("seed", range(30))
def test_merged_remap_equals_the_bucketed_one_on_canonical_lists(seed):
    # two pair lists over the same rows, both in the canonical order by key (as
    # NeighborList builds them), rows in either orientation: the merge carries the
    # same history as the row buckets, and refuses lists out of that order
    from ase_lsm.kernels.history import remap_history_merged, remap_history_rows
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 60))
    key = rng.permutation(n).astype(np.int64) * int(rng.integers(1, 4)) + 5
    every = np.array([(i, j) for i in range(n) for j in range(i + 1, n)], np.int64)
    old = every[rng.random(len(every)) < 0.3]
    new = every[rng.random(len(every)) < 0.3]
    if len(old) < 3 or len(new) < 3:
        old, new = every[:3], every[1:4]
    for p in (old, new):
        flip = rng.random(len(p)) < 0.5
        p[flip] = p[flip][:, ::-1]
    oi, oj = _canonical(old, key)
    ni, nj = _canonical(new, key)
    m = len(oi)
    # the old history in slots 1..m, in a shuffled order; an inactive row has slot 0
    act = rng.random(m) < 0.7
    old_slot = np.where(act, rng.permutation(m) + 1, 0).astype(np.uint32)
    ft, d0 = np.zeros((m + 1, 3)), np.zeros((m + 1, 3))
    ft[1:], d0[1:] = rng.normal(size=(m, 3)), rng.normal(size=(m, 3))
    slip = np.r_[False, rng.random(m) < 0.5]
    old = (old_slot, ft, d0, slip)

    def out():
        k = len(ni)
        return (np.full(k, 5, np.uint32), np.array([1, 0]), np.full((k + 1, 3), 7.0),
                np.full((k + 1, 3), 7.0), np.ones(k + 1, bool))
    a, b = out(), out()
    found = remap_history_merged(oi, oj, *old, key, ni, nj, *a)
    assert found == remap_history_rows(oi, oj, *old, n, ni, nj, *b)
    assert found >= 0 and a[1][0] == found + 1
    # the same slots (1, 2, ... in row order, 0 where no history) and columns
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    used = a[0][a[0] != 0]
    assert np.array_equal(used, np.arange(1, found + 1))
    h = found + 1
    for x, y in zip(a[2:], b[2:]):
        assert np.array_equal(x[1:h], y[1:h])
    # out of order (old or new list), or an old row naming no particle: refused
    perm = np.roll(np.arange(m), 1)
    assert remap_history_merged(oi[perm], oj[perm], old_slot[perm], *old[1:], key,
                                ni, nj, *out()) == -1
    perm = np.roll(np.arange(len(ni)), 1)
    assert remap_history_merged(oi, oj, *old, key, ni[perm], nj[perm],
                                *out()) == -1
    gone = oi.copy()
    gone[m // 2] = -1
    assert remap_history_merged(gone, oj, *old, key, ni, nj, *out()) == -1


def test_a_contact_carried_to_several_rows_grows_the_columns(monkeypatch):
    # a particle held twice (a periodic image under MPI): the hashed remap gives the
    # contact (5, 9) to every row naming that pair, more rows than there were
    # contacts; with no spare room the columns must grow, not be written past
    from ase_lsm.state import contacts
    monkeypatch.setattr(contacts, "_ROOM", 1.0)
    monkeypatch.setattr(contacts, "_ROOM_MIN", 0)
    c = ContactTable()
    c.install({"lo": np.array([5]), "hi": np.array([9]), "ft": np.ones((1, 3)),
               "d0": np.full((1, 3), 2.0), "slip": np.array([True])})
    ids = np.array([5, 9, 9, 5, 9])
    pi, pj = np.array([0, 0, 3, 3]), np.array([1, 2, 1, 4])
    c.remap(ids, pi, pj)
    want = reference(np.array([[5, 9]]), np.ones(1), np.ones((1, 3)),
                     np.full((1, 3), 2.0), np.array([True]), np.array([True]),
                     ids[pi], ids[pj])
    assert want["active"].all() and int(c.count[0]) == 5 <= len(c.h_ft)
    for name in ("ft", "d0", "slip", "active", "keys", "sign"):
        np.testing.assert_array_equal(getattr(c, name), want[name], err_msg=name)
