"""The drift kernels measure the half-skin displacement exactly as the calculator's
own test does (``max_displacement2``): same figure, bit for bit, and the step they
take is the one they take without measuring."""
import pytest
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


@pytest.mark.parametrize("n", [0, 1, 63, 64, 65, 1000])
@pytest.mark.parametrize("scale", [0.0, 0.5, 5.0, 60.0])
def test_blocked_turn_is_the_row_turn_bit_for_bit(n, scale):
    # turn_all (blocks of small turns through the vectorized Taylor branch, other
    # blocks row by row) against rotate_drift (row by row, no clamp): equal bits,
    # with particles at rest (q untouched), a NaN spin and a large turn in the mix
    from ase_lsm.kernels.integrate import TURN_BLOCK, rotate_drift, turn_all
    rng = np.random.default_rng(n + int(10 * scale))
    q = rng.normal(size=(n, 4))
    if n:
        q /= np.linalg.norm(q, axis=1)[:, None]
    w = rng.normal(0.0, scale, (n, 3))
    w[::7] = 0.0
    if n > 70:
        w[3] = [np.nan, 0.0, 0.0]
        w[TURN_BLOCK + 5] = [40.0, 0.0, 0.0]      # one large turn: its block by rows
    a, b = q.copy(), q.copy()
    for _ in range(3):
        rotate_drift(a, w, 0.002, np.zeros(0, dtype=np.bool_))
        turn_all(b, w, 0.002)
    assert np.array_equal(a, b, equal_nan=True)
    rest = np.all(w == 0.0, axis=1)
    assert np.array_equal(b[rest], q[rest])        # at rest: q exactly as it was
    if scale > 0 and n > 1:
        assert not np.array_equal(b[~rest], q[~rest])     # the others turned


def test_damped_kick_with_viscous_factor_is_the_two_loops_bit_for_bit():
    from ase_lsm.kernels.integrate import damped_kick, damped_kick_viscous
    from ase_lsm.kernels.particle_loop import viscous_damping
    rng = np.random.default_rng(21)
    n = 500
    f = rng.normal(size=(n, 3))
    m = rng.uniform(0.5, 2.0, n)
    damped = rng.random(n) < 0.5
    fixed = rng.random(n) < 0.1
    visc = (rng.random(n) < 0.6) & ~fixed
    for dim in (2, 3):
        p0 = rng.normal(size=(n, 3))
        p0[::7] = 0.0
        a, b = p0.copy(), p0.copy()
        e_kick, ok = damped_kick(a, f, m, 0.05, 0.3, damped, fixed, dim)
        e_visc = viscous_damping(a, m, visc, np.exp(-0.02 * 0.1))
        e_kick2, ok2, e_visc2 = damped_kick_viscous(b, f, m, 0.05, 0.3, damped, fixed,
                                                    dim, visc, np.exp(-0.02 * 0.1))
        assert np.array_equal(a, b) and ok == ok2
        assert e_kick == e_kick2 and e_visc == e_visc2 and e_visc > 0.0


@pytest.mark.parametrize("n", [0, 1, 255, 256, 257, 1000, 4097])
def test_same_values_finds_any_difference_and_nan(n):
    # blocks of 256 counted without a branch, then the tail: a difference (or a NaN,
    # never equal to itself) anywhere, in a full block or the tail, is found
    from ase_lsm.kernels.integrate import same_values
    rng = np.random.default_rng(n)
    a = rng.random(n)
    assert same_values(a, a.copy())
    assert not same_values(a, a[:-1].copy()) or n == 0
    for k in sorted({0, n // 2, max(n - 1, 0), min(255, max(n - 1, 0))}):
        if n == 0:
            break
        for bad in (a[k] + 1.0, np.nan):
            b = a.copy()
            b[k] = bad
            assert not same_values(a, b)
        c = a.copy()
        c[k] = np.nan
        assert not same_values(c, c.copy())
    ids = np.arange(n)
    assert same_values(ids, ids.copy())
