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
    # gouge, 800 discs in 40 columns of 20 (touching left half: 4 contacts and 4
    # pair-list entries each; right half: 4 entries, no contact): "count" splits
    # them evenly, "work" at equal work, which the model's costs
    # (ParallelLatticeSolid.particle_ns 20, pair_ns 16, FrictionRuntime.touch_ns 38)
    # put at 20 + 4 x 16 / 2 + 4 x 38 / 2 = 128 ns per touching disc against 52:
    # half the work, (20 x 128 + 20 x 52) / 2 = 1800, is 14.1 columns, 281 discs
    assert got["gouge_count"]["counts"] == [400, 400], got
    n0, n1 = got["gouge_work"]["counts"]
    assert n0 + n1 == 800 and 260 <= n0 <= 300, got
    assert got["gouge_work"]["rebalances"] >= 1
    # the count run's checkpoint, resumed under "work" for 10 steps: balanced by
    # work already (the first check 5 evaluations after the load)
    n0, n1 = got["gouge_resumed"]["counts"]
    assert n0 + n1 == 800 and 260 <= n0 <= 300, got


@pytest.mark.mpi
def test_three_slabs_along_one_axis_move_and_stay_equal_to_serial():
    # 3 ranks on 2 cores: MPICH's heavy yield (ranks share a core)
    import os
    import sys
    from mpi_helpers import ROOT, mpi_env, run_mpi
    here = os.path.join(ROOT, "tests", "parallel")
    p = run_mpi([sys.executable, os.path.join(here, "balance_mpi.py")], n=3,
                timeout=300, env=mpi_env(True))
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT balance3")]
    assert p.returncode == 0 and len(lines) == 1, (p.stdout[-2000:], p.stderr[-3000:])
    got = json.loads(lines[0].split(" ", 2)[2])
    for name in ("stream", "stream_rot"):
        # 900 discs streaming right: the cuts followed them to an even split
        assert got[name]["counts"] == [300, 300, 300], got
        assert got[name]["rebalances"] >= 3, got


@pytest.mark.mpi
def test_uneven_starts_balance_at_the_first_evaluation_and_equal_serial():
    # RotationalBond frames, BondedWall holds and damping, half a periodic cell
    # each: equivalence.compare asserts everything against serial (its RESULT lines)
    line = run_mpi_script("uneven_start_mpi.py", "uneven ")
    got = json.loads(line.split(" ", 2)[2])
    for name, n in (("uneven_rot", 512), ("uneven_pull", 256), ("uneven_damping", 512)):
        # the cut moved before the first step (equal slabs: nearly all on rank 0)
        assert got[name]["rebalances"] >= 1, got
        assert sum(got[name]["counts"]) == n and min(got[name]["counts"]) > 0.4 * n
