"""MPI: with forces-only steps between them, the energies observers read are the
whole system's, as serially (energy_on_demand_mpi.py, through mpi_helpers.run_mpi_script)."""
import pytest

from mpi_helpers import run_mpi_script


@pytest.mark.mpi
def test_energies_read_between_forces_only_steps_are_global():
    run_mpi_script("energy_on_demand_mpi.py", "energy_on_demand")
