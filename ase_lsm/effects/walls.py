"""Planar walls that load a sample (ESyS NRotElasticWall, NRotBondedWall).

``ElasticWall``: an infinite plane through ``origin`` with unit ``normal`` pointing
into the sample. A particle with signed distance ``s = (x - o) . n`` below its radius is
pushed out: ``F = k (R - s) n``, energy ``k/2 (R - s)^2``. A wall moved by any distance
in one step still meets the particles (lsm-physics.md 5.10): in a scene with a Verlet
list only the particles that can touch it are tested, the ones near it, listed again
whenever the list is rebuilt or the wall has moved a skin (see
``ElasticWallRuntime._candidates``); without one, every selected particle at every
evaluation.

``BondedWall``: the selected particles are tied to the wall by springs on the relative
displacement ``u = u_p - u_w`` since the wall was attached (ESyS NRotBondedWall,
NRotSoftBondedWall): ``F = -k (u . n) n - k_shear (u - (u . n) n)``, energy
``k/2 (u . n)^2 + k_shear/2 |u_t|^2``; ``k_shear = 0`` lets the held particles slide
along the wall (free lateral expansion in a compression test).

Walls are kinematic: their position lives in ``calc.walls[label]`` (a
:class:`~ase_lsm.loading.WallState`) and is moved by a loader (prescribed velocity or
servo, ``ase_lsm.loading``); the force the particles exert on each wall is recorded.
"""
from dataclasses import dataclass
from typing import ClassVar, Optional

import numpy as np

from .base import Effect, Runtime, Springs, positive
from .body import _vector
from .selection import as_tags, mask_of
from ..kernels.particle_loop import (ALL_ROWS, elastic_wall, bonded_wall,
                                     wall_candidates)
from ..state.walls import WallState


class WallRuntime(Runtime):
    """A wall's state: ``wall`` (:class:`~ase_lsm.state.walls.WallState`: origin, velocity,
    force and energy of the last evaluation, work done on the particles; global, the
    same on every rank) and ``evaluated_at``, the origin at the last evaluation (a
    loader moves the wall between steps; the next evaluation books the work)."""

    def __init__(self, effect):
        super().__init__(effect)
        self.wall = WallState(effect)
        self.evaluated_at = None
        self._moved = None
        self._f_before = None      # (global) force of the evaluation before the last
        self._f_last = None

    @property
    def part_name(self):
        return f"wall:{self.effect.label}"

    def loaded(self, d):
        self._outputs(d["global"])
        self._moved = None

    def _outputs(self, g):
        """The last evaluation's outputs recorded in a state's global block."""
        w = self.wall
        w.work = float(g["work"])
        w.force = np.array(g["force"], dtype=float)
        w.energy = float(g["energy"])
        self.evaluated_at = np.array(g["evaluated_at"], dtype=float)
        w.force_origin = self.evaluated_at.copy()
        self._f_before = np.array(g["force_before"], dtype=float)
        self._f_last = w.force.copy()

    def inputs_changed(self):
        return self.evaluated_at is None or bool(np.any(self.wall.origin
                                                        != self.evaluated_at))

    def agree(self):
        return list(self.wall.origin)

    def evaluate(self, ctx):
        w = self.wall
        self._moved = None
        if self.evaluated_at is not None:
            d = w.origin - self.evaluated_at
            if np.any(d != 0):
                self._moved = (w.energy, w.force.copy(), d)
        fw = np.zeros(3)
        e = self._loop(ctx, fw)
        w.force = fw
        w.energy = e
        return e

    def reduce_local(self):
        return list(self.wall.force) + [self.wall.energy]

    def reduce_set(self, values):
        # global force and energy: the same on every rank, so a servo moves the wall
        # identically everywhere and the work booking agrees
        self.wall.force = np.array(values[:3], dtype=float)
        self.wall.energy = float(values[3])

    def finish(self, ctx):
        """Work of a moved wall on the particles: exact when the particles stood
        still (the change of the wall's potential energy), otherwise -F . d."""
        w = self.wall
        if self._moved is not None:
            e_old, f_old, d = self._moved
            w.work += (w.energy - e_old) if ctx.still else float(-f_old @ d)
            self._moved = None
        if self.evaluated_at is None:
            self.evaluated_at = w.origin.copy()
        else:
            self.evaluated_at[:] = w.origin
        w.force_origin = self.evaluated_at.copy()
        self._f_before = self._f_last
        self._f_last = w.force.copy()

    def commit(self, step):
        """The force the particles felt over the step just committed: the mean of
        the forces of its two half kicks (the evaluation the step started from, a
        re-evaluation after the wall moved included, and the one that ends it)."""
        w = self.wall
        start = w.force if self._f_before is None else self._f_before
        w.step_force = 0.5 * (start + w.force)

    def springs(self, ctx):
        k = max(self.effect.k, getattr(self.effect, "k_shear", 0.0))
        return [Springs("particle", self.indices(), kn=k)]

    def stash(self):
        w = self.wall
        return {"force": w.force.copy(), "energy": w.energy, "work": w.work,
                "evaluated_at": None if self.evaluated_at is None
                else self.evaluated_at.copy(),
                "force_origin": w.force_origin.copy(),
                "f": (self._f_before, self._f_last)}

    def unstash(self, saved):
        w = self.wall
        w.force, w.energy, w.work = saved["force"], saved["energy"], saved["work"]
        self.evaluated_at = saved["evaluated_at"]
        w.force_origin = saved["force_origin"]
        self._f_before, self._f_last = saved["f"]

    def state(self):
        w = self.wall
        ev = w.origin if self.evaluated_at is None else self.evaluated_at
        fb = w.force if self._f_before is None else self._f_before
        return {"global": {"origin": w.origin.copy(),
                           "velocity": np.asarray(w.velocity, float).copy(),
                           "work": float(w.work), "force": w.force.copy(),
                           "energy": float(w.energy), "evaluated_at": ev.copy(),
                           "force_before": np.array(fb, dtype=float),
                           "step_force": np.array(w.step_force, dtype=float)}}

    def load_state(self, d):
        g = d["global"]
        w = self.wall
        w.origin[:] = g["origin"]
        w.velocity = np.array(g["velocity"], dtype=float)
        self._outputs(g)
        w.step_force = np.array(g["step_force"], dtype=float)


