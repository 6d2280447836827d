"""``python -m ase_lsm.bench scale``: one size of a scene measured in its own process
(the figures themselves are the benchmark's, not asserted here)."""
import numpy as np

from ase_lsm.bench import scale


def test_a_contact_scene_is_measured_in_a_fresh_process():
    # the smallest grains scene: 10^3 spheres on the grid, ~2e7 particle-steps
    r = scale.measure("grains", 1e3, timeout=600)
    assert r["scene"] == "grains" and r["n"] == 1000
    assert r["steps"] == 20000 and "bond_search" not in r
    for key in ("build", "first_eval", "ns_per_particle_step",
                "traced_bytes_per_particle"):
        assert np.isfinite(r[key]) and r[key] > 0, key
    row = scale.table([r]).splitlines()[-1]
    assert row.startswith("| 3D grains, Friction (contacts) | 1000 |")
    assert "| - |" in row          # no bond search in a contact scene

