"""The effect protocol: parameters, and the runtime half that owns an effect's state.

An effect is two objects:

* the **effect** itself, a frozen dataclass of parameters that a scene lists
  (``ElasticBond(k=1.0, r_cut=1.05)``). It is hashable, compared by value, saved in
  checkpoints with :meth:`Effect.todict`, and knows its ``kind``;
* its **runtime** (:class:`Runtime`, made by the calculator with
  ``effect.runtime()``), which owns everything the effect keeps between evaluations
  (a bond table, contact history, a wall's position, ...) and answers the hooks below.
  The framework (calculator, parallel calculator, guard, checkpoints) iterates over
  runtimes and never names an effect (the design of a LAMMPS fix's ``pack_exchange``
  / ``pack_restart``, or a HOOMD force that owns its state).

Kinds and evaluation order (kept fixed so sums do not change): ``bond`` (one per
scene, owns the bond table), ``pair`` (contact laws over the shared Verlet pair list,
in scene order), ``particle`` (body forces), ``wall``, and ``integrator`` (damping,
applied by :mod:`ase_lsm.md`; no force).

Runtime hooks (all optional except ``evaluate`` for force effects)
------------------------------------------------------------------
``prepare(ctx)``
    particles, cell, radii, tags or ids changed: (re)build the state against them.
``rows_changed(ctx)``
    the rows the kernels see changed (serial: after ``prepare``; MPI: after every
    ghost rebuild): re-derive local indices from global ids.
``pairs_rebuilt(ctx)`` / ``relink(ctx)``
    pair laws: the pair list was rebuilt (re-attach history by id pair) / the pair
    list or the bond table changed (recompute which pair rows the law governs).
``evaluate(ctx) -> float``
    add forces (and torques) into ``ctx.f`` (``ctx.tq``), energy and virial where
    asked, stage proposals (breaks, new contact history); returns the energy.
    Never changes committed state: ASE evaluates at trial positions too.
``finish(ctx)``
    after the evaluation's reduction (MPI: global values): e.g. book wall work.
``commit(step)`` / ``discard()``
    make the staged proposals permanent (once per step) / drop them.
``reach(ctx) -> float`` [length]
    how far this effect's interactions reach: the halo and cell size take the maximum.
``springs(ctx) -> list of Springs``
    stiffness for the time-step bound (:mod:`ase_lsm.stability`); nonlinear laws give
    a tangent stiffness, never 0.
``reduce_local() -> list`` / ``reduce_set(values)``
    per-evaluation scalars to be summed over ranks (serial: the values themselves).
``agree() -> list``
    values that must be identical on every rank (a wall's position).
``inputs_changed() -> bool``
    an input that is not in the Atoms changed since the last evaluation (a wall was
    moved): the cache is stale ("walls" change).
``state() -> dict`` / ``load_state(d)`` / ``loaded(d)``
    the committed state as blocks keyed by global ids, exact round trip::

        {"global": {name: value},                  # the same on every rank
         "bond": {"id_i", "id_j", columns...},     # one row per bond
         "pair": {"lo", "hi", columns...},         # one row per contact (lo < hi),
                                                   # in any order
         "particle": {"id", columns...}}           # one row per particle

    Checkpoints store and gather these blocks, MPI migration sends the rows that
    touch leaving particles, the guard snapshots them: ``state.rows`` merges and
    filters blocks by key kind, whatever the effect.
``migrates_rows`` / ``state_touching(kind, ids)`` / ``receive_rows(kind, blocks)``
    a runtime whose state blocks can move piecewise lists their kinds in
    ``migrates_rows`` (default none) and answers the two calls: the rows of that
    kind touching the global ``ids`` (a block as in ``state()``), and rows received
    (the rows a neighbour sent; one of them may be a row held here too, identical
    since both holders evaluated it). An MPI migration then moves only the rows
    that travel, instead of exporting every block with ``state()`` and installing
    the result with ``load_state()`` (a contact table of tens of thousands of rows,
    at every rebuild: ``FrictionRuntime``). The kinds listed must be every kind
    its ``state()`` holds (checked at each full preparation, which still exports
    and installs), and each must tolerate rows the rank no longer needs until the
    next ``pairs_rebuilt`` drops them (``pair``: the remap attaches what the new
    pair list names).
``pair_forces(ctx) -> (i, j, f)`` or None
    per-interaction forces (on row i, from row j; -f on j), for per-particle
    stresses: the bond and pair runtimes evaluate their own kernel on an "unrolled"
    copy with two rows per interaction (same arithmetic), nothing is staged.
``add_work(w, n_local)``
    MPI load balancing by work (``distribute(balance="work")``): add this effect's
    cost of a step to ``w``, the weights of the first ``n_local`` rows, in
    nanoseconds of the reference machine (``ase_lsm.bench balance --costs``
    measures them); an interaction's cost is split between its two ends
    (:func:`add_ends`). Default: nothing (a cost that every particle has is in the
    particle's own weight).
``transient``
    names of attributes holding the last evaluation's outputs and staged proposals;
    :meth:`Runtime.stash` / :meth:`Runtime.unstash` copy them for an evaluation that
    must leave no trace (``calc.peek``).
``energy_released``, ``energy_dissipated``, ``n_broken``
    committed global counters (0 unless the effect has them).

``Effect.example()`` returns a small scene (Atoms and effects) for the contract suite
(tests/effects/test_contract.py): adding an effect's example is all it takes to have
it checked.

Subclasses are filed in ``Effect.registry`` by class name (for ``todict()`` round
trips, checkpoints and the contract tests).
"""
from dataclasses import dataclass, fields, asdict
from typing import ClassVar
import math
import numbers

