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


def test_half_turn_series_agrees_with_libm_on_both_sides_of_its_switch():
    # rotate_drift's (cos x, sin x / |w|) of the half angle x = |w| dt / 2: the Taylor
    # series below x = 0.05 must equal libm's values to round-off (a couple of ulp:
    # the first omitted term is below 3e-20 relative), and so must the libm branch
    from ase_lsm.kernels.integrate import half_turn
    dt = 0.01
    for x in np.r_[np.geomspace(1e-9, 0.0499999, 200), 0.05, 0.0500001, 0.3, 1.0]:
        w2 = (2.0 * x / dt) ** 2
        c, s = half_turn(w2, dt)
        wn = np.sqrt(w2)
        assert abs(c - np.cos(x)) <= 4.5e-16
        assert abs(s - np.sin(x) / wn) <= 4.5e-16 * abs(np.sin(x) / wn)
