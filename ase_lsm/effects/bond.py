"""Elastic bond with brittle failure: eq. (1) of Abe, Place & Mora (2004).

.. math::  \\mathbf F_i = k\\,(r_{ij} - r_0)\\,\\mathbf e_{ij}, \\qquad
           E = \\tfrac12 k (r_{ij} - r_0)^2 \\quad (r_{ij} \\le r_\\mathrm{cut}\\, r_0)

with :math:`\\mathbf e_{ij}` the unit vector from i to j. The bond breaks, irreversibly,
the first time its length exceeds :math:`r_\\mathrm{cut} r_0`; afterwards the pair
interacts only through :class:`~ase_lsm.effects.Repulsion` (if listed).

Conventions (differences from ESyS-Particle's NRotBond are deliberate, see
docs/physics.md): the rest length r0 of each bond is its length when the bonds are made,
so a sample starts stress-free (ESyS uses R_i + R_j); ``k`` is used as given, with no
geometric "scaling"; ``r_cut`` is the breaking length as a multiple of r0 (ESyS's
``breakDistance`` is the strain r_cut - 1).
"""
from dataclasses import dataclass
from typing import ClassVar, Optional

import numpy as np

from .base import Effect, Runtime, Springs, add_ends, positive, unrolled
from .selection import as_tags
from ..kernels.bond_loop import (bond_kernel, bond_lengths, intact_reach,
                                 longest_unbreakable)
from ..state.bonds import BondTable, COLUMNS, compact, filled, wide_steps
from ..state.neighbors import check_rows, touching_pairs


