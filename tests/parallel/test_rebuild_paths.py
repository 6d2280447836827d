"""The fast paths of a rebuild give what the plain ones gave (no MPI needed).

* ``BondTable.localize`` through a position-of-id table (dense id ranges: a rank's
  own and ghost ids) = the sort + search path, errors included;
* ``state.rows.update`` (incremental merge of migrated rows into a sorted block) =
  ``merge`` of all blocks then the held filter; ``state.rows.extend`` (contact
  blocks, any order) = ``merge`` up to the order of the rows; ``id_mask`` /
  ``touching`` = ``np.isin``;
* ``Decomposition.export_lists`` (distances only for rows near a face) = every row
  tested against every neighbour box.
"""
import numpy as np
import pytest

from ase_lsm.parallel.decomposition import Decomposition
from ase_lsm.state import rows as keyed
from ase_lsm.state.bonds import BondTable


def _localize(t, ids, allow_missing, dense):
    orig = BondTable._dense_span
    try:
        if not dense:
            BondTable._dense_span = lambda self, ids: False
        t.localize(ids, allow_missing=allow_missing, force=True)
        return t.i.copy(), t.j.copy()
    except ValueError as err:
        return str(err).split(":")[0]
    finally:
        BondTable._dense_span = orig


def test_dense_localize_equals_the_sorted_path():
    rng = np.random.default_rng(0)
    dense_used = 0
    for trial in range(300):
        n = int(rng.integers(1, 300))
        ids = rng.choice(int(rng.integers(n, 5 * n + 10)), n, replace=False) \
            + int(rng.integers(0, 50))
        m = int(rng.integers(0, 400))
        ii, jj = rng.choice(ids, m), rng.choice(ids, m)
        if trial % 3 == 0 and m:          # far ends absent (other rank)
            jj[: m // 4] = rng.integers(0, 10 * n, m // 4)
        if trial % 7 == 0 and n > 3:      # duplicate ids: both paths refuse
            ids[1] = ids[2]
        keep = ii != jj
        t = BondTable(ii[keep], jj[keep], 1.0, 1.0, 2.0)
        am = rng.random(len(t)) < 0.5 if trial % 2 else None
        a = _localize(t, ids, am, True)
        b = _localize(t, ids, am, False)
        dense_used += t._dense_span(ids)
        if isinstance(a, str) or isinstance(b, str):
            assert a == b
        else:
            assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert dense_used > 250


def _block(rng, ids, m, extra=True):
    lo = rng.choice(ids, m)
    hi = rng.choice(ids, m)
    lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
    ok = lo != hi
    blk = {"id_i": lo[ok], "id_j": hi[ok]}
    o = np.lexsort((blk["id_j"], blk["id_i"]))
    blk = {k: v[o] for k, v in blk.items()}
    n = len(blk["id_i"])
    if extra:
        blk["r0"] = rng.random(n)
        blk["frame"] = rng.random((n, 2, 3))
        blk["intact"] = rng.random(n) < 0.8
    return blk


@pytest.mark.parametrize("sorted_base", [True, False])
def test_incremental_update_equals_merge_then_held(sorted_base):
    rng = np.random.default_rng(1)
    for trial in range(200):
        ids = np.arange(int(rng.integers(5, 200))) * int(rng.integers(1, 4))
        base = keyed.merge("bond", [_block(rng, ids, int(rng.integers(0, 300)))])
        if not sorted_base and keyed.nrows(base) > 2:
            base = keyed.take(base, rng.permutation(keyed.nrows(base)))
        recv = [_block(rng, ids, int(rng.integers(0, 20))) for _ in range(2)]
        # duplicates of base rows among the received (boundary bonds)
        if keyed.nrows(base):
            recv.append(keyed.take(base, rng.choice(keyed.nrows(base), 3)))
        mine = rng.choice(ids, max(1, len(ids) // 2), replace=False)
        mine_all = np.union1d(mine, np.concatenate([np.concatenate([r["id_i"],
                                                                   r["id_j"]])
                                                    for r in recv]))
        old = keyed.merge("bond", [base] + recv)
        old = keyed.take(old, np.flatnonzero(keyed.touching("bond", old, mine_all)))
        drop = ~keyed.touching("bond", base, mine_all)
        new = keyed.update("bond", base, recv, drop)
        assert sorted(new) == sorted(old)
        for k in old:
            assert new[k].dtype == old[k].dtype
            assert np.array_equal(new[k], old[k]), (trial, k)


def test_extend_equals_merge_up_to_row_order():
    # the migration path of contact blocks: the base rows in their order, then the
    # received rows with a new key (first seen wins, as merge); sorted by key it is
    # merge's block, row for row
    rng = np.random.default_rng(4)
    for trial in range(200):
        ids = np.arange(int(rng.integers(5, 200))) * int(rng.integers(1, 4))
        base = keyed.merge("bond", [_block(rng, ids, int(rng.integers(0, 300)), True)])
        if keyed.nrows(base) > 2:
            base = keyed.take(base, rng.permutation(keyed.nrows(base)))
        recv = [_block(rng, ids, int(rng.integers(0, 20)), True) for _ in range(2)]
        if keyed.nrows(base):
            recv.append(keyed.take(base, rng.choice(keyed.nrows(base), 3)))
        blocks = [{"lo": b["id_i"], "hi": b["id_j"], "r0": b["r0"]}
                  for b in [base] + recv]
        new = keyed.extend("pair", blocks[0], blocks[1:])
        nb = keyed.nrows(blocks[0])
        for k in blocks[0]:
            assert np.array_equal(new[k][:nb], blocks[0][k]), (trial, k)
        old = keyed.merge("pair", blocks)
        o = np.lexsort((new["hi"], new["lo"]))
        for k in old:
            assert np.array_equal(new[k][o], old[k]), (trial, k)


def test_update_without_changes_returns_the_block():
    base = {"id_i": np.array([0, 1]), "id_j": np.array([1, 2])}
    assert keyed.update("bond", base, [], np.zeros(2, bool)) is base


def test_id_mask_and_touching_equal_isin():
    rng = np.random.default_rng(2)
    for span in (50, 10**12):
        v = rng.integers(0, span, 1000)
        ids = rng.choice(v, 30)
        assert np.array_equal(keyed.id_mask(ids, v), np.isin(v, ids))
        blk = {"lo": v, "hi": rng.integers(0, span, 1000)}
        assert np.array_equal(keyed.touching("pair", blk, ids),
                              np.isin(blk["lo"], ids) | np.isin(blk["hi"], ids))
    assert keyed.id_mask([], [1, 2]).tolist() == [False, False]


@pytest.mark.parametrize("grid,per", [((2, 1, 1), (True, True, False)),
                                      ((3, 3, 1), (True, True, False)),
                                      ((2, 2, 2), (False, True, False)),
                                      ((4, 1, 1), (False, False, False))])
def test_export_lists_equal_the_full_distance_test(grid, per):
    rng = np.random.default_rng(3)
    lo, hi = np.zeros(3), np.array([20.0, 18.0, 16.0])
    size = int(np.prod(grid))
    x = rng.uniform(-1.5, 21.5, (3000, 3))      # some outside the box (drift)
    for rank in range(size):
        dom = Decomposition(grid, lo, hi, per, rank)
        for halo in (0.7, 2.5):
            xw = dom.wrap(x)
            full = {q: np.flatnonzero(dom.distance2_to(q, xw) < halo * halo)
                    for q in dom.neighbours}
            fast = dom.export_lists(x, halo)
            assert fast.keys() == full.keys()
            for q in full:
                assert np.array_equal(fast[q], full[q])


@pytest.mark.parametrize("grid,per", [((2, 1, 1), (True, True, False)),
                                      ((3, 2, 1), (True, False, False)),
                                      ((2, 2, 2), (False, True, True))])
def test_owner_equals_the_wrapped_grid_formula(grid, per):
    rng = np.random.default_rng(4)
    lo, hi = np.zeros(3), np.array([20.0, 18.0, 16.0])
    dom = Decomposition(grid, lo, hi, per, 0)
    x = rng.uniform(-25, 45, (5000, 3))
    x[:10] = [0.0, 18.0, 16.0]                   # on the cell edges
    x[10:13] = [[np.nan, 1.0, 1.0], [1.0, np.inf, 1.0], [1.0, 1.0, -np.inf]]
    with np.errstate(invalid="ignore"):
        xw = dom.wrap(x)
        c = np.floor((xw - dom.lo) / dom.width)
    c[~np.isfinite(c)] = 0                       # (a blown-up run: slab 0)
    c = c.astype(np.int64)
    np.clip(c, 0, dom.grid - 1, out=c)
    g = dom.grid
    ref = (c[:, 0] * g[1] + c[:, 1]) * g[2] + c[:, 2]
    assert np.array_equal(dom.owner(x), ref)
