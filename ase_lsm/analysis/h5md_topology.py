"""An MDAnalysis topology parser for ase_lsm H5MD files (registered on import).

Stock MDAnalysis opens an ase_lsm run with no import and no argument,
``MDAnalysis.Universe("run.h5md")``: positions, velocities, forces, box, time, dt and
every observable (``ts.data``), with a minimal topology (no masses, radii or bonds:
MDAnalysis has no H5MD topology parser). With this module imported (``import
ase_lsm.analysis`` does it) the same call also gives ids, masses, radii (first
frame), types and bonds:

>>> import MDAnalysis as mda, ase_lsm.analysis
>>> u = mda.Universe("run.h5md")
>>> u = mda.Universe("run.h5", format="H5MD", topology_format="H5MD")  # other name

:func:`ase_lsm.analysis.universe` does the same and also attaches ``u.lsm`` for the
ase_lsm analyses. Files of format version 1 (``/particles/all``, no units) need
``convert_units=False`` or :func:`~ase_lsm.analysis.universe`.
"""
import numpy as np
from MDAnalysis import _PARSERS
from MDAnalysis.core.topology import Topology
from MDAnalysis.core.topologyattrs import (Atomids, Atomtypes, Bonds, Masses, Radii,
                                           Resids, Resnums, Segids)
from MDAnalysis.topology.base import TopologyReaderBase

from ..io.h5md import open_h5md, particles_group


def read_topology(path):
    """(n, ids, masses, radii, numbers, bond index pairs) of an H5MD file."""
    with open_h5md(path, require_lsm=False) as f:
        part = particles_group(f)
        n = part["position/value"].shape[1]
        ids = part["id"][()] if "id" in part else np.arange(n)
        masses = part["mass"][()] if "mass" in part else np.ones(n)
        radii = part["radius/value"][0] if "radius" in part else np.zeros(n)
        numbers = part["species"][()] if "species" in part else np.ones(n, int)
        bonds = np.zeros((0, 2), np.int64)
        if "connectivity/bonds" in f:
            pairs = f["connectivity/bonds"][()]
            order = np.argsort(ids)
            bonds = order[np.searchsorted(ids, pairs, sorter=order)]
    return n, ids, masses, radii, numbers, bonds


if "H5MD" not in _PARSERS:     # a future MDAnalysis parser takes precedence

    class LSMH5MDParser(TopologyReaderBase):
        """Topology (ids, masses, radii, types, bonds) of an ase_lsm H5MD file."""

        format = "H5MD"

        def parse(self, **kwargs):
            from ase.data import chemical_symbols
            n, ids, masses, radii, numbers, bonds = read_topology(self.filename)
            attrs = [Atomids(np.asarray(ids)), Masses(np.asarray(masses, float)),
                     Radii(np.asarray(radii, float)),
                     Atomtypes(np.array([chemical_symbols[z] for z in numbers],
                                        dtype=object)),
                     Resids(np.array([1])), Resnums(np.array([1])),
                     Segids(np.array(["SYSTEM"], dtype=object))]
            attrs.append(Bonds([tuple(b) for b in bonds.tolist()]))
            return Topology(n, 1, 1, attrs=attrs)