class BondRuntime(Runtime):
    """The bond table and the breaks staged by the last evaluation (ElasticBond).

    State: ``table`` (:class:`~ase_lsm.state.BondTable`, bond-keyed: COLUMNS);
    global ``energy_released`` (elastic energy handed over by committed breaks) and
    ``n_broken`` (broken bonds in the whole system; under MPI a boundary bond is held
    by two ranks, so counts are kept globally, never summed from tables).
    Staged (transient): ``staged`` (rows found beyond breaking), ``staged_each``
    (their released energies), ``staged_energy``/``staged_count`` (weighted local
    sums; global after the reduction), and ``_positions`` (the rows, box and
    periodicity of the last evaluation, where a table that cannot break measures
    its committed lengths: an evaluation of an unrolled copy, for the per-particle
    stresses, or a peek must not leave its own there).
    """
    transient = ("staged", "staged_each", "staged_energy", "staged_count",
                 "_positions")
    #: extra per-bond columns a subclass keeps on the table (RotationalBond)
    extra_columns = ()
    #: cost of an intact bond in a step (balance="work"), nanoseconds of the
    #: reference machine (``bench balance --costs``, two runs: 4.0-5.0 ns)
    bond_ns = 4.5

    def __init__(self, effect):
        super().__init__(effect)
        self.table = None
        self.energy_released = 0.0
        self.n_broken = 0
        self.n_bonds = 0
        self.inf_len = 0.0       # longest intact unbreakable bond at the last rebuild
        self._can_break_of = None      # (the table table_can_break decided for)
        self._can_break = True
        # (x, box, per) of the last evaluation of an unbreakable table, while its
        # rows are those it was evaluated on (else None)
        self._positions = None
        #: did the last evaluation write the z column of the forces? (the planar
        #: loop of a 2D model does not: the calculator then skips zeroing it)
        self.writes_z = True
        self._shared = False     # break columns handed out by state() uncopied
        self._broken = None      # the kernel's output buffer of rows beyond breaking
        self._clear()

    def _clear(self):
        self.staged = np.zeros(0, dtype=np.int64)
        self.staged_each = np.zeros(0)
        self.staged_energy = 0.0
        self.staged_count = 0.0

    # ----------------------------------------------------------- preparation
    def prepare(self, ctx):
        if self.table is None:
            self.table = self._build(ctx)
            self.made_table(ctx)
            self._measure(ctx)
            t = self.table
            # (a bond with a ghost end is held by two ranks: half a bond on each)
            w = np.where((t.i < ctx.n_local) & (t.j < ctx.n_local), 1.0, 0.5)
            self.n_bonds = int(round(ctx.reduce([w.sum()])[0]))
            self.n_broken = 0
            t.totals = (self.n_bonds, self.n_broken)
        else:
            self.check_table()
        self._check_periodic(ctx)

    def add_work(self, w, n_local):
        t = self.table
        if t is None or not len(t):
            return
        add_ends(w, t.i, t.j, self.bond_ns, on=t.intact)

    def made_table(self, ctx):
        """Hook: a new table was made from the rows of ``ctx`` (frames, ...)."""

    def check_table(self):
        """Hook: an existing (restored) table is usable."""

    def rows_changed(self, ctx):
        self._positions = None      # (the table's rows are about to change)
        t = self.table
        if t is None:
            return
        if len(ctx.x) > ctx.n_local:
            try:
                t.localize(ctx.ids, allow_missing=~t.intact)
            except ValueError as err:
                raise ctx.error(
                    f"an intact bond's far end is not within the ghost halo "
                    f"{ctx.halo:.6g}: {err} A bond stretched beyond the halo between "
                    "two rebuilds (time step too large or unstable run)") from None
        else:
            t.localize(ctx.ids)
        self._measure(ctx)

    def _measure(self, ctx):
        """Longest intact unbreakable bond of this process now: the next halo's bond
        reach."""
        t = self.table
        if self.effect.r_cut is None:
            # (this process's rows only: every use of the reach is the maximum
            # over all processes, reduced where the halo is decided, so no
            # collective is needed here)
            self.inf_len = float(longest_unbreakable(ctx.x, t.i, t.j, t.intact,
                                                     t.r_break, ctx.box, ctx.per))

    def _build(self, ctx):
        """The bond table of the rows of ctx.x; with ghost rows (n_local < rows) only
        bonds with at least one end in the first n_local rows are kept."""
        x, r, ids, n_local = ctx.x, ctx.radius, ctx.ids, ctx.n_local
        calc = ctx.calc
        if calc.bond_pairs is None:
            pairs = touching_pairs(x, r, ctx.box, ctx.per, calc.bond_tol)
            within = self.effect.within
            if within is not None and len(pairs):
                tags = ctx.tags
                group = np.full(int(max(tags.max(), 0)) + 1, -1)
                for g, members in enumerate(within):
                    group[[t for t in members if t <= tags.max()]] = g
                gt = np.where(tags >= 0, group[np.maximum(tags, 0)], -1)
                gi, gj = gt[pairs[:, 0]], gt[pairs[:, 1]]
                pairs = pairs[(gi == gj) & (gi >= 0)]
            if n_local < len(x) and len(pairs):
                pairs = pairs[np.minimum(pairs[:, 0], pairs[:, 1]) < n_local]
            if len(ids) < 2 or bool(np.all(ids[1:] > ids[:-1])):
                # increasing ids: the search's (i, j)-sorted pairs are already the
                # table's (id_i, id_j) order (no sort, no temporaries of its size)
                table = BondTable(ids[pairs[:, 0]], ids[pairs[:, 1]], 0.0,
                                  self.effect.k, np.inf, ordered=True)
                del pairs
                return self._finish_table(ctx, table)
            id_pairs = np.stack([ids[pairs[:, 0]], ids[pairs[:, 1]]], axis=1) \
                if len(pairs) else np.zeros((0, 2), dtype=np.int64)
        else:
            id_pairs = calc.bond_pairs
            if n_local < len(x):
                mine = np.isin(id_pairs, ids[:n_local]).any(axis=1)
                id_pairs = id_pairs[mine]
        # rows sorted by (id_i, id_j): the bond loop then walks memory nearly in order
        lo = np.minimum(id_pairs[:, 0], id_pairs[:, 1])
        hi = np.maximum(id_pairs[:, 0], id_pairs[:, 1])
        order = np.lexsort((hi, lo))
        id_pairs = np.stack([lo[order], hi[order]], axis=1)
        table = BondTable(id_pairs[:, 0], id_pairs[:, 1], 0.0, self.effect.k, np.inf)
        return self._finish_table(ctx, table)

    def _finish_table(self, ctx, table):
        """Localize a new table and measure its rest lengths (stress-free start)."""
        x, ids, n_local = ctx.x, ctx.ids, ctx.n_local
        eff = self.effect
        try:
            table.localize(ids)
        except ValueError as err:
            if n_local < len(x):
                raise ValueError(
                    f"{err} (with explicit bonds under MPI both ends must lie within "
                    f"the initial ghost halo {ctx.halo:.6g} of each other's "
                    "subdomain)") from None
            raise
        r0 = table.r0
        bond_lengths(x, table.i, table.j, ctx.box, ctx.per, r0)
        if np.any(r0 == 0):
            b = np.flatnonzero(r0 == 0)[0]
            raise ValueError(f"bond ({table.id_i[b]}, {table.id_j[b]}) joins two "
                             "coincident particles (distance 0): move them apart")
        if eff.r_cut is None:
            table.r_break[:] = np.inf
        else:
            np.multiply(r0, eff.r_cut, out=table.r_break)
        self._hold_unbreakable(table)
        return table

    #: does the loop write ``r_now`` at every evaluation, also for a table that
    #: cannot break? (RotationalBond's does; ElasticBond's records the lengths only
    #: for the energy accounting of breaks)
    lengths_always = False

    def records_no_lengths(self, t):
        """Does the loop of table ``t`` leave ``r_now`` unwritten (a table that
        cannot break, of a loop that records lengths for breaks only)?"""
        return not self.lengths_always and not self.table_can_break(t)

    def _hold_unbreakable(self, t):
        """A table none of whose bonds can break pays nothing for breaking: its
        breaking lengths (inf) and the lengths of the last evaluation (NaN, never
        recorded by its loop) are held as one value each (no memory: 16 B per
        bond, ~93 B per particle of a 3D lattice), and so are the committed
        lengths while none is known (a loaded state keeps its measured ones)."""
        if not self.records_no_lengths(t):
            return
        n = len(t)
        t.r_break = compact(t.r_break, n)
        t.r_now = filled(n, np.nan, np.float64)
        if not np.isfinite(t.r_prev).any():
            t.r_prev = filled(n, np.nan, np.float64)

    def _check_periodic(self, ctx):
        t = self.table
        per = ctx.per
        if not per.any() or len(t) == 0:
            return
        lmin = ctx.box[per].min()
        reach = np.where(np.isfinite(t.r_break), t.r_break, t.r0).max()
        if reach >= 0.5 * lmin:
            raise ValueError(f"a bond can reach {reach:.6g}, at least half the periodic "
                             f"cell length {lmin:.6g}: enlarge the periodic box")

    # -------------------------------------------------------------- evaluation
    def evaluate(self, ctx):
        t = self.table
        broken = self._broken
        room = self.break_room(len(t))
        if broken is None or len(broken) != room:
            # (the kernel writes the rows it finds beyond breaking here: kept
            # between steps, not allocated by each)
            check_rows(len(t), "bonds")
            broken = self._broken = np.empty(room, dtype=np.int32)
        e, nb, bad = self._loop(ctx, t, broken)
        if bad >= 0:
            raise ctx.error(f"bonded particles {t.id_i[bad]} and {t.id_j[bad]} "
                            "(global ids) are at the same position: the run has "
                            "collapsed; reduce the time step or check the setup")
        if nb <= len(broken):
            staged = broken[:nb].astype(np.int64)
        else:
            # more breaks than the buffer holds (a cascade): the same rows in the
            # same (table) order, from the lengths the loop recorded
            staged = np.flatnonzero(t.intact & (t.r_now > t.r_break))
        self.staged = staged
        self.staged_count = float(len(staged))
        if len(staged):
            n_local = ctx.n_local
            si, sj = t.i[staged], t.j[staged]
            # weight 1/2 for a bond with a ghost end: it is staged on both ranks
            w = np.where((si < n_local) & (sj < n_local), 1.0, 0.5)
            self.staged_each = self.break_energy(ctx, staged)
            self.staged_energy = float(np.sum(w * self.staged_each))
            if n_local < len(ctx.x):
                self.staged_count = float(w.sum())
            intact = t.intact.copy()
            intact[staged] = False
            ctx.intact = intact
        else:
            self.staged_energy = 0.0
            ctx.intact = t.intact
        return e

    def break_room(self, n):
        """Rows of the loop's break buffer for a table of ``n`` bonds (int32, kept
        between steps): ElasticBond's loops write that many breaks of one
        evaluation and count the rest, which :meth:`evaluate` then finds from the
        recorded lengths, so the buffer need not hold every bond (4 B per bond:
        23 B per particle of a 3D rock)."""
        return min(n, 1024 + n // 64)

    def _loop(self, ctx, t, broken):
        # a 2D model keeps every particle at one z (validated, and the integrators
        # never move z): the planar kernel skips z, bit-identical to the 3D one;
        # without tallies, the loop without any tally code; for a table that cannot
        # break, the loop that neither tests breaks nor records lengths
        planar = ctx.dim == 2 and not ctx.per[2]
        self.writes_z = not planar
        can_break = self.table_can_break(t)
        # (a table that cannot break measures its lengths when a state is taken,
        # from the positions of its last evaluation)
        self._positions = None if can_break else (ctx.x, ctx.box, ctx.per)
        loop = bond_kernel(planar, ctx.want_energy or ctx.want_e_atom or ctx.want_vir,
                           can_break, ctx.want_e_atom or ctx.want_vir)
        return loop(ctx.x, t.i, t.j, t.r0, t.column("k"), t.r_break, t.intact, ctx.box,
                    ctx.per, ctx.f, ctx.e_atom, ctx.want_e_atom, ctx.vir,
                    ctx.want_vir, broken, ctx.n_local, t.r_now, ctx.want_energy)

    def table_can_break(self, t):
        """Can a bond of table ``t`` break (a breaking length below inf)? Decided
        once per table (``r_break`` is not written after the table is made). A table
        that cannot break does not record its lengths at each evaluation (``r_now``,
        ``r_prev``: the energy accounting of breaks reads them); its state measures
        them instead (:meth:`state`)."""
        if self._can_break_of is not t:
            self._can_break = bool(np.any(t.r_break < np.inf))
            self._can_break_of = t
        return self._can_break

    def break_energy(self, ctx, staged):
        """Elastic energy breaking bonds hand over, as velocity Verlet sees it.

        A bond that acted at the previous step (stretch s_p = r_p - r0) and is gone at
        this one (stretch s = r - r0) gave the particles only half a kick of its last
        force, so the energy leaving the elastic reservoir is
        k/2 s_p^2 + k/2 s_p (r - r_p) = k/2 s_p s; counting it so keeps the energy
        budget at O(dt^2) (counting k/2 s^2 leaves an O(dt) error per break).
        Without a previous step, k/2 s^2.
        """
        t = self.table
        k = t.column("k")[staged]
        r = t.r_now[staged]
        rp = t.r_prev[staged]
        s = r - t.r0[staged]
        sp = rp - t.r0[staged]
        return np.where(np.isfinite(rp), 0.5 * k * sp * s, 0.5 * k * s * s)

    def can_break(self):
        """Can a bond of this effect break? (ElasticBond: a breaking length r_cut.)
        An unbreakable table stages nothing, so it has nothing to sum over ranks."""
        return getattr(self.effect, "r_cut", True) is not None

    def reduce_local(self):
        if not self.can_break():
            return []
        return [self.staged_energy, self.staged_count]

    def reduce_set(self, values):
        self.staged_energy, self.staged_count = float(values[0]), float(values[1])

    def commit(self, step):
        t = self.table
        t.r_prev, t.r_now = t.r_now, t.r_prev
        if t.r_now.flags.writeable and self.records_no_lengths(t):
            # (a loaded state's measured lengths, swapped out: the loop of a table
            # that cannot break records none, its state measures them)
            t.r_now = filled(len(t), np.nan, np.float64)
        self.swap_buffers(t)
        # (int32 steps until one does not fit: every rank commits the same step)
        t.break_step = wide_steps(t.break_step, step)
        if len(self.staged) and (self._shared or not t.break_step.flags.writeable
                                 or not t.e_released.flags.writeable):
            # copy on write: a state() handed these columns out without copying,
            # or the break records are still one value (the first break)
            t.intact, t.break_step, t.e_released = (
                t.intact.copy(), t.break_step.copy(), t.e_released.copy())
            self._shared = False
        if len(self.staged):
            t.intact[self.staged] = False
            t.break_step[self.staged] = step
            t.e_released[self.staged] = self.staged_each
        # (under MPI the staged energy and count are global sums, also on ranks
        # staging none)
        self.energy_released += self.staged_energy
        self.n_broken += int(round(self.staged_count))
        t.totals = (self.n_bonds, self.n_broken)
        self._clear()

    def swap_buffers(self, t):
        """Hook: per-bond buffers swapped at commit (RotationalBond energies)."""

    def discard(self):
        self._clear()

    def stash(self):
        out = super().stash()
        if self.table is not None:
            cols = {c: getattr(self.table, c)
                    for c in ("r_now",) + self.evaluated_columns}
            # (a column held as one value is not written: kept as it is)
            out["_cols"] = {c: v.copy() if v.flags.writeable else v
                            for c, v in cols.items()}
        return out

    #: per-bond columns the kernel writes at every evaluation (besides r_now)
    evaluated_columns = ()

    def unstash(self, saved):
        saved = dict(saved)
        cols = saved.pop("_cols", None)
        super().unstash(saved)
        if cols is not None and self.table is not None:
            for c, v in cols.items():
                cur = getattr(self.table, c)
                if cur.shape == v.shape and cur.flags.writeable:
                    cur[...] = v

    def pair_forces(self, ctx):
        t = self.table
        if t is None or not len(t):
            return None
        i, j = t.i, t.j
        c2 = unrolled(ctx, i, j)
        saved = self.stash()
        t.i = np.arange(0, 2 * len(t), 2, dtype=np.int64)
        t.j = t.i + 1
        try:
            self.evaluate(c2)
        finally:
            t.i, t.j = i, j
            self.unstash(saved)
        return i, j, c2.f[0::2]

    # -------------------------------------------------------------- protocol
    def reach(self, ctx):
        """Bond reach [length]: the largest breaking length of an intact breakable
        bond, or for unbreakable bonds the longest one at the last rebuild plus a skin;
        before the table exists, the bond search range 2 R_max (1 + bond_tol)."""
        t = self.table
        if t is None:
            return 2.0 * ctx.r_max * (1.0 + ctx.calc.bond_tol)
        reach, unbreakable = intact_reach(t.intact, t.r_break)
        if unbreakable:
            reach = max(reach, self.inf_len + ctx.skin)
        return float(reach)

    def springs(self, ctx):
        t = self.table          # (the table's columns, no copies: rows = intact)
        return [Springs("pairwise", t.i, t.j, kn=t.column("k"), ks=0.0, kbt=0.0,
                        rows=t.intact)]

    #: columns never written after the table is made: a state shares them (no copy)
    static_columns = ("id_i", "id_j", "r0", "k", "r_break")
    #: columns written only when a bond breaks: shared too, copied at the next break
    #: (copy on write, :meth:`commit`)
    break_columns = ("intact", "break_step", "e_released")

    def state(self):
        t = self.table
        if t is None:
            return {"global": self._globals()}
        shared = self.static_columns + self.break_columns
        self._shared = True
        # (r_now is an output of the last evaluation, rewritten by the next one)
        cols = {c: (t.column(c) if c in shared else self._committed_lengths(t)
                    if c == "r_prev" else getattr(t, c).copy())
                for c in COLUMNS + self.extra_columns if c != "r_now"}
        return {"global": self._globals(), "bond": cols}

    def _committed_lengths(self, t):
        """``r_prev``: recorded by the evaluations of a table that can break; for one
        that cannot, measured at the positions of its last evaluation (between
        steps: the committed ones), the same numbers the loop would have recorded."""
        pos = self._positions
        # (None after the table's rows changed or a state was loaded, until the
        # next evaluation: then the column as it is, recorded or loaded)
        if pos is None or self.table_can_break(t):
            return t.r_prev.copy()
        out = np.empty(len(t))
        bond_lengths(pos[0], t.i, t.j, pos[1], pos[2], out)
        out[~t.intact] = np.nan         # (the loop measures intact bonds only)
        return out

    def _globals(self):
        return {"energy_released": float(self.energy_released),
                "n_broken": int(self.n_broken), "n_bonds": int(self.n_bonds),
                "has_table": self.table is not None}

    def load_state(self, d):
        self._positions = None
        g = d.get("global", {})
        self.energy_released = float(g.get("energy_released", 0.0))
        self.n_broken = int(g.get("n_broken", 0))
        self.n_bonds = int(g.get("n_bonds", 0))
        self._clear()
        cols = d.get("bond")
        if cols is None or not g.get("has_table", True):
            self.table = None
            return
        missing = [c for c in COLUMNS + self.extra_columns
                   if c not in cols and c != "r_now"]
        if missing:
            raise ValueError(f"{self.effect.name} state lacks bond columns {missing}")
        # (copies every column; a break record whose rows are all unset is held
        # as one value)
        t = BondTable.from_columns(cols)
        self._shared = False
        for c in self.extra_columns:
            # a column the table writes is copied (the state must stay as it was:
            # it may be loaded again); a static one is shared, as state() shares it
            v = cols[c]
            setattr(t, c, np.ascontiguousarray(v) if c in self.static_columns
                    else np.array(v, order="C"))
        t.totals = (self.n_bonds, self.n_broken)
        self.table = t
        # the first ghost halo must reach the longest intact unbreakable bond: its
        # length at the last committed step (measured again at the next rebuild)
        inf = t.intact & ~np.isfinite(t.r_break) & np.isfinite(t.r_prev)
        self.inf_len = float(t.r_prev[inf].max()) if inf.any() else 0.0
        self._hold_unbreakable(t)


@dataclass(frozen=True)
class ElasticBond(Effect):
    """Linear elastic bond between bonded particle pairs.

    Parameters
    ----------
    k : float [force / length]
        Bond stiffness.
    r_cut : float or None [1]
        Breaking length as a multiple of the rest length, >= 1; None = unbreakable.
    within : None, tuple of int, or tuple of tuples of int
        Default bond search only: bond only pairs inside one group. ``(1, 2)`` bonds
        particles tagged 1 to each other and 2 to each other (two plates, each bonded
        internally, not to each other); ``((1, 4), (2, 5))`` makes tags 1 and 4 one
        group (a plate and its driven boundary layer) and 2 and 5 another.
    """
    k: float
    r_cut: Optional[float] = None
    within: Optional[tuple] = None
    kind: ClassVar[str] = "bond"
    Runtime: ClassVar[type] = BondRuntime

    def __post_init__(self):
        object.__setattr__(self, "k", positive("ElasticBond.k", self.k))
        if self.r_cut is not None:
            rc = positive("ElasticBond.r_cut", self.r_cut)
            if rc < 1.0:
                raise ValueError(
                    f"ElasticBond.r_cut = {self.r_cut!r} is below 1: r_cut is the breaking "
                    "length as a multiple of the rest length (e.g. 1.05 breaks at 5% "
                    "strain), so it must be >= 1")
            object.__setattr__(self, "r_cut", rc)
        object.__setattr__(self, "within", _groups(self.within))

    @classmethod
    def example(cls):
        """A bonded polydisperse block (bonds far from breaking)."""
        from .examples import example_block
        return example_block(), [cls(k=3.0, r_cut=1.5)]


def _groups(within):
    """Normalise ``within`` to a tuple of sorted tag tuples (one per group) or None."""
    if within is None:
        return None
    if not isinstance(within, (tuple, list)) or not within:
        raise TypeError(f"ElasticBond.within must be a tuple of tags or of tag tuples, "
                        f"got {within!r}")
    groups = []
    for g in within:
        groups.append(as_tags(g, "ElasticBond.within"))
    flat = [t for g in groups for t in g]
    if len(flat) != len(set(flat)):
        raise ValueError(f"ElasticBond.within: a tag is in two groups: {within!r}")
    return tuple(groups)
