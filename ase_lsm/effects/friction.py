"""Frictional contact (Place & Mora 1999; ESyS-Particle NRotFriction / FrictionPrms).

Normal: linear repulsion ``F_n = k_n (R_i + R_j - r)`` while touching. Tangential: a
shear spring ``k_s`` accumulated from the relative tangential displacement while the
contact sticks, capped by the static limit ``|F_t| <= mu_s F_n``; once it slips the
force is the dynamic ``F_t = -mu_d F_n e_T`` (eq. 3 of Abe, Place & Mora 2004) along the
relative tangential motion, until the spring force falls below ``mu_d F_n`` again.
History (the spring) is created on contact, kept while touching, dropped on separation,
and keyed by global particle ids. See ``kernels/contact_loop.py`` for the algorithm.
"""
from dataclasses import dataclass
from typing import ClassVar, Optional

import numpy as np

from .base import Effect, add_ends, number, positive
from .pair import PairRuntime
from .selection import as_tags
from ..kernels.contact_loop import friction_loop, rot_friction_loop
from ..kernels.quaternion import relative_rotations
from ..state import rows as keyed
from ..state.contacts import ContactTable


class FrictionRuntime(PairRuntime):
    """Contact history of this law's pairs: ``table`` (a
    :class:`~ase_lsm.state.contacts.ContactTable` over the pair-list rows: the
    touching pairs' ``ft, d0, slip`` in slots, committed and staged), pair-keyed by
    global id pair, and the
    global ``energy_dissipated`` (slip work and the springs of lost contacts)."""

    #: cost of a touching contact in a step beyond its pair-list entry's
    #: (balance="work"), nanoseconds of the reference machine: the contact loop's
    #: second pass, without and with rotation (``bench balance --costs``, two runs:
    #: 36-44 and 52-59 ns)
    touch_ns = 38.0
    rot_touch_ns = 54.0

    def __init__(self, effect):
        super().__init__(effect)
        self.table = ContactTable()
        self._todo = None
        self._dq = None

    def add_work(self, w, n_local):
        # the contacts touching at the committed step, on the rows the table is
        # attached to (the pair list's, until its next rebuild)
        c = self.table
        if len(c.rows) != len(c.slot):
            return          # (installed, not yet attached: no rows to count)
        cost = self.rot_touch_ns if self.effect.rotational else self.touch_ns
        add_ends(w, c.rows[:, 0], c.rows[:, 1], cost, on=c.slot)

    @property
    def energy_dissipated(self):
        return self.table.e_dissipated

    def pairs_rebuilt(self, ctx):
        nl = ctx.nlist
        self.table.remap(ctx.ids, nl.pi[:nl.npairs], nl.pj[:nl.npairs])

    def scratch(self, npairs, staged):
        """The contact loop's list of the rows with work, kept between steps:
        ``min(npairs, staged)`` rows at least (``staged``: the staged columns' slots;
        when more rows have work the loop returns -2 and the columns grow first, see
        ``law_loop``), int32 (2-3% of the loop against int64, measured)."""
        need = min(npairs, staged)
        if self._todo is None or len(self._todo) < need:
            self._todo = np.empty(int(1.05 * need) + 16, dtype=np.int32)
        return self._todo

    def run_loop(self, call):
        """``call(*history)``: the contact loop on the table's slots
        (``ContactTable.loop_arrays``), called again with longer columns while it
        finds them too short (-2; rare: the contacts that start between rebuilds
        outgrew the room the last rebuild left)."""
        c = self.table
        while True:
            out = call(*c.loop_arrays())
            if out[2] != -2:
                return out
            c.grow(int(c.count[1]))

    @staticmethod
    def planar(ctx):
        """Does this evaluation run the planar loop (a 2D model: every particle at
        one z, z not periodic, rotations about z)? It does not read z: the 3D
        loop's values on such a model."""
        return ctx.dim == 2 and not ctx.per[2]

    def rotations(self, ctx):
        """Each row's rotation since the committed step (unit quaternions, rows x 4):
        the integrator's (``ctx.dq``), or computed once per evaluation into a buffer
        kept between steps."""
        if ctx.dq is not None and len(ctx.dq) == len(ctx.q):
            return ctx.dq
        n = len(ctx.q)
        if self._dq is None or len(self._dq) != n:
            self._dq = np.empty((n, 4))
        return relative_rotations(ctx.q, ctx.q_ref, self._dq)

    def evaluate(self, ctx):
        nl = ctx.nlist
        law = self.effect
        planar = self.planar(ctx)
        if law.rotational:
            dq = self.rotations(ctx)

            def call(*hist):
                return rot_friction_loop(
                    ctx.x, dq, ctx.radius, nl.pi, nl.pj, ctx.pb, self.mask,
                    nl.npairs, ctx.intact, law.k_n, law.k_s, law.mu_s, law.mu_d,
                    ctx.box, ctx.per, *hist, ctx.f, ctx.tq, ctx.e_atom,
                    ctx.want_e_atom, ctx.vir, ctx.want_vir, ctx.n_local,
                    self.scratch(nl.npairs, len(hist[6])), ctx.want_energy,
                    ctx.at_committed, planar)
        else:
            def call(*hist):
                return friction_loop(
                    ctx.x, ctx.radius, nl.pi, nl.pj, ctx.pb, self.mask, nl.npairs,
                    ctx.intact, law.k_n, law.k_s, law.mu_s, law.mu_d, ctx.box,
                    ctx.per, *hist, ctx.f, ctx.e_atom, ctx.want_e_atom, ctx.vir,
                    ctx.want_vir, ctx.n_local, self.scratch(nl.npairs, len(hist[6])),
                    ctx.want_energy, ctx.at_committed, planar)
        e, e_diss, bad = self.run_loop(call)
        c = self.table
        c.stage(e_diss)
        self.check_bad(ctx, bad)
        return e

    def reduce_local(self):
        return [self.table.staged_diss]

    def reduce_set(self, values):
        self.table.staged_diss = float(values[0])

    def commit(self, step):
        self.table.commit()

    def discard(self):
        self.table.staged_diss = 0.0

    def stash(self):
        out = super().stash()
        out["table"] = self.table.stash()
        return out

    def unstash(self, saved):
        super().unstash(saved)
        self.table.unstash(saved["table"])

    def state(self):
        return {"global": {"e_dissipated": float(self.table.e_dissipated)},
                "pair": self.table.canonical_rows()}

    # an MPI migration moves the contacts that travel, not the whole table (the
    # pair list is rebuilt before the next evaluation, and the remap attaches both
    # by id pair)
    migrates_rows = ("pair",)

    def state_touching(self, kind, ids):
        return self.table.rows_touching(ids)

    def receive_rows(self, kind, blocks):
        rows = keyed.concat(blocks)         # (one absorb for every neighbour's)
        if rows:
            self.table.absorb(rows)

    def load_state(self, d):
        rows = d.get("pair")
        if rows is None:
            rows = {"lo": np.zeros(0, np.int64), "hi": np.zeros(0, np.int64),
                    "ft": np.zeros((0, 3)), "d0": np.zeros((0, 3)),
                    "slip": np.zeros(0, bool)}
        self.table.install(rows)
        self.table.e_dissipated = float(d.get("global", {}).get("e_dissipated", 0.0))


