"""H5MD trajectory frames back as ``ase.Atoms`` (for ASE tools and ``ase gui``)."""
import numpy as np
from ase import Atoms
from ase.calculators.singlepoint import SinglePointCalculator
from ase.io.formats import string2index

from .h5md import open_h5md, particles_group


def read_frames(path, index=":"):
    """Read frames of an ase_lsm H5MD file as Atoms (float64, exact).

    Parameters
    ----------
    path : str or os.PathLike
    index : int, slice or str (``":"``, ``"-1"``, ``"::10"``), as ``ase.io.read``

    Returns
    -------
    ase.Atoms or list of ase.Atoms, rows in global-id order, with arrays ``radius``,
    ``lsm_id``, ``momenta``, masses (rotational runs: ``lsm_quat``, ``lsm_omega``,
    ``lsm_torque``), and a SinglePointCalculator holding forces and
    per-particle energies where stored; ``info`` has ``step``, ``time``.
    """
    if isinstance(index, str):
        index = string2index(index)
    with open_h5md(path) as f:
        part = particles_group(f)
        nf = part["position/value"].shape[0]
        frames = range(nf)[index]
        single = isinstance(frames, int)
        if single:
            frames = [frames]
        ids = part["id"][()]
        mass = part["mass"][()]
        species = part["species"][()]
        pbc = np.array([b == b"periodic" or b == "periodic"
                        for b in part["box"].attrs["boundary"]])
        dim = int(f["parameters/ase_lsm"].attrs["dim"])
        out = []
        for k in frames:
            edges = part["box/edges/value"][k]
            cell = np.diag(edges) if edges.shape == (3,) else edges
            a = Atoms(numbers=species, positions=part["position/value"][k],
                      cell=cell, pbc=pbc)
            a.set_masses(mass)
            a.set_array("momenta", part["velocity/value"][k] * mass[:, None])
            a.set_array("radius", part["radius/value"][k])
            a.set_array("lsm_id", ids.copy())
            if "orientation" in part:
                a.set_array("lsm_quat", part["orientation/value"][k])
                a.set_array("lsm_omega", part["angular_velocity/value"][k])
            a.info.update(step=int(part["position/step"][k]),
                          time=float(part["position/time"][k]), lsm_dim=dim)
            res = {}
            if "force" in part:
                res["forces"] = part["force/value"][k]
            if "torque" in part:
                a.set_array("lsm_torque", part["torque/value"][k])
            if "observables/lsm/energies" in f:
                res["energies"] = f["observables/lsm/energies/value"][k]
                res["energy"] = float(np.sum(res["energies"]))
            if res:
                a.calc = SinglePointCalculator(a, **res)
            out.append(a)
    return out[0] if single else out
