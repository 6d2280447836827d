"""ase_lsm: the Lattice Solid Model (Mora & Place; Abe, Place & Mora 2004) for ASE.

>>> import ase_lsm as lsm
>>> atoms = lsm.lattice.triangular(16, 16)
>>> atoms.calc = lsm.LatticeSolid(effects=[lsm.effects.ElasticBond(k=1.0, r_cut=1.05),
...                                        lsm.effects.Repulsion(k=1.0)])
"""
from . import effects, lattice
from .calculator import LatticeSolid, LSMError
from .errors import LSMPerformanceWarning
from .scene import Scene
from . import md

__all__ = ["effects", "lattice", "md", "LatticeSolid", "LSMError",
           "LSMPerformanceWarning", "Scene", "parallel"]


def __getattr__(name):
    # ase_lsm.parallel imports mpi4py: load it only when a script asks for it
    if name == "parallel":
        import importlib
        return importlib.import_module(".parallel", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
__version__ = "0.1.0"