class ElasticWallRuntime(WallRuntime):
    #: test only the particles that can touch (see :meth:`_candidates`); False:
    #: every selected particle at every evaluation (the reference the candidates
    #: are checked against, bit for bit)
    use_candidates = True
    _near = None      # (x_build, origin, rows) of the last listing
    def prepare(self, ctx):
        """Warn (once) when the wall starts inside the sample: selected particles
        overlapping it by more than ``overlap_warning`` x R (their centres behind
        it, or nearly) would be launched by the wall's spring."""
        if getattr(self, "_checked", False):
            return
        self._checked = True
        n = ctx.n_local
        sel = mask_of(self.effect.tags, ctx.tags[:n])
        w = self.wall
        s = (ctx.x[:n][sel] - w.origin) @ w.normal
        r = ctx.radius[:n][sel]
        over = (r - s) / r
        bad = float(np.count_nonzero(over > ctx.calc.overlap_warning))
        worst = float(over.max()) if len(over) else -np.inf
        bad, worst = ctx.reduce([bad], "sum")[0], ctx.reduce([worst], "max")[0]
        if bad:
            import warnings
            warnings.warn(f"ElasticWall {self.effect.label!r} starts inside the sample: "
                          f"{int(bad)} particle(s) overlap it by more than "
                          f"{ctx.calc.overlap_warning:g} x R (up to {worst:.3g} x R); "
                          "place its origin at the sample's surface, or the wall's "
                          "spring launches them", RuntimeWarning)

    def rows_changed(self, ctx):
        self.sel = mask_of(self.effect.tags, ctx.tags[:ctx.n_local])
        self._near = None

    def indices(self):
        return np.flatnonzero(self.sel)

    def _loop(self, ctx, fw):
        n = ctx.n_local
        w = self.wall
        rows = self._candidates(ctx)
        return elastic_wall(ctx.x[:n], ctx.radius[:n], self.sel,
                            ALL_ROWS if rows is None else rows, w.origin, w.normal,
                            self.effect.k, ctx.f[:n], ctx.e_atom, ctx.want_e_atom, fw)

    def _candidates(self, ctx):
        """The selected rows that can touch the wall, or None: test every one.

        With the scene's Verlet list (skin ``s``) no particle is more than s/2 from
        its position at the list's last build (the list's rebuild criterion), so
        none moves more than s from where it was when the candidates were listed
        (within the same build). The candidates are the particles then less than
        2 s beyond touching; they are listed again when the list is rebuilt (its
        positions ``x_build`` are a new array) or the wall has moved more than s
        towards the sample since. The others cannot touch: the force loop over
        the candidates is the full scan's, bit for bit, at a fraction of its
        cost. Without a pair list (bonds only) every selected particle is tested,
        at every evaluation: a wall moved by any distance still meets the
        particles (lsm-physics.md 5.10)."""
        nl = ctx.nlist
        xb = getattr(nl, "x_build", None)
        if (not self.use_candidates or xb is None
                or not getattr(nl, "skin", 0.0) > 0.0):
            return None
        w = self.wall
        near = self._near
        if (near is None or near[0] is not xb
                or float((w.origin - near[1]) @ w.normal) > nl.skin):
            n = ctx.n_local
            # (a relative 1e-6 more than the bound: rounding of the distances)
            rows = wall_candidates(ctx.x[:n], ctx.radius[:n], self.sel, w.origin,
                                   w.normal, 2.0 * nl.skin * (1.0 + 1e-6))
            near = self._near = (xb, w.origin.copy(), rows)
        return near[2]