import numpy as np

from ..kernels.domain import add_end_costs


def positive(name, value, allow_inf=False):
    """Validate a positive parameter and return it as float."""
    v = number(name, value)
    if not (v > 0) or (math.isinf(v) and not allow_inf) or math.isnan(v):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v


def number(name, value):
    """A real number (Python or numpy scalar) as float; TypeError otherwise."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        if not (isinstance(value, np.ndarray) and value.ndim == 0
                and np.issubdtype(value.dtype, np.number)):
            raise TypeError(f"{name} must be a number, got {value!r}")
    return float(value)


class Springs:
    """Linearised stiffness of an effect for the Gershgorin time-step bound.

    ``kind`` ``"pairwise"``: rows (i, j) with normal ``kn``, shear ``ks`` [force /
    length], rotational ``kbt`` [force length] stiffness and lever arms ``li``, ``lj``
    [length] (the contact point's distance from each centre), indices into the
    evaluated rows; ``"contact"``: the same over the pair list rows, for rows not
    joined by an intact bond (a bonded row counts as the bond or its contact, the
    stiffer); ``"particle"``: ``i`` with ``kn`` a spring to a fixed frame.
    ``rows`` (optional, pairwise): a bool mask of the rows of ``i, j, kn`` that
    count (so a table's own columns are passed without copies); ``li``/``lj`` None:
    the radii of the two particles.
    """
    __slots__ = ("kind", "i", "j", "kn", "ks", "kbt", "li", "lj", "rows")

    def __init__(self, kind, i, j=None, kn=0.0, ks=0.0, kbt=0.0, li=None, lj=None,
                 rows=None):
        self.kind, self.i, self.j = kind, i, j
        self.kn, self.ks, self.kbt, self.li, self.lj = kn, ks, kbt, li, lj
        self.rows = rows


class Context:
    """What one evaluation hands to the effects.

    Rows ``[:n_local]`` are the particles this process owns, further rows ghost copies
    (domain decomposition); serially ``n_local`` is the number of particles.

    Attributes: ``x`` (rows, 3) positions, ``radius``, ``ids`` (global), ``tags``,
    ``masses`` (local rows), ``q`` orientations (rotational scenes) and ``q_ref``
    (orientations at the last committed step), ``dq`` (each row's rotation since
    then, ``R(q) R(q_ref)^T`` as unit quaternions, when the integrator measured it in
    its drift; else None), ``f``, ``tq`` (rows, 3) force and
    torque buffers, ``e_atom`` (per-row energies, if ``want_e_atom``), ``vir`` (6,)
    virial (if ``want_vir``), ``box``, ``per``, ``dim``, ``nlist`` and ``pb`` (pair
    list, pair row -> bond row or -1), ``intact`` (bond rows intact after this
    evaluation's staging), ``still`` (particles have not moved since the last
    evaluation), ``at_committed`` (positions and orientations are those of the
    evaluation whose proposals were committed last: a law with history hands back
    the committed state's forces as they are), ``calc`` (the calculator: its
    public parameters),
    ``reduce(values, op)`` (a collective sum/max over ranks; serial: identity),
    ``error(message)`` (the LSMError to raise, naming the rank under MPI), ``r_max``
    and ``skin`` (global largest radius, Verlet skin), ``halo`` (MPI ghost halo or
    None), ``pair_runtimes`` (the scene's contact laws, for a bond's break energy),
    ``want_stresses`` and ``want_energy`` (False: the caller needs forces only, so an
    effect may skip its energy sum and return anything; the calculator discards it.
    Staged state, dissipation and break energies are always computed).
    """

    def __init__(self, **kw):
        self.want_energy = True
        self.dq = None
        self.at_committed = False
        self.__dict__.update(kw)


def unrolled(ctx, i, j):
    """A copy of ``ctx`` whose rows are, per interaction k, its two particles at rows
    2k and 2k+1 (all local, fresh force buffers, no energies or virial asked): running
    an effect's kernel on it gives each interaction's own forces."""
    rows = np.empty(2 * len(i), dtype=np.int64)
    rows[0::2] = i
    rows[1::2] = j
    kw = dict(ctx.__dict__)
    kw.update(x=np.ascontiguousarray(ctx.x[rows]),
              radius=np.ascontiguousarray(ctx.radius[rows]),
              ids=ctx.ids[rows], tags=ctx.tags[rows], n_local=len(rows),
              f=np.zeros((len(rows), 3)), tq=np.zeros((len(rows), 3)),
              e_atom=np.zeros(1), want_e_atom=False, vir=np.zeros(6),
              want_vir=False)
    if ctx.q is not None and len(ctx.q):
        kw["q"] = np.ascontiguousarray(ctx.q[rows])
    if ctx.q_ref is not None and len(ctx.q_ref):
        kw["q_ref"] = np.ascontiguousarray(ctx.q_ref[rows])
    kw["dq"] = None if ctx.dq is None else np.ascontiguousarray(ctx.dq[rows])
    return Context(**kw)


class Runtime:
    """Base class of an effect's runtime half (see the module docstring)."""

    #: attributes holding the last evaluation's outputs and staged proposals
    transient = ()

    def __init__(self, effect):
        self.effect = effect

    # the default hooks do nothing -------------------------------------------------
    def prepare(self, ctx):
        pass

    def rows_changed(self, ctx):
        pass

    def pairs_rebuilt(self, ctx):
        pass

    def relink(self, ctx):
        pass

    def evaluate(self, ctx):
        return 0.0

    def finish(self, ctx):
        pass

    def commit(self, step):
        pass

    def discard(self):
        pass

    def reach(self, ctx):
        return 0.0

    def springs(self, ctx):
        return []

    def reduce_local(self):
        return []

    def reduce_set(self, values):
        pass

    def agree(self):
        return []

    def pair_forces(self, ctx):
        return None

    def add_work(self, w, n_local):
        pass

    def inputs_changed(self):
        return False

    def state(self):
        return {}

    def load_state(self, d):
        pass

    #: state kinds moved by rows at an MPI migration (see the module docstring)
    migrates_rows = ()

    def state_touching(self, kind, ids):
        raise NotImplementedError

    def receive_rows(self, kind, blocks):
        raise NotImplementedError

    def loaded(self, d):
        """After the framework re-evaluated a loaded state ``d``: put back the last
        outputs it recorded that an evaluation now would not reproduce."""

    @property
    def part_name(self):
        """Key of this effect's energy in ``results["energy_contributions"]``."""
        return self.effect.name

    energy_released = 0.0
    energy_dissipated = 0.0
    n_broken = 0

    # peek support --------------------------------------------------------------
    def stash(self):
        """Copies of the ``transient`` attributes (arrays copied)."""
        return {k: _copy(getattr(self, k)) for k in self.transient if hasattr(self, k)}

    def unstash(self, saved):
        for k, v in saved.items():
            cur = getattr(self, k, None)
            if (isinstance(v, np.ndarray) and isinstance(cur, np.ndarray)
                    and cur.shape == v.shape and cur.dtype == v.dtype):
                cur[...] = v        # in place: buffers may be shared views
            else:
                setattr(self, k, v)


_ALL = np.zeros(0, dtype=np.bool_)


def add_ends(w, i, j, cost, on=None):
    """Add ``cost / 2`` to ``w`` at each end row of the interactions ``(i, j)`` (those
    with ``on`` nonzero, if given) that is one of ``w``'s rows (under MPI the first
    ``len(w)`` rows are the local ones: a ghost end's half is counted by its
    owner)."""
    m = len(i)
    add_end_costs(w, i, j, _ALL if on is None else on[:m], m, 0.5 * cost)


def _copy(v):
    if isinstance(v, np.ndarray):
        return v.copy()
    if isinstance(v, dict):
        return {k: _copy(x) for k, x in v.items()}
    return v


@dataclass(frozen=True)
class Effect:
    """Base class of every effect (a frozen dataclass of parameters)."""
    kind: ClassVar[str] = ""
    needs_velocities: ClassVar[bool] = False
    rotational: ClassVar[bool] = False      # exerts torques: needs rotational particles
    history: ClassVar[bool] = False         # keeps per-contact state between steps
    registry: ClassVar[dict] = {}
    #: the runtime class (a :class:`Runtime` subclass), made per calculator
    Runtime: ClassVar[type] = Runtime

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        Effect.registry[cls.__name__] = cls

    @property
    def name(self):
        return type(self).__name__

    def runtime(self):
        """A fresh runtime half for one calculator."""
        return type(self).Runtime(self)

    @classmethod
    def example(cls):
        """A small scene exercising this effect: ``(atoms, effects)`` (contract suite).

        Every concrete effect overrides it."""
        raise NotImplementedError(f"{cls.__name__} provides no example scene")

    def selections(self):
        """{parameter: tags} of the tag selections this effect acts on (``tags``, and
        the groups of ``within``, flattened); empty for "every particle"."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "tags" and v is not None:
                out["tags"] = tuple(v)
            elif f.name == "within" and v is not None:
                out["within"] = tuple(t for g in v for t in g)
        return out

    def todict(self):
        return {"name": self.name, **asdict(self)}

    @classmethod
    def fromdict(cls, d):
        d = dict(d)
        name = d.pop("name")
        try:
            sub = Effect.registry[name]
        except KeyError:
            raise ValueError(f"unknown effect {name!r}; known: "
                             f"{sorted(Effect.registry)}") from None
        known = {f.name for f in fields(sub)}
        extra = set(d) - known
        if extra:
            raise TypeError(f"{name} has no parameter(s) {sorted(extra)}; "
                            f"its parameters are {sorted(known)}")
        return sub(**{k: tuple(_tuples(v)) if isinstance(v, list) else v
                      for k, v in d.items()})


def _tuples(v):
    """JSON lists back to (nested) tuples, as the dataclasses store them."""
    for x in v:
        yield tuple(_tuples(x)) if isinstance(x, list) else x
