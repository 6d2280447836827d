"""Blow-up detection: a run that goes unstable stops with a clear message and leaves its
last good state in the Atoms and on disk (resumable), never overwriting a file."""
import os

import numpy as np
import pytest

import ase_lsm as lsm
from ase_lsm.io import read_checkpoint
from ase_lsm.stability import exact_critical_timestep


def thermal(n=8):
    atoms = lsm.lattice.triangular(n, n, pbc=True)
    atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)])
    rng = np.random.default_rng(0)
    p = rng.normal(0, 0.01, (len(atoms), 3))
    p[:, 2] = 0
    atoms.set_momenta(p - p.mean(axis=0))
    return atoms


def test_unstable_time_step_is_caught_and_last_good_state_saved(tmp_path):
    atoms = thermal()
    dt = 1.05 * exact_critical_timestep(atoms)      # above the exact limit: grows
    e0 = atoms.get_potential_energy() + atoms.get_kinetic_energy()
    rescue = tmp_path / "rescue.h5"
    rescue.write_bytes(b"a file of the user's")     # must not be overwritten
    dyn = lsm.md.LSMVerlet(atoms, timestep=dt, allow_unstable_dt=True,
                           rescue=str(rescue))
    # the unstable mode trips the per-step displacement guard or the energy check,
    # whichever first (measured: displacement, at step 11)
    with pytest.raises(lsm.LSMError, match=r"unstable at step \d+: .*(moves|energy)"):
        dyn.run(5000)
    assert rescue.read_bytes() == b"a file of the user's"
    saved = tmp_path / "rescue.1.h5"
    assert saved.exists()
    # the Atoms hold the last good state: energy still near the start (the growth
    # check trips at 1x the energy scale; the snapshot before it is within that)
    e = atoms.get_potential_energy() + atoms.get_kinetic_energy()
    assert np.isfinite(e) and e < 3 * e0
    r = read_checkpoint(str(saved))
    assert r.atoms.calc.nsteps == atoms.calc.nsteps
    assert np.array_equal(r.atoms.positions, atoms.positions)
    # it resumes with a stable time step
    lsm.md.LSMVerlet(r.atoms, timestep=0.1, rescue=str(tmp_path / "x.h5")).run(50)


def test_particle_moving_too_far_per_step_is_refused(tmp_path):
    atoms = lsm.lattice.make_particles([[0, 0, 0], [5, 0, 0]], 0.5, 1.0)
    atoms.calc = lsm.LatticeSolid([lsm.effects.Repulsion(k=1.0)])
    atoms.set_momenta([[30.0, 0, 0], [0, 0, 0]])    # 30 * 0.05 = 1.5 > 0.5 R
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.05, rescue=str(tmp_path / "r.h5"))
    with pytest.raises(lsm.LSMError, match=r"particle 0 \(global id\) moves 3 x its "
                                           r"radius"):
        dyn.run(10)


def test_stable_run_passes_every_check_and_writes_nothing(tmp_path):
    atoms = thermal()
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.1, rescue=str(tmp_path / "r.h5"))
    dyn.run(200)
    # one check at construction, then every 10 steps (run() only re-bases)
    assert dyn.guard.checks == 21 and dyn.guard.good is not None
    assert not os.listdir(tmp_path)


def test_observer_driven_source_is_not_mistaken_for_blow_up(tmp_path):
    # the paper's wave test injects energy by moving the source particle: the guard
    # re-bases after observer moves instead of calling it an instability
    from ase_lsm.verification import wave_test
    r = wave_test(n=32, t_end=10.0, dyn_kwargs={"rescue": str(tmp_path / "r.h5")})
    assert r["ux"].max() > 0
    assert not os.listdir(tmp_path)
