"""The examples' smoke modes run and give the physics they advertise (numbers)."""
import importlib.util
import os

import pytest

HERE = os.path.dirname(__file__)


def load(name):
    path = os.path.join(HERE, "..", "..", "examples", f"{name}.py")
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_uniaxial_compression_regular_lattice_modulus_and_failure(tmp_path):
    mod = load("uniaxial_compression")
    r = mod.run("regular", 2, smoke=True, out=str(tmp_path / "c.png"), quiet=True)
    # 2D triangular lattice theory E = 2k/sqrt(3) = 1.1547 (lsm-physics.md 4.1);
    # measured 1.031 in smoke mode (12 x 24 sample: free edges and wall springs in
    # series make it softer), 1.077 for the full 20 x 40 sample
    assert r["E"] == pytest.approx(r["theory"]["E"], rel=0.15)
    assert r["E"] < r["theory"]["E"]
    # it fails: a peak, then broken bonds (measured peak at strain 0.020, 29% broken)
    assert 0.01 < r["strain_at_peak"] < 0.03
    assert r["broken_fraction"] > 0.1
    assert os.path.getsize(tmp_path / "c.png") > 10_000


def test_gouge_shear_friction_and_energy_budget(tmp_path):
    mod = load("gouge_shear")
    r = mod.run(smoke=True, out=str(tmp_path / "g.png"), quiet=True)
    # grain mu_p = 0.3: Latham, Abe & Mora (2005) report E[mu] ~ 0.6 for
    # non-rotational 2D gouge; measured 0.52 (smoke) and 0.56 (full run)
    assert 0.4 < r["mu_mean"] < 0.75
    assert r["events"] >= 3                    # stick-slip: measured 10 drops > 0.1
    b, b0 = r["budget"], r["budget_start"]
    work = b["wall_work"] - b0["wall_work"]
    assert work > 0.1
    assert abs(b["total"] - b0["total"]) < 1e-3 * work   # measured 1.8e-4 x work
