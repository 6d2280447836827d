"""docs/extending.md's user-defined contact law runs as documented: serially and on
two MPI ranks, unchanged, with a checkpoint restart that continues the run."""
import os
import re
import subprocess
import sys

import pytest

from mpi_helpers import run_mpi

DOC = os.path.join(os.path.dirname(__file__), "..", "docs", "extending.md")


def script(tmp_path):
    text = open(DOC).read()
    code = text.split("```python\n", 1)[1].split("```", 1)[0]
    path = tmp_path / "user_law.py"
    path.write_text(code)
    return path


def energy(out):
    return float(re.search(r"potential energy after 200 steps: (\S+)", out).group(1))


def test_user_law_runs_serially_and_restarts_bit_for_bit(tmp_path):
    p = subprocess.run([sys.executable, str(script(tmp_path)), str(tmp_path)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "deviates from the straight run by 0\n" in p.stdout
    # the grains settle onto the floor: potential energy of overlaps and gravity
    assert 0 < energy(p.stdout)


@pytest.mark.mpi
def test_user_law_runs_unchanged_on_two_ranks(tmp_path):
    path = script(tmp_path)
    serial = subprocess.run([sys.executable, str(path), str(tmp_path)],
                            capture_output=True, text=True, timeout=300)
    p = run_mpi([sys.executable, path, tmp_path], n=2, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    # the same physics on two ranks (sums in another order: round-off only)
    assert abs(energy(p.stdout) - energy(serial.stdout)) < 1e-9 * energy(serial.stdout)
