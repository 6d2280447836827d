"""The heap setting (ase_lsm/heap.py): ASE's per-step temporaries are reused, not
faulted in anew every step. Counted in page faults (getrusage), never timed."""
import os
import subprocess
import sys

from ase_lsm.heap import USER_SETTINGS

RUN = r"""
import resource
import numpy as np
import ase_lsm as lsm
from ase.md.verlet import VelocityVerlet
atoms = lsm.lattice.triangular(200, 200)      # 40,000 particles: 960 kB per N x 3
atoms.calc = lsm.LatticeSolid([lsm.effects.ElasticBond(k=1.0)])
p = np.random.default_rng(0).normal(0.0, 0.002, (len(atoms), 3))
p[:, 2] = 0.0
atoms.set_momenta(p)
dyn = VelocityVerlet(atoms, timestep=0.1)
dyn.run(5)
f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
dyn.run(20)
print((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0) / 20)
"""


def faults_per_step(**env):
    base = {k: v for k, v in os.environ.items()
            if k not in USER_SETTINGS and k != "ASE_LSM_KEEP_HEAP"}
    out = subprocess.run([sys.executable, "-c", RUN], capture_output=True, text=True,
                         timeout=300, env=dict(base, **env), check=True)
    return float(out.stdout.split()[-1])


def test_plain_ase_steps_fault_in_no_fresh_pages():
    # Given plain ASE VelocityVerlet on a lattice whose N x 3 arrays are above
    # glibc's initial 128 kB mmap threshold, in a fresh process
    # Then its steps take no fresh pages: glibc default gave 1,218 faults per step
    # here (ASE_LSM_KEEP_HEAP=0, measured on this machine), i.e. 5 MB of the
    # step's temporaries given back and taken again every step
    assert faults_per_step() < 20


def test_the_setting_is_left_to_the_user_who_chose():
    # a user's own glibc settings (or the opt-out) leave the heap as it was
    code = "import ase_lsm.heap as h; print(h.keep_step_temporaries())"
    for env in ({"ASE_LSM_KEEP_HEAP": "0"}, {"MALLOC_TRIM_THRESHOLD_": "1000000"}):
        out = subprocess.run([sys.executable, "-c", code], capture_output=True,
                             text=True, timeout=120, env=dict(os.environ, **env),
                             check=True)
        assert out.stdout.split()[-1] == "False"
