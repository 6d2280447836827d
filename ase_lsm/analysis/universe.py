"""The MDAnalysis bridge: an ase_lsm run as an ``MDAnalysis.Universe`` in one call.

``universe("run.h5md")`` reads an H5MD file with MDAnalysis's own ``H5MDReader``
(positions, velocities, forces, box, time, and every observable in ``ts.data``) and adds
the topology H5MD has no parser for: ``ids`` (lsm_id), ``masses``, ``radii`` (of the
first frame), ``types`` (element labels) and ``bonds`` (all bonds ever made; which are
intact at a frame is ``ts.data["lsm/bond_intact"]``). Other files (extxyz, ASE .traj)
go through ``ase.io.read`` and :func:`to_universe`.

MDAnalysis keeps coordinates, velocities and boxes in float32 (read exact values with
:func:`ase_lsm.io.read_frames`). No unit conversion is done: values are in the run's
(model) units, labelled with MDAnalysis's base units (:mod:`ase_lsm.io.fields`).

``u.lsm`` (:class:`LSMData`) carries what the analyses need beyond MDAnalysis: the bond
rows as index pairs in file order, their parameters and the model dimension.
"""
import os
from dataclasses import dataclass, field

import numpy as np

H5_SUFFIXES = (".h5", ".h5md", ".hdf5", ".hdf")


@dataclass
class LSMData:
    """ase_lsm data attached to a Universe as ``u.lsm``.

    Attributes
    ----------
    bonds : (B, 2) int64
        Atom indices of every bond, rows as in the file (sorted by global ids).
    r0, k, r_break : (B,) float64 or None
    break_step : (B,) int (the table's int32, or a file's int64) or None
        Calculator step of each break as of the last frame (-1: intact).
    dim : int
        2 for a planar model.
    pbc : (3,) bool
    path : str or None
    events : dict of arrays or None
        Break events stored in the file (see ``ase_lsm.io.BreakEventLog``).
    intact : (F, B) bool or None
        Per-frame bond state for in-memory universes (files use ``ts.data``).
    break_mode : (B,) int8 or None
        RotationalBond runs: failure mode of each broken bond as of the last frame,
        an index into ``ase_lsm.io.BREAK_MODES`` (tension, shear, torsion, bending),
        -1 intact.
    """
    bonds: np.ndarray
    dim: int = 3
    pbc: np.ndarray = field(default_factory=lambda: np.zeros(3, bool))
    r0: np.ndarray = None
    k: np.ndarray = None
    r_break: np.ndarray = None
    break_step: np.ndarray = None
    path: str = None
    events: dict = None
    intact: np.ndarray = None
    break_mode: np.ndarray = None


def _add_topology(u, ids, masses, radii, numbers, bond_index):
    from ase.data import chemical_symbols
    u.add_TopologyAttr("ids", np.asarray(ids))
    u.add_TopologyAttr("masses", np.asarray(masses, dtype=float))
    u.add_TopologyAttr("radii", np.asarray(radii, dtype=float))
    u.add_TopologyAttr("types", [chemical_symbols[z] for z in numbers])
    u.add_TopologyAttr("bonds", [tuple(b) for b in bond_index.tolist()])


def universe(path, **kwargs):
    """Open a run's output as an ``MDAnalysis.Universe`` with radii and bonds.

    Parameters
    ----------
    path : str or os.PathLike
        An ase_lsm H5MD trajectory or checkpoint (``.h5``, ``.h5md``, ``.hdf5``), or
        any file ``ase.io.read`` understands (extxyz, .traj).
    **kwargs
        Passed to :func:`to_universe` for non-H5MD files (``bonds=``).

    Returns
    -------
    MDAnalysis.Universe with ``u.lsm`` (:class:`LSMData`).

    Raises
    ------
    ase_lsm.io.LSMFileError naming the file if it is corrupt or truncated.
    """
    path = os.fspath(path)
    if path.lower().endswith(H5_SUFFIXES):
        return _h5md_universe(path)
    import ase.io
    from ..io import LSMFileError
    if not os.path.exists(path):
        raise FileNotFoundError(f"{path}: no such file")
    try:
        frames = ase.io.read(path, ":")
    except Exception as err:     # ASE raises many types; name the file in one
        raise LSMFileError(path, f"ase.io.read cannot read it: truncated, corrupt or "
                           f"of an unknown format ({type(err).__name__}: {err})"
                           ) from err
    if not frames:
        raise LSMFileError(path, "holds no frames")
    n = {len(a) for a in frames}
    if len(n) != 1:
        raise LSMFileError(path, f"frames hold different numbers of particles "
                           f"{sorted(n)}; a Universe needs a fixed number")
    return to_universe(frames, **kwargs)