class BondedWallRuntime(WallRuntime):
    """Also the particles the wall holds: ``hold_id`` (global ids) and ``hold_x0``
    (their positions when tied, minus the wall's displacement then), particle-keyed
    (under MPI each rank holds its own; the rows travel with migrating particles)."""

    def __init__(self, effect):
        super().__init__(effect)
        self.hold_id = None
        self.hold_x0 = None

    def rows_changed(self, ctx):
        n = ctx.n_local
        ids = ctx.ids[:n]
        if self.hold_id is None:
            # (under MPI every rank takes this branch at the same evaluation and holds
            # its own particles; the count is global)
            held = np.flatnonzero(mask_of(self.effect.tags, ctx.tags[:n]))
            if ctx.reduce([len(held)])[0] == 0:
                raise ValueError(f"BondedWall {self.effect.label!r} holds no particle: "
                                 f"no particle has a tag in {self.effect.tags}")
            self.hold_id = ids[held].copy()
            self.hold_x0 = ctx.x[held].copy() - self.wall.displacement
        self.idx = _indices_of(ids, self.hold_id, self.effect.label)

    def indices(self):
        return self.idx

    def _loop(self, ctx, fw):
        n = ctx.n_local
        w = self.wall
        e = self.effect
        return bonded_wall(ctx.x[:n], self.idx, self.hold_x0, w.displacement, w.normal,
                           e.k, e.k_shear, ctx.f[:n], ctx.e_atom, ctx.want_e_atom, fw)

    def state(self):
        out = super().state()
        if self.hold_id is not None:
            out["particle"] = {"id": self.hold_id.copy(), "x0": self.hold_x0.copy()}
        out["global"]["holds"] = self.hold_id is not None
        return out

    def load_state(self, d):
        super().load_state(d)
        p = d.get("particle")
        if p is None or not d["global"].get("holds", True):
            self.hold_id = self.hold_x0 = None
        else:
            self.hold_id = np.asarray(p["id"], dtype=np.int64).copy()
            self.hold_x0 = np.asarray(p["x0"], dtype=float).reshape(-1, 3).copy()


def _indices_of(ids, wanted, label):
    """Local indices of the global ids ``wanted`` in ``ids`` (all must be present)."""
    if len(wanted) == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.argsort(ids)
    pos = np.minimum(np.searchsorted(ids[order], wanted), len(ids) - 1)
    found = ids[order][pos] == wanted
    if not found.all():
        raise ValueError(f"particles {wanted[~found][:5].tolist()} held by wall "
                         f"{label!r} are missing from the Atoms")
    return order[pos].astype(np.int64)


