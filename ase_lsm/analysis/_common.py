"""Helpers shared by the analyses: bond state per frame, minimum image."""
import numpy as np


def lsm_of(u):
    lsm = getattr(u, "lsm", None)
    if lsm is None:
        raise TypeError("this Universe has no ase_lsm data (u.lsm); open the file "
                        "with ase_lsm.analysis.universe(path) or build it with "
                        "ase_lsm.analysis.to_universe(frames, bonds=...)")
    return lsm


def intact_at(u, ts):
    """(B,) bool bond state at the current frame."""
    lsm = lsm_of(u)
    mask = ts.data.get("lsm/bond_intact")
    if mask is not None:
        return np.asarray(mask, dtype=bool)
    if lsm.intact is not None:
        return lsm.intact[ts.frame]
    return np.ones(len(lsm.bonds), dtype=bool)


def minimum_image(d, ts, pbc):
    """Apply the minimum image on periodic (orthorhombic) axes, in place."""
    if ts.dimensions is None or not np.any(pbc):
        return d
    box = np.asarray(ts.dimensions[:3], dtype=float)
    for ax in range(3):
        if pbc[ax] and box[ax] > 0:
            d[..., ax] -= box[ax] * np.rint(d[..., ax] / box[ax])
    return d