def _h5md_universe(path):
    import MDAnalysis as mda
    from ..io.h5md import open_h5md, particles_group
    from .h5md_topology import read_topology
    n, ids, masses, radii, numbers, bond_index = read_topology(path)
    with open_h5md(path, require_lsm=False) as f:
        lsm = LSMData(bonds=bond_index, path=path)
        if "parameters/ase_lsm" in f:
            prm = f["parameters/ase_lsm"]
            lsm.dim = int(prm.attrs["dim"])
            lsm.pbc = np.asarray(prm.attrs["pbc"], dtype=bool)
            if "bonds" in prm:
                for k in ("r0", "k", "r_break", "break_step", "break_mode"):
                    if k in prm["bonds"]:
                        setattr(lsm, k, prm["bonds"][k][()])
        if "ase_lsm/break_events" in f:
            g = f["ase_lsm/break_events"]
            lsm.events = {k: g[k][()] for k in g.keys()}
        # format 2 labels every dataset with MDAnalysis's base units (a conversion
        # by 1); older files have none and must not be converted
        has_units = "unit" in particles_group(f)["position/value"].attrs
    u = mda.Universe.empty(n, trajectory=False)
    u.load_new(path, format="H5MD", convert_units=has_units)
    _add_topology(u, ids, masses, radii, numbers, lsm.bonds)
    u.lsm = lsm
    return u


def to_universe(images, bonds=None, intact=None, dt=None):
    """An in-memory Universe (MemoryReader) from ase.Atoms frames.

    Parameters
    ----------
    images : ase.Atoms or list of ase.Atoms
        Same particles in every frame; arrays ``radius`` and ``lsm_id`` are used when
        present (rows are sorted by ``lsm_id``).
    bonds : (B, 2) int array_like, optional
        Global ids of bonded pairs, or a BondTable (then its ``intact`` state is the
        state of every frame unless ``intact`` is given).
    intact : (F, B) bool array_like, optional
        Per-frame bond state.
    dt : float, optional
        Time between frames (default: from ``info["time"]`` of the first two frames,
        else 1). The first frame's time is ``info["time"]`` (else 0).

    Returns
    -------
    MDAnalysis.Universe with ``u.lsm``.
    """
    import MDAnalysis as mda
    from MDAnalysis.coordinates.memory import MemoryReader
    if not isinstance(images, (list, tuple)):
        images = [images]
    a0 = images[0]
    n = len(a0)
    ids = a0.arrays.get("lsm_id", np.arange(n))
    order = np.argsort(ids, kind="stable")
    sid = np.asarray(ids)[order]
    pos = np.stack([a.positions[order] for a in images])
    vel = np.stack([a.get_velocities()[order] if a.has("momenta")
                    else np.zeros((n, 3)) for a in images])
    dims = np.stack([_dimensions(a) for a in images])
    u = mda.Universe.empty(n, trajectory=False)
    times = [a.info.get("time") for a in images]
    if dt is None:
        known = len(images) > 1 and None not in times[:2]
        dt = float(times[1] - times[0]) if known else 1.0
    t0 = float(times[0]) if times[0] is not None else 0.0
    u.load_new(pos, format=MemoryReader, velocities=vel, dimensions=dims, dt=dt,
               time_offset=t0)
    radius = a0.arrays.get("radius", np.zeros(n))[order]
    lsm = LSMData(bonds=np.zeros((0, 2), np.int64),
                  dim=int(a0.info.get("lsm_dim", 3)),
                  pbc=np.asarray(a0.pbc, dtype=bool))
    if bonds is not None:
        if hasattr(bonds, "id_i"):
            t = bonds
            pairs = np.stack([t.id_i, t.id_j], axis=1)
            lsm.r0, lsm.k, lsm.r_break = t.r0.copy(), t.column("k").copy(), t.r_break.copy()
            lsm.break_step = t.break_step.copy()
            if intact is None:
                intact = np.broadcast_to(t.intact, (len(images), len(t)))
        else:
            pairs = np.asarray(bonds, dtype=np.int64).reshape(-1, 2)
        lsm.bonds = np.searchsorted(sid, pairs)
    if intact is not None:
        lsm.intact = np.asarray(intact, dtype=bool)
    _add_topology(u, sid, a0.get_masses()[order], radius, a0.numbers[order],
                  lsm.bonds)
    u.lsm = lsm
    return u


def _dimensions(atoms):
    cell = atoms.cell
    if cell.rank == 0:
        return np.zeros(6)
    return np.asarray(cell.cellpar(), dtype=float)
