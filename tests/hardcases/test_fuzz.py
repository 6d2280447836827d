"""Fuzz the public entry points: any input either works (finite results) or raises one of
the documented errors (ValueError, TypeError, LSMError) before doing work."""
import warnings

import numpy as np
from hypothesis import given, settings, HealthCheck, strategies as st

import ase_lsm as lsm

DOCUMENTED = (ValueError, TypeError, lsm.LSMError)
floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
finite = st.floats(-10, 10, allow_nan=False)


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(k=floats, r_cut=st.one_of(st.none(), floats), krep=floats)
def test_effect_parameters(k, r_cut, krep):
    try:
        eff = [lsm.effects.ElasticBond(k=k, r_cut=r_cut), lsm.effects.Repulsion(k=krep)]
    except DOCUMENTED:
        return
    assert eff[0].k > 0 and np.isfinite(eff[0].k)
    assert eff[0].r_cut is None or eff[0].r_cut >= 1


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(pos=st.lists(st.tuples(finite, finite, st.one_of(finite, floats)), min_size=1,
                    max_size=12),
       radius=st.lists(floats, min_size=1, max_size=12),
       mass=st.lists(floats, min_size=1, max_size=12),
       use_bonds=st.booleans())
def test_calculator_on_arbitrary_particles(pos, radius, mass, use_bonds):
    n = len(pos)
    radius = (radius * n)[:n]
    mass = (mass * n)[:n]
    try:
        atoms = lsm.lattice.make_particles(np.array(pos, float), radius, mass)
    except DOCUMENTED:
        return
    eff = [lsm.effects.Repulsion(k=1.0)]
    if use_bonds:
        eff.insert(0, lsm.effects.ElasticBond(k=1.0, r_cut=1.1))
    atoms.calc = lsm.LatticeSolid(eff)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # huge-overlap warning
        try:
            f = atoms.get_forces()
            e = atoms.get_potential_energy()
        except DOCUMENTED:
            return
    assert np.all(np.isfinite(f)) and np.isfinite(e)


@settings(max_examples=40, deadline=None)
@given(bonds=st.lists(st.tuples(st.integers(-3, 8), st.integers(-3, 8)), max_size=6))
def test_explicit_bond_tables(bonds):
    atoms = lsm.lattice.triangular(3, 2)
    try:
        atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)],
                                      bonds=np.array(bonds, dtype=int).reshape(-1, 2))
        f = atoms.get_forces()
    except DOCUMENTED:
        return
    assert np.all(np.isfinite(f))
