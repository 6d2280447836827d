"""Load balancing (distribute(balance=...)) keeps MPI = serial bit for bit, by global
id, while the slab bounds move (balance_mpi.py, through mpi_helpers.run_mpi_script:
under a timeout)."""
import json

import pytest

from mpi_helpers import run_mpi_script


@pytest.mark.mpi
def test_moving_cuts_keep_two_ranks_equal_to_serial_and_restore_with_the_state():
    line = run_mpi_script("balance_mpi.py", "balance")
    got = json.loads(line.split(" ", 2)[2])
    # the script asserted the equalities; here: the balancing did its work
    assert got["stream"]["counts"] == [450, 450]          # 900 particles, even split
    assert got["stream_rot"]["counts"] == [450, 450]
    assert got["stream"]["cut_x"][0] > 12.0               # followed the flow (from ~10)
    n0, n1 = got["slow_rank"]["counts"]
    assert n0 + n1 == 1000 and n0 < 0.85 * n1             # the slow rank got fewer
    assert got["restore"]["rebalances_after_snapshot"] >= 1