def _example(wall):
    from .examples import example_block
    return example_block(), [wall]


def _unit(v, name):
    a = np.asarray(_vector(v, name))
    n = np.linalg.norm(a)
    if n == 0:
        raise ValueError(f"{name} must not be the zero vector")
    return tuple(a / n)


def _check_plane(wall):
    """Validate and normalise what every wall has: label, origin, unit normal, k."""
    if not isinstance(wall.label, str) or not wall.label:
        raise ValueError("a wall needs a non-empty string label")
    object.__setattr__(wall, "origin", _vector(wall.origin, "wall origin"))
    object.__setattr__(wall, "normal", _unit(wall.normal, "wall normal"))
    object.__setattr__(wall, "k", positive(f"{type(wall).__name__}.k", wall.k))


@dataclass(frozen=True)
class ElasticWall(Effect):
    """Repulsive plane. label: unique name; origin [length]; normal; k [force/length]."""
    label: str
    origin: tuple
    normal: tuple
    k: float
    tags: Optional[tuple] = None
    kind: ClassVar[str] = "wall"
    Runtime: ClassVar[type] = ElasticWallRuntime

    def __post_init__(self):
        _check_plane(self)
        object.__setattr__(self, "tags", as_tags(self.tags, "ElasticWall.tags"))

    @classmethod
    def example(cls):
        """A floor the bottom layer of the block presses into (by 0.2-0.5 R)."""
        return _example(cls("floor", (0.0, -0.33, 0.0), (0.0, 1.0, 0.0), k=3.0))

    @classmethod
    def box(cls, lo, hi, k, axes="xyz"):
        """The walls of the box [lo, hi] facing inwards, two per axis of ``axes``,
        labelled ``"x-"``, ``"x+"``, ``"y-"``, ... (a triaxial cell:
        ``ElasticWall.box(lo, hi, k=10.0)``; a 2D one: ``axes="xy"``)."""
        lo = np.asarray(lo, dtype=float)
        hi = np.asarray(hi, dtype=float)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(lo < hi):
            raise ValueError(f"ElasticWall.box needs corners lo < hi (3 coordinates "
                             f"each), got lo={lo.tolist()}, hi={hi.tolist()}")
        if not axes or set(axes) - set("xyz") or len(set(axes)) != len(axes):
            raise ValueError(f"ElasticWall.box axes must be distinct letters of "
                             f"'xyz', got {axes!r}")
        walls = []
        for name in axes:
            n = np.eye(3)[ord(name) - ord("x")]
            walls += [cls(f"{name}-", origin=tuple(lo * n), normal=tuple(n), k=k),
                      cls(f"{name}+", origin=tuple(hi * n), normal=tuple(-n), k=k)]
        return walls


@dataclass(frozen=True)
class BondedWall(Effect):
    """Plane tied by springs to the particles with the given tags.

    k [force/length] along the normal; k_shear [force/length] along the wall
    (None: same as k; 0: free sliding).
    """
    label: str
    origin: tuple
    normal: tuple
    k: float
    tags: Optional[tuple] = None
    k_shear: Optional[float] = None
    kind: ClassVar[str] = "wall"
    Runtime: ClassVar[type] = BondedWallRuntime

    @classmethod
    def example(cls):
        """A plate tied to the particles tagged 1."""
        return _example(cls("plate", (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), k=3.0,
                            tags=(1,), k_shear=1.5))

    def __post_init__(self):
        _check_plane(self)
        ks = self.k if self.k_shear is None else float(self.k_shear)
        if not (ks >= 0 and np.isfinite(ks)):
            raise ValueError(f"BondedWall.k_shear must be >= 0, got {self.k_shear!r}")
        object.__setattr__(self, "k_shear", ks)
        if self.tags is None:
            raise ValueError(f"BondedWall({self.label!r}) needs tags=: the tags of the "
                             "particles it holds (e.g. tags=(1,) after "
                             "atoms.set_tags(...)); it never ties particles by default")
        object.__setattr__(self, "tags", as_tags(self.tags, "BondedWall.tags"))
