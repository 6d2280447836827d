"""calc.peek on 2 ranks (peek_mpi.py, through mpi_helpers.run_mpi_script: under a
timeout): no trace, and a clear refusal where a peek would have to migrate."""
import pytest

from mpi_helpers import run_mpi_script


@pytest.mark.mpi
def test_peeks_leave_no_trace_and_one_that_needs_a_migration_is_refused():
    line = run_mpi_script("peek_mpi.py", "peek")
    assert "calc.peek under MPI" in line
