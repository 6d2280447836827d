"""MPI: the overlapped and the sequential ghost refresh give bitwise the same run,
and that run matches serial, with ranks skipping rebuilds at which they move
nothing (rebuild_paths_mpi.py, through mpi_helpers.run_mpi_script); contact history
travels by rows at migrations (contact_migration_mpi.py)."""
import numpy as np
import pytest

import ase_lsm as lsm
from mpi_helpers import run_mpi_script


@pytest.mark.mpi
def test_rebuild_paths_agree_on_two_ranks():
    run_mpi_script("rebuild_paths_mpi.py", "rebuild_paths")


@pytest.mark.mpi
def test_contacts_travel_by_rows_and_the_run_equals_serial():
    # contact_migration_mpi.py: a sheared stream of touching discs (Friction, and
    # RotationalFriction); the contact tables are never exported and re-installed
    # at a migration, contact rows are received, and the run is the serial one bit
    # for bit by global id
    run_mpi_script("contact_migration_mpi.py", "contact_migration")


@pytest.mark.mpi
def test_a_step_after_loaders_refreshes_the_ghosts_once():
    # loader_steps_mpi.py: a wall moved by a WallMover after every step; the walls'
    # re-evaluation compares no arrays and sends no ghost refresh (it did both);
    # a rebalance due there waits for the next step, and an observer that moves
    # particles while saying it changes only inputs still gets fresh ghosts: both
    # equal serial bit for bit
    run_mpi_script("loader_steps_mpi.py", "loader_steps")


def test_one_rank_general_rebuild_path_is_bitwise_the_serial_run():
    # solo_shortcut = False: a single subdomain migrates and decorates at every
    # half-skin like a rank with neighbours; the default skips those rebuilds
    def make():
        a = lsm.lattice.triangular(16, 12, pbc=True)
        rng = np.random.default_rng(4)
        a.set_momenta(rng.normal(0, 0.05, (len(a), 3)) * [1, 1, 0])
        return a

    def effects():
        return [lsm.effects.ElasticBond(k=1.0, r_cut=1.02), lsm.effects.Repulsion(k=1.0)]

    s = make()
    s.calc = lsm.LatticeSolid(effects())
    lsm.md.LSMVerlet(s, timestep=0.05).run(100)
    for shortcut in (True, False):
        p = lsm.parallel.distribute(make())
        p.calc = lsm.LatticeSolid(effects())
        p.calc.solo_shortcut = shortcut
        lsm.md.LSMVerlet(p, timestep=0.05).run(100)
        assert np.array_equal(p.calc.bonds.break_step, s.calc.bonds.break_step)
        if shortcut:
            assert np.array_equal(p.positions, s.positions)
            assert p.calc.nrebuilds == 2     # the first preparation only (2 decorations)
        else:
            # the pair list is rebuilt at the ghost rebuilds (its order may differ
            # from serial: contact sums to round-off)
            assert np.allclose(p.positions, s.positions, rtol=0, atol=1e-10)
            assert p.calc.nrebuilds > 3 and p.calc.t_decorate > 0


def test_the_migration_test_keeps_the_pair_lists_skin_after_the_radii_grow():
    # Given a one-rank parallel run taking the general rebuild path (as a rank with
    # neighbours), its pair list made with the default skin 0.3 R_min
    a = lsm.lattice.triangular(16, 12, pbc=True)
    a.set_momenta(np.random.default_rng(4).normal(0, 0.05, (len(a), 3)) * [1, 1, 0])
    p = lsm.parallel.distribute(a)
    p.calc = lsm.LatticeSolid([lsm.effects.Repulsion(k=1.0)])
    p.calc.solo_shortcut = False
    dyn = lsm.md.LSMVerlet(p, timestep=0.05)
    dyn.run(20)
    skin = p.calc.nlist.skin
    assert p.calc.skin == skin == 0.3 * 0.5
    # When the radii grow between runs (the calculator prepares again)
    p.arrays["radius"][:] *= 1.1
    dyn.run(20)
    # Then the half-skin test of the migrations still uses the list's skin: a skin
    # recomputed from the new radii (0.3 x 0.55) would let particles move past it
    assert p.calc.nlist.skin == skin and p.calc.skin == skin


def test_a_runtime_moving_rows_must_list_every_kind_it_holds(monkeypatch):
    # (review) a runtime with migrates_rows is not exported at migrations: a block
    # of a kind it does not list would neither travel nor be re-installed, so the
    # full preparation refuses it
    from ase_lsm.effects.friction import FrictionRuntime
    real = FrictionRuntime.state

    def state(self):
        out = real(self)
        out["particle"] = {"id": np.zeros(0, dtype=np.int64), "x": np.zeros(0)}
        return out
    monkeypatch.setattr(FrictionRuntime, "state", state)
    a = lsm.lattice.triangular(8, 8, pbc=True)
    p = lsm.parallel.distribute(a)
    p.calc = lsm.LatticeSolid([lsm.effects.Friction(k_n=1.0, k_s=0.4, mu_s=0.5,
                                                    mu_d=0.4)])
    with pytest.raises(TypeError, match=r"migrates_rows = \('pair',\).*'particle'"):
        p.get_forces()
