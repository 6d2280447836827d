"""``python -m ase_lsm.bench order`` compares the same particles in two orders
(figures are not asserted: they are the benchmark's to print)."""
import argparse

import numpy as np

from ase_lsm.bench import order


def test_the_two_samples_are_one_packing_in_two_orders():
    s = order.samples(8.0)
    (xi, ri), (xs, rs) = s["insertion"], s["spatial"]
    assert len(ri) > 100
    p = np.lexsort(xi.T)
    q = np.lexsort(xs.T)
    assert np.array_equal(xi[p], xs[q]) and np.array_equal(ri[p], rs[q])
    assert not np.array_equal(xi, xs)
    assert xi[:, 2].min() >= order.POLY_R[1]        # lifted off the floor


def test_the_command_prints_both_orders_per_scene(capsys):
    order.run(argparse.Namespace(sizes=[8], scenes=["poly", "poly_rot"], steps=3,
                                 rounds=2, out=None))
    out = capsys.readouterr().out
    assert out.count("round 2/2: insertion ") == 2
    assert "| poly | 8 | " in out and "| poly_rot | 8 | " in out
