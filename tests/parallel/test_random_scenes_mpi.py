"""MPI = serial bit for bit on random contact scenes (random_scenes_mpi.py, through
mpi_helpers.run_mpi_script: under a timeout)."""
import json

import pytest

from mpi_helpers import run_mpi_script


@pytest.mark.mpi
def test_random_contact_scenes_on_two_ranks_equal_serial_bit_for_bit():
    line = run_mpi_script("random_scenes_mpi.py", "random_scenes")
    got = json.loads(line.split(" ", 2)[2])
    # every law, 2D and 3D, periodic and open axes among the eight scenes
    assert len(got) == 8
    assert {v["law"] for v in got.values()} == {
        "Repulsion", "Friction", "RotationalFriction", "RotationalHertzMindlin"}
    assert {v["dim"] for v in got.values()} == {2, 3}
    assert any(any(v["pbc"]) for v in got.values())
    assert any(not any(v["pbc"]) for v in got.values())