@dataclass(frozen=True)
class Friction(Effect):
    """Coulomb friction with a shear spring between unbonded touching particles.

    Parameters
    ----------
    k_n : float [force / length]   normal contact stiffness
    k_s : float [force / length]   shear spring stiffness
    mu_s : float [1]               static friction coefficient (>= mu_d)
    mu_d : float [1]               dynamic (sliding) friction coefficient
    tags : None or tuple of int    particles this law applies to (both of a pair)
    """
    k_n: float
    k_s: float
    mu_s: float
    mu_d: float
    tags: Optional[tuple] = None
    kind: ClassVar[str] = "pair"
    history: ClassVar[bool] = True
    Runtime: ClassVar[type] = FrictionRuntime

    def __post_init__(self):
        object.__setattr__(self, "k_n", positive("Friction.k_n", self.k_n))
        object.__setattr__(self, "k_s", positive("Friction.k_s", self.k_s))
        for name in ("mu_s", "mu_d"):
            v = number(f"{self.name}.{name}", getattr(self, name))
            if not (v >= 0 and np.isfinite(v)):
                raise ValueError(f"{self.name}.{name} must be a finite number >= 0, "
                                 f"got {v!r}")
            object.__setattr__(self, name, v)
        if self.mu_d > self.mu_s:
            raise ValueError(f"Friction.mu_d = {self.mu_d} exceeds mu_s = {self.mu_s}: the "
                             "dynamic coefficient cannot be above the static one")
        object.__setattr__(self, "tags", as_tags(self.tags, "Friction.tags"))

    @classmethod
    def example(cls):
        """A block of slightly overlapping polydisperse spheres."""
        from .examples import example_block
        return (example_block(rotational=cls.rotational),
                [cls(k_n=2.0, k_s=1.0, mu_s=0.6, mu_d=0.4)])


@dataclass(frozen=True)
class RotationalFriction(Friction):
    """:class:`Friction` between rotational particles (ESyS RotFriction, lsm-physics.md
    1.5): the shear spring follows the relative motion of the two material points at the
    contact point ``x_c = x_i + R_i/(R_i + R_j) d``, i.e. translation plus the rotation of
    each particle (``phi x lever``, from the change of its quaternion since the last
    committed step), and the tangential force exerts the torques ``l_i x F_t`` and
    ``l_j x (-F_t)``. Sliding moves the contact points apart (spring, Coulomb limit,
    dissipation); pure rolling moves them together and exerts nothing (no rolling
    resistance). Needs rotational particles (``lattice.add_rotation``) and
    ``ase_lsm.md.RotationalVerlet``. Parameters as :class:`Friction`.
    """
    rotational: ClassVar[bool] = True
