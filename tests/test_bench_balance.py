"""bench balance: its scenes and its MPI worker (the figures come from the CLI)."""
import json
import sys

import numpy as np
import pytest

from ase_lsm.bench import balance as bb


def test_half_scene_puts_the_lattice_in_one_half_of_a_periodic_cell():
    atoms, effects, grid = bb.build("half")
    x = atoms.positions[:, 0]
    assert len(atoms) == 65536 and grid == (2, 1, 1)
    assert atoms.pbc.tolist() == [True, False, False]
    # equal slabs of the cell would give one rank every particle
    assert x.max() < 0.5 * atoms.cell[0, 0]


def test_stream_scene_moves_right_without_overlaps():
    atoms, effects, grid = bb.build("stream")
    v = atoms.get_velocities()
    assert len(atoms) == 9000 and grid == (2, 1, 1)
    assert v[:, 0].min() > 0.2 and abs(v[:, 1].mean()) < 0.01
    # unit grid with +-0.05 jitter, radii <= 0.45: no two discs overlap at the start
    # (the nearest are grid neighbours, >= 0.9 apart)
    x = atoms.positions.reshape(60, 150, 3)
    r = atoms.arrays["radius"].reshape(60, 150)
    gaps = []
    # (disc [i, j] against [i + 1, j], [i, j + 1], [i + 1, j + 1], [i + 1, j - 1])
    for sa, sb in (((slice(0, 59), slice(None)), (slice(1, 60), slice(None))),
                   ((slice(None), slice(0, 149)), (slice(None), slice(1, 150))),
                   ((slice(0, 59), slice(0, 149)), (slice(1, 60), slice(1, 150))),
                   ((slice(0, 59), slice(1, 150)), (slice(1, 60), slice(0, 149)))):
        gaps.append((np.linalg.norm(x[sa] - x[sb], axis=2) - r[sa] - r[sb]).min())
    assert min(gaps) >= 0.0 and r.max() <= 0.45


@pytest.mark.mpi
def test_worker_reports_every_particle_and_its_rebalances():
    from mpi_helpers import mpi_env, run_mpi
    code = ("from ase_lsm.bench.balance import _worker; "
            "_worker('stream', 60, 'count')")
    p = run_mpi([sys.executable, "-c", code], n=2, timeout=300, env=mpi_env(False))
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("BALANCERESULT ")]
    assert p.returncode == 0 and len(lines) == 1, (p.stdout[-2000:], p.stderr[-3000:])
    r = json.loads(lines[0].split(" ", 1)[1])
    assert sum(r["per_rank"]) == 9000 and r["wall"] > 0
    assert len(r["cpu"]) == 2 and min(r["cpu"]) > 0     # (CPU seconds per rank)
    # 20 warm-up + 60 steps: one rebalance due at the 50th evaluation at most
    assert r["rebalances"] in (0, 1)


def test_table_rows_give_the_mode_its_ratio_and_the_split():
    rows = [dict(scene="half", n=65536, steps=500, mode=m, wall=w, walls=[w],
                 rel=w / 1.6, per_rank=pr, rebalances=k, imbalance=im)
            for m, w, pr, k, im in (("none", 1.6, [65536, 0], 0, 9.0),
                                    ("count", 0.65, [32768, 32768], 1, 1.04))]
    t = bb.table(rows).splitlines()
    assert len(t) == 4 and t[0].startswith("| scene | N | steps | balance")
    assert "| count | 0.650 | 0.65 | 0.41 | 32768 + 32768 | 1 | 1.04 |" in t[3]
    # without --one-core the ranks' CPU seconds say nothing (busy-waiting ranks)
    rows[1]["imbalance"] = None
    assert bb.table(rows).splitlines()[3].endswith("| 32768 + 32768 | 1 | - |")


def test_gouge_scene_touches_on_its_left_half_only():
    atoms, effects, grid = bb.build("gouge")
    x = atoms.positions
    r = atoms.arrays["radius"]
    assert len(atoms) == 20000 and grid == (2, 1, 1)
    left = x[:, 0] < 100.0
    assert left.sum() == 10000
    # unit grid: each left disc (0.52) overlaps its grid neighbours by 0.04, the
    # right ones (0.45) stay 0.1 apart, and a left disc and a right one 0.03
    assert set(r[left]) == {0.52} and set(r[~left]) == {0.45}
    assert np.abs(x[:, :2] - np.round(x[:, :2] - 0.5) - 0.5).max() == 0.0
