"""MPI: a scattered sample is reported once, by rank 0 (order_warning_mpi.py, through
mpi_helpers.run_mpi_script)."""
import pytest

from mpi_helpers import run_mpi_script


@pytest.mark.mpi
def test_rank_0_alone_warns_of_a_scattered_sample():
    run_mpi_script("order_warning_mpi.py", "order_warning")
