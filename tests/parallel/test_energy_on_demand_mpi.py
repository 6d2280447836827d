"""MPI: with forces-only steps between them, the energies observers read are the
whole system's, as serially (energy_on_demand_mpi.py, through mpi_helpers.run_mpi)."""
import os
import subprocess
import sys

import pytest

from mpi_helpers import ROOT, mpi_env, run_mpi

HERE = os.path.dirname(os.path.abspath(__file__))


@pytest.mark.mpi
def test_energies_read_between_forces_only_steps_are_global():
    subprocess.run([sys.executable, os.path.join(HERE, "equivalence.py"), "warm"],
                   capture_output=True, text=True, env=mpi_env(False), cwd=ROOT,
                   timeout=300, check=True)
    p = run_mpi([sys.executable, os.path.join(HERE, "energy_on_demand_mpi.py")], n=2,
                timeout=200, env=mpi_env(False))
    lines = [ln for ln in p.stdout.splitlines()
             if ln.startswith("RESULT energy_on_demand")]
    assert p.returncode == 0 and len(lines) == 1, (
        f"rc={p.returncode}\n{p.stdout[-2000:]}\n{p.stderr[-4000:]}")
