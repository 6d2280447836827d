"""Post-processing of lattice solid runs with MDAnalysis.

========================  ============================================================
:func:`universe`          file -> ``MDAnalysis.Universe`` (radii, bonds, ``u.lsm``)
:func:`to_universe`       ase.Atoms frames -> in-memory Universe (MemoryReader)
:class:`BrokenBonds`      broken bonds per frame, where and when each bond broke
:class:`Displacement`     displacement and per-particle strain fields
:class:`KineticEnergy`    kinetic energy per frame; :func:`slip_events`
:class:`WaveArrivals`     receiver traces, onset and peak picks, wave speed
========================  ============================================================

The analyses are ``MDAnalysis.analysis.base.AnalysisBase`` subclasses:
``BrokenBonds(u).run(step=10).results``.
"""
from .universe import universe, to_universe, LSMData
from . import h5md_topology  # noqa: F401  (registers the H5MD topology parser)
from .fracture import BrokenBonds
from .strain import (Displacement, deformation_gradient, green_strain,
                     strain_invariants)
from .energy import KineticEnergy, slip_events
from .waves import WaveArrivals, peak_time, onset_time

__all__ = ["universe", "to_universe", "LSMData", "BrokenBonds", "Displacement",
           "deformation_gradient", "green_strain", "strain_invariants",
           "KineticEnergy", "slip_events",
           "WaveArrivals", "peak_time", "onset_time"]
