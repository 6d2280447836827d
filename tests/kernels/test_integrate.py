"""The drift kernels measure the half-skin displacement exactly as the calculator's
own test does (``max_displacement2``): same figure, bit for bit, and the step they
take is the one they take without measuring."""
import numpy as np

from ase_lsm.kernels.integrate import NO_REFERENCE, drift, kick_drift
from ase_lsm.kernels.neighbors import max_displacement2


def _state(seed, n=500):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, 20.0, (n, 3))
    p = rng.normal(0.0, 1.0, (n, 3))
    f = rng.normal(0.0, 5.0, (n, 3))
    m = rng.uniform(0.5, 2.0, n)
    ref = x + rng.normal(0.0, 0.05, (n, 3))
    return x, p, f, m, ref


def test_kick_drift_measures_the_displacement_of_max_displacement2():
    for seed in range(5):
        for dim in (2, 3):
            x, p, f, m, ref = _state(seed)
            x0, p0 = x.copy(), p.copy()
            v0, none = kick_drift(x0, p0, f, m, 0.01, dim, NO_REFERENCE)
            v, d2 = kick_drift(x, p, f, m, 0.01, dim, ref)
            assert none == -1.0                 # no reference: nothing measured
            assert np.array_equal(x, x0) and np.array_equal(p, p0) and v == v0
            assert d2 == max_displacement2(x, ref) and d2 > 0.0


def test_drift_measures_fixed_particles_too():
    # a fixed particle does not drift but may sit away from the reference (moved by
    # the user since the rebuild): it counts, as in max_displacement2
    x, p, f, m, ref = _state(7)
    fixed = np.zeros(len(x), dtype=np.bool_)
    fixed[3] = True
    x[3] += 1.0
    x0 = x.copy()
    v0, none = drift(x0, p, m, 0.01, fixed, 3, NO_REFERENCE)
    v, d2 = drift(x, p, m, 0.01, fixed, 3, ref)
    assert none == -1.0 and v == v0 and np.array_equal(x, x0)
    assert d2 == max_displacement2(x, ref)
    assert d2 == np.sum((x[3] - ref[3]) ** 2)   # the fixed one is the farthest
