"""Files of a lattice solid run: trajectories, break events, checkpoints, progress.

==========================  ==========================================================
:class:`H5MDWriter`         H5MD trajectory (float64; MDAnalysis, OVITO), an observer
:class:`GSDWriter`          GSD (HOOMD) frames for OVITO, MDAnalysis, freud, HOOMD
:class:`VTKWriter`          .vtu frames + .pvd collection for ParaView
:class:`ExtXYZWriter`       extended XYZ frames for ``ase.io.read`` / ``ase gui``
:class:`BreakEventLog`      bond breaks with position and released energy (interval=1)
:func:`write_checkpoint`    everything to continue bit for bit (atomic, no overwrite)
:func:`read_checkpoint`     -> :class:`Restart` (atoms + calculator + dynamics)
:class:`Checkpointer`       periodic checkpoints as an observer
:class:`Progress`           steps/s and ETA, rank 0 only
:func:`read_frames`         H5MD trajectory -> list of ase.Atoms
:class:`WallLog`            wall force, position, work per call (CSV)
:func:`break_modes`         RotationalBond failure mode of each broken bond
==========================  ==========================================================

See docs/io.md for what each format keeps and loses.
"""
from ._files import LSMFileError
from .h5md import H5MDWriter, open_h5md
from .extxyz import ExtXYZWriter
from .gsd import GSDWriter
from .vtk import VTKWriter, read_pvd
from .events import BreakEventLog
from .checkpoint import write_checkpoint, read_checkpoint, Restart, Checkpointer
from .progress import Progress
from .frames import read_frames
from .fields import BREAK_MODES, UNITS, WallLog, break_modes, read_wall_log

__all__ = ["LSMFileError", "H5MDWriter", "open_h5md", "ExtXYZWriter", "GSDWriter", "VTKWriter", "read_pvd",
           "BreakEventLog", "write_checkpoint", "read_checkpoint", "Restart",
           "Checkpointer", "Progress", "read_frames", "BREAK_MODES", "UNITS", "WallLog",
           "break_modes", "read_wall_log"]
