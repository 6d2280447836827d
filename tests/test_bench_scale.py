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



def test_the_rocks_are_measured_with_their_bonds_and_contacts():
    # the smallest rotating rock (RotationalBond + RotationalFriction, RotationalVerlet)
    r = scale.measure("rock_rot", 1e3, timeout=600)
    assert r["scene"] == "rock_rot" and r["n"] == 1008       # 6 x 6 x 7 FCC cells
    # the bond search finds every touching pair of the lattice (each one bonded)
    assert r["pairs"] == 5126 and r["steps"] == 19841
    for key in ("build", "bond_search", "first_eval", "ns_per_particle_step",
                "traced_bytes_per_particle"):
        assert np.isfinite(r[key]) and r[key] > 0, key
    row = scale.table([r]).splitlines()[-1]
    assert row.startswith("| 3D rock, rotating: RotationalBond + RotationalFriction "
                          "| 1008 |")
