"""Run under mpiexec -n 2 by test_random_scenes_mpi.py.

Random contact scenes (polydisperse spheres or discs at random positions, each axis
periodic or not; Repulsion, Friction, RotationalFriction or RotationalHertzMindlin,
gravity, a floor wall where y is open), each run serially and distributed from the
same start: after 80 steps every particle's positions, momenta (and orientations and
angular velocities) must equal the serial run's bit for bit, by global id. The pair
lists sum contacts in the canonical order by id on every rank and serially, so
nothing but the decomposition differs; a rounding difference anywhere would show.
"""
import json
import sys

import numpy as np

import ase_lsm as lsm
from ase_lsm.parallel import distribute, world

LAWS = ("Repulsion", "Friction", "RotationalFriction", "RotationalHertzMindlin")


def scene(seed):
    rng = np.random.default_rng(seed)
    dim = 3 if seed % 2 == 0 else 2
    pbc = rng.random(3) < 0.5
    if dim == 2:
        pbc[2] = False
    law = LAWS[seed % len(LAWS)]
    n = 300
    box = np.array([14.0, 12.0, 10.0 if dim == 3 else 1.0])
    x = rng.random((n, 3)) * box
    if dim == 2:
        x[:, 2] = 0.0
    atoms = lsm.lattice.make_particles(x, rng.uniform(0.3, 0.6, n), 1.0, cell=box,
                                       pbc=tuple(bool(b) for b in pbc))
    if dim == 2:
        atoms.info["lsm_dim"] = 2
    p = rng.normal(0.0, 0.05, (n, 3))
    if dim == 2:
        p[:, 2] = 0.0
    atoms.set_momenta(p)
    rot = law.startswith("Rotational")
    if rot:
        lsm.lattice.add_rotation(atoms)
        w = rng.normal(0.0, 0.5, (n, 3))
        if dim == 2:
            w[:, :2] = 0.0
        atoms.arrays["lsm_omega"][:] = w
    return atoms, law, rot, bool(pbc[1])


def effects(law, periodic_y):
    eff = {"Repulsion": lambda: lsm.effects.Repulsion(k=1.0),
           "Friction": lambda: lsm.effects.Friction(k_n=1.0, k_s=0.4, mu_s=0.5,
                                                    mu_d=0.4),
           "RotationalFriction": lambda: lsm.effects.RotationalFriction(
               k_n=1.0, k_s=0.4, mu_s=0.5, mu_d=0.4),
           "RotationalHertzMindlin": lambda: lsm.effects.RotationalHertzMindlin(
               E=20.0, nu=0.25, mu_s=0.5, mu_d=0.4)}[law]()
    out = [eff, lsm.effects.Gravity(g=(0.0, -0.01, 0.0))]
    if not periodic_y:
        out.append(lsm.effects.ElasticWall(label="floor", origin=(0, 0, 0),
                                           normal=(0, 1, 0), k=5.0))
    return out


def run(seed, parallel):
    atoms, law, rot, per_y = scene(seed)
    if parallel:
        atoms = distribute(atoms)
    atoms.calc = lsm.LatticeSolid(effects(law, per_y))
    cls = lsm.md.RotationalVerlet if rot else lsm.md.LSMVerlet
    cls(atoms, timestep=0.05).run(80)
    return atoms, law


comm = world()
seeds = [int(s) for s in sys.argv[1:]] or [0, 1, 2, 3, 4, 5, 6, 7]
out = {}
for seed in seeds:
    s, law = run(seed, False)
    a, _ = run(seed, True)
    ids = a.arrays["lsm_id"]
    names = ["positions", "momenta"] + (["lsm_quat", "lsm_omega"]
                                        if "lsm_quat" in s.arrays else [])
    same = all(np.array_equal(a.arrays[k], s.arrays[k][ids]) for k in names)
    worst = max((float(np.abs(a.arrays[k] - s.arrays[k][ids]).max())
                 for k in names), default=0.0) if len(ids) else 0.0
    alls = comm.allgather((same, worst, len(ids), int(a.calc.nrebuilds)))
    if comm.Get_rank() == 0:
        assert all(x[0] for x in alls), f"seed {seed} ({law}): differs by " \
            f"{max(x[1] for x in alls):.3g} from serial"
        assert sum(x[2] for x in alls) == len(s), "particles lost"
        assert min(x[3] for x in alls) > 1, "the scene must rebuild (migrate)"
        out[seed] = {"law": law, "dim": int(s.info.get("lsm_dim", 3)),
                     "pbc": [bool(b) for b in s.pbc], "rebuilds": alls[0][3]}
if comm.Get_rank() == 0:
    print("RESULT random_scenes " + json.dumps(out), flush=True)
