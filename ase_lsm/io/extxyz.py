"""Extended XYZ frames for ASE (``ase.io.read(path, ":")``, ``ase gui``) and OVITO.

Each frame carries every per-particle array of the atoms (``species pos radius lsm_id
masses momenta``, rotational ``lsm_quat lsm_omega``, and any array the user added),
plus ``lsm_energy`` (per-particle potential energy), ``lsm_torque`` (rotational
scenes) and ``lsm_bonds`` (intact bonds of each particle: colour by it to see
damage; arrays of more than one dimension per particle are flattened, their shape
in ``info["<name>_shape"]``), and ``info`` with ``step``, ``time``,
``energy_released``, ``n_broken`` and ``lsm_dim``. ASE writes floats as ``%16.8f``:
good for looking, not for restarting (use a checkpoint). ``ase gui`` draws particles
by element radius and ignores ``radius``; OVITO maps the ``radius`` column to particle
radii. Bonds themselves are not stored (use H5MD).
"""
import numpy as np
from ase import Atoms
from ase.io.extxyz import write_xyz

from ._calc import ensure_evaluated, peek_energies
from ._files import check_new_path_on_root
from ._gather import comm_of, gather_by_id, is_root, particle_fields
from .fields import torques_of


def intact_bonds_per_particle(bonds, ids):
    """(N,) int64: intact bonds of each particle, rows of the sorted ``ids``."""
    count = np.zeros(len(ids), dtype=np.int64)
    if bonds is None or len(bonds["id_i"]) == 0:
        return count
    ok = bonds["intact"]
    for col in ("id_i", "id_j"):
        idx = np.searchsorted(ids, bonds[col][ok])
        np.add.at(count, idx, 1)
    return count


class ExtXYZWriter:
    """Append frames to an extended XYZ file; an ASE observer.

    Parameters
    ----------
    path : str or os.PathLike
        Refused if it exists unless ``overwrite=True``.
    atoms : ase.Atoms with an ase_lsm.LatticeSolid calculator
    dyn : ase.md.MolecularDynamics, optional
        Gives each frame's ``step`` and ``time``.
    overwrite : bool
    comm : mpi4py communicator, optional
        Default: the atoms' own (``ParallelAtoms.comm``). Rank 0 writes the
        gathered frame in global-id order.
    energies : bool
        Add the per-particle potential energy column ``lsm_energy``.
    """

    #: it changes nothing (it reads): after it the next step compares no arrays
    #: (``ase_lsm.md.verlet.declared_changes``)
    changes = ()

    def __init__(self, path, atoms, dyn=None, overwrite=False, comm=None,
                 energies=True):
        comm = comm_of(atoms, comm, "ExtXYZWriter")
        self.path = check_new_path_on_root(path, overwrite, comm)
        if is_root(comm):
            open(self.path, "w").close()
        self.atoms, self.dyn, self.comm = atoms, dyn, comm
        self.energies = bool(energies)
        self.nframes = 0

    def __call__(self):
        self.write()

    def write(self, atoms=None):
        """Append one frame (collective under MPI)."""
        from ._gather import gather_bonds
        atoms = self.atoms if atoms is None else atoms
        calc = ensure_evaluated(atoms)
        e = peek_energies(atoms) if self.energies else None
        fields = particle_fields(atoms, True, e, torques=torques_of(atoms),
                                 arrays=True)
        n = len(fields["id"])
        if "a:momenta" not in fields:
            fields["a:momenta"] = np.zeros((n, 3))
        data = gather_by_id(fields, self.comm)
        bonds = gather_bonds(calc.bonds, self.comm) if calc.bonds is not None else None
        if not is_root(self.comm):
            self.nframes += 1          # the same count on every rank
            return
        frame = Atoms(numbers=data["numbers"], positions=data["position"],
                      cell=atoms.cell, pbc=atoms.pbc)
        for k, v in data.items():
            if k.startswith("a:"):
                if v.ndim > 2:
                    # extxyz columns are scalars or vectors: flatten, keep the shape
                    frame.info[k[2:] + "_shape"] = " ".join(map(str, v.shape[1:]))
                    v = v.reshape(len(v), -1)
                frame.set_array(k[2:], v)
        if "a:masses" not in data:
            frame.set_masses(data["mass"])
        frame.set_array("lsm_id", data["id"])
        if "torque" in data:
            frame.set_array("lsm_torque", data["torque"])
        if self.energies:
            frame.set_array("lsm_energy", data["energy"])
        frame.set_array("lsm_bonds", intact_bonds_per_particle(bonds, data["id"]))
        step = self.dyn.nsteps if self.dyn is not None else calc.nsteps
        frame.info.update({
            "step": int(step),
            "time": float(self.dyn.get_time() if self.dyn is not None else step),
            "energy_released": float(calc.energy_released),
            "n_broken": int(0 if bonds is None else np.count_nonzero(~bonds["intact"])),
            "lsm_dim": int(atoms.info.get("lsm_dim", 3))})
        # write_xyz on our own handle: ase.io.write is MPI-aware (rank-0 only plus
        # collectives on ase.parallel.world) and would deadlock a rank-0-only call
        with open(self.path, "a") as fd:
            write_xyz(fd, [frame])
        self.nframes += 1

    def close(self):
        """Nothing to release (every frame is appended and closed); for symmetry."""
