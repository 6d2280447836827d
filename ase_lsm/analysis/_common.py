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


AXES = "xyz"


def parse_plane(plane):
    """``"xz"``-style names or an (i, j) pair of axis indices -> (i, j)."""
    if isinstance(plane, str):
        p = plane.lower()
        if len(p) == 2 and set(p) <= set(AXES) and p[0] != p[1]:
            return AXES.index(p[0]), AXES.index(p[1])
    else:
        try:
            i, j = (int(v) for v in plane)
            if {i, j} <= {0, 1, 2} and i != j:
                return i, j
        except (TypeError, ValueError):
            pass
    raise ValueError(f"plane must name two different axes, e.g. 'xy', 'xz', 'yz' or "
                     f"(0, 2), got {plane!r}")


def loading_axis(u):
    """The axis along which the run was loaded: the normal of the wall that moved
    most (wall series in the file, ``ts.data["wall_<label>/origin"]``), else the
    axis of the largest mean displacement between the first and last frames.
    Returns (axis, how) with ``how`` naming the rule used."""
    traj = u.trajectory
    here = traj.ts.frame
    first = traj[0]
    x0 = first.positions.astype(np.float64)
    w0 = {k: np.asarray(v, dtype=float) for k, v in first.data.items()
          if k.startswith("wall_") and k.endswith("/origin")}
    last = traj[-1]
    x1 = last.positions.astype(np.float64)
    moved = {k: np.abs(np.asarray(last.data[k], dtype=float) - v)
             for k, v in w0.items() if k in last.data}
    traj[here]
    if moved and max(m.max() for m in moved.values()) > 0:
        k = max(moved, key=lambda k: moved[k].max())
        return int(np.argmax(moved[k])), f"wall {k[5:-7]!r} moved most"
    d = np.abs(x1 - x0).mean(axis=0)
    if d.max() > 0:
        return int(np.argmax(d)), "largest mean displacement"
    return 2, "no motion: z"


def plane_of(u, plane=None):
    """(horizontal, vertical) axes of a map: ``plane`` if given; xy in 2D; in 3D the
    loading axis (:func:`loading_axis`) vertical and, horizontal, the other axis
    along which the sample is widest."""
    if plane is not None:
        return parse_plane(plane)
    lsm = lsm_of(u)
    if lsm.dim == 2:
        return 0, 1
    v, _ = loading_axis(u)
    x = u.trajectory[0].positions
    others = [a for a in range(3) if a != v]
    h = max(others, key=lambda a: np.ptp(x[:, a]))
    return h, v
