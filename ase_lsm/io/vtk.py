"""VTK files for ParaView (the viewer of ESyS-Particle users): one ``.vtu`` per frame
plus a ``.pvd`` collection with the frame times.

``VTKWriter("run.pvd", atoms, dyn=dyn)`` writes ``run_000000.vtu``,
``run_000001.vtu``, ... next to ``run.pvd`` (frame number, not step). Each ``.vtu``
is an unstructured grid (VTK XML, binary, zlib-compressed, float64) with

* points: particle centres (global-id order), one ``vertex`` cell per particle (so
  ParaView draws them) and one ``line`` cell per intact bond (cracks show as missing
  lines);
* point data: ``radius``, ``velocity`` (3), ``id`` (lsm_id), ``mass``, ``energy``
  (per-particle potential energy, ``energies=True``), and for rotational particles
  ``orientation`` (4: w, x, y, z), ``angular_velocity`` (3, world frame) and
  ``torque`` (3);
* the frame time is in the ``.pvd`` (``timestep=``); meshio's VTU writer writes no
  field data, so steps and scalars (energies, wall forces) are in the H5MD file
  and :class:`~ase_lsm.io.WallLog`.

In ParaView: open ``run.pvd`` (time steps are the frame times), apply *Glyph* with
glyph type *Sphere*, *Scale Array* ``radius`` and scale factor 2 (sphere glyphs have
diameter 1) to see particles at their size; the lines are the bonds.

Written with meshio (pure Python, maintained, reads back what it writes; its VTU
writer covers points, mixed cells and point data, which is all this needs; pyevtk
writes VTU too but cannot read files back for tests). The ``.pvd`` is a few lines
of XML written here, replaced atomically after every frame so it always lists
complete frames. Units: the model's (see :mod:`ase_lsm.io.fields`).
"""
import os
from xml.sax.saxutils import quoteattr

import numpy as np

from ._calc import ensure_evaluated, peek_energies
from ._files import atomic_path, check_new_path_on_root
from ._gather import (comm_of, gather_bonds, gather_by_id, is_root,
                      particle_fields, require_lsm)
from .fields import torques_of


def _meshio():
    try:
        import meshio
    except ImportError:   # pragma: no cover - meshio is a dependency
        raise ImportError("VTK files need meshio: pip install meshio") from None
    return meshio


def write_pvd(path, entries):
    """Write a ParaView collection: ``entries`` = [(time, relative file name)]."""
    lines = ['<?xml version="1.0"?>',
             '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
             "<Collection>"]
    for t, name in entries:
        lines.append(f'<DataSet timestep="{float(t)!r}" group="" part="0" '
                     f"file={quoteattr(name)}/>")
    lines += ["</Collection>", "</VTKFile>", ""]
    with atomic_path(path) as tmp:
        with open(tmp, "w") as fd:
            fd.write("\n".join(lines))
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)     # mkstemp makes it private (0600)


def read_pvd(path):
    """[(time, absolute path of the frame)] of a ``.pvd`` collection."""
    import xml.etree.ElementTree as ET
    root = ET.parse(path).getroot()
    d = os.path.dirname(os.path.abspath(path))
    return [(float(e.get("timestep")), os.path.join(d, e.get("file")))
            for e in root.iter("DataSet")]


class VTKWriter:
    """Write frames of a run as ``.vtu`` files plus a ``.pvd`` collection; an observer.

    >>> w = VTKWriter("run.pvd", atoms, dyn=dyn)
    >>> dyn.attach(w, interval=100)

    Parameters
    ----------
    path : str or os.PathLike
        The collection file, ending in ``.pvd``; frames go next to it as
        ``<stem>_<frame>.vtu``. Refused if the ``.pvd`` or a first frame file exists,
        unless ``overwrite=True``.
    atoms : ase.Atoms with an ase_lsm.LatticeSolid calculator
    dyn : ase.md.MolecularDynamics, optional
        Gives each frame's step and time (``dyn.get_time()``; else the step).
    overwrite : bool
    comm : mpi4py communicator, optional
        Default: the atoms' own (``ParallelAtoms.comm``). Collective; rank 0 writes.
    energies : bool
        Add per-particle potential energies (one extra evaluation per frame, no
        effect on the run).
    """

    #: it changes nothing (it reads): after it the next step compares no arrays
    #: (``ase_lsm.md.verlet.declared_changes``)
    changes = ()

    def __init__(self, path, atoms, dyn=None, overwrite=False, comm=None,
                 energies=True):
        p = os.fspath(path)
        if not p.lower().endswith(".pvd"):
            raise ValueError(f"VTKWriter: path must be the .pvd collection (e.g. "
                             f"'run.pvd'), got {p!r}")
        require_lsm(atoms, "VTKWriter")
        self.comm = comm_of(atoms, comm, "VTKWriter")
        self.path = check_new_path_on_root(p, overwrite, self.comm)
        self._stem = p[:-4]
        check_new_path_on_root(self.frame_path(0), overwrite, self.comm)
        self.atoms, self.dyn = atoms, dyn
        self.energies = bool(energies)
        self.entries = []
        self.nframes = 0

    def frame_path(self, k):
        return f"{self._stem}_{k:06d}.vtu"

    def __call__(self):
        self.write()

    def write(self, atoms=None):
        """Write one frame and rewrite the collection (collective under MPI)."""
        atoms = self.atoms if atoms is None else atoms
        calc = ensure_evaluated(atoms)
        e = peek_energies(atoms) if self.energies else None
        data = gather_by_id(particle_fields(atoms, True, e, rotation=True,
                                            torques=torques_of(atoms)), self.comm)
        bonds = (gather_bonds(calc.bonds, self.comm) if calc.bonds is not None
                 else None)
        if not is_root(self.comm):
            self.nframes += 1
            return
        meshio = _meshio()
        step = self.dyn.nsteps if self.dyn is not None else calc.nsteps
        time = self.dyn.get_time() if self.dyn is not None else float(step)
        n = len(data["id"])
        cells = [("vertex", np.arange(n, dtype=np.int64)[:, None])]
        if bonds is not None and np.any(bonds["intact"]):
            ok = bonds["intact"]
            ids = data["id"]
            cells.append(("line", np.stack([np.searchsorted(ids, bonds["id_i"][ok]),
                                            np.searchsorted(ids, bonds["id_j"][ok])],
                                           axis=1).astype(np.int64)))
        pdata = {"radius": data["radius"], "velocity": data["velocity"],
                 "id": data["id"], "mass": data["mass"]}
        if self.energies:
            pdata["energy"] = data["energy"]
        if "orientation" in data:
            pdata["orientation"] = data["orientation"]
            pdata["angular_velocity"] = data["omega"]
        if "torque" in data:
            pdata["torque"] = data["torque"]
        mesh = meshio.Mesh(data["position"], cells, point_data=pdata)
        name = self.frame_path(self.nframes)
        meshio.write(name, mesh, file_format="vtu", binary=True)
        self.entries.append((time, os.path.basename(name)))
        write_pvd(self.path, self.entries)
        self.nframes += 1

    def close(self):
        """Nothing to release (each frame and the collection are complete files)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
