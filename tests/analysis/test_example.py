"""examples/fracture_analysis.py runs end to end (smoke size) and draws its PNGs."""
import importlib.util
import os

import pytest


def test_fracture_example_smoke(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("ASE_LSM_SMOKE", "1")
    path = os.path.join(os.path.dirname(__file__), "..", "..", "examples",
                        "fracture_analysis.py")
    spec = importlib.util.spec_from_file_location("fracture_analysis", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.main(["--out", str(tmp_path)])
    out = capsys.readouterr().out
    for name in ("fracture.png", "kinetic_energy.png", "shear_strain.png",
                 "receivers.png", "fracture.h5md", "fracture.xyz", "fracture.ckpt.h5"):
        assert (tmp_path / name).stat().st_size > 1000, name
    # the crack opened, and the onset picks give the P speed (theory 1.061) within 3 %
    assert "47 of 1633 bonds broken" in out
    v = float(out.split("P wave speed from onset picks ")[1].split()[0])
    assert v == pytest.approx(1.061, rel=0.03)
