"""Scene: the list of effects, and what it requires the calculator to build.

The requirement set is derived here once, so that "only listed effects are computed"
is a property of the code structure rather than a convention. ``Scene.requires`` names
the state the calculator allocates (tests assert on ``calc.built``):

============== ==============================================================
bond_table     a ``bond`` effect (ElasticBond)
neighbor_list  any ``pair`` effect (Repulsion, Friction)
contact_table  a pair effect with history (Friction)
body_forces    a ``particle`` effect (Gravity, ExternalForce)
walls          a ``wall`` effect (ElasticWall, BondedWall)
damping        an ``integrator`` effect (ViscousDamping, LocalDamping)
rotation       a rotational effect (RotationalBond, RotationalFriction): a torque
               buffer, orientations in the cache check, RotationalVerlet required
============== ==============================================================
"""
from .effects.base import Effect, Runtime

#: the kinds of effect the framework knows (ase_lsm.effects.base)
KINDS = ("bond", "pair", "particle", "wall", "integrator")
from .effects.selection import overlap


class Scene:
    def __init__(self, effects):
        effects = list(effects)
        if not effects:
            raise ValueError("a scene needs at least one effect, e.g. "
                             "[ElasticBond(k=1.0, r_cut=1.05), Repulsion(k=1.0)]")
        for e in effects:
            if not isinstance(e, Effect):
                raise TypeError(f"{e!r} is not an ase_lsm effect; use the classes in "
                                "ase_lsm.effects (e.g. ElasticBond(k=1.0))")
            if e.kind not in KINDS:
                raise TypeError(f"{e.name} has kind {e.kind!r}; an effect's kind is one "
                                f"of {KINDS} (see ase_lsm.effects.base)")
            if e.kind != "integrator" and type(e).Runtime is Runtime:
                raise TypeError(f"{e.name} defines no Runtime: a {e.kind} effect needs "
                                "a Runtime subclass whose evaluate() adds its forces "
                                "(docs/extending.md)")
        for a in range(len(effects)):
            for b in range(a):
                if effects[a] == effects[b]:
                    raise ValueError(f"effect {effects[a]!r} is listed twice")
        self.effects = tuple(effects)
        bonds = self.of_kind("bond")
        if len(bonds) > 1:
            raise ValueError("list one bond effect (ElasticBond or RotationalBond); "
                             "give groups different stiffness with separate scenes "
                             "or an explicit bonds= table")
        self.bond = bonds[0] if bonds else None
        self.pair_laws = self.of_kind("pair")
        for a in range(len(self.pair_laws)):
            for b in range(a):
                la, lb = self.pair_laws[a], self.pair_laws[b]
                if overlap(la.tags, lb.tags):
                    raise ValueError(
                        f"{lb.name}(tags={lb.tags}) and {la.name}(tags={la.tags}) would "
                        "both act on the same pairs; give each contact law its own tags")
        self.body_forces = self.of_kind("particle")
        self.walls = self.of_kind("wall")
        labels = [w.label for w in self.walls]
        if len(set(labels)) != len(labels):
            raise ValueError(f"wall labels must be unique, got {labels}")
        self.damping = self.of_kind("integrator")
        self.needs_velocities = any(e.needs_velocities for e in effects)
        self.rotational = any(e.rotational for e in effects)
        #: a contact law reads the particles' rotations since the committed step
        self.rotational_contacts = any(e.rotational for e in self.pair_laws)
        req = set()
        if self.bond is not None:
            req.add("bond_table")
        if self.pair_laws:
            req.add("neighbor_list")
        if any(e.history for e in self.pair_laws):
            req.add("contact_table")
        if self.body_forces:
            req.add("body_forces")
        if self.walls:
            req.add("walls")
        if self.damping:
            req.add("damping")
        if self.rotational:
            req.add("rotation")
        self.requires = frozenset(req)
        self.uses_tags = any(getattr(e, "tags", None) is not None
                             or getattr(e, "within", None) is not None for e in effects)

    def of_kind(self, kind):
        return tuple(e for e in self.effects if e.kind == kind)

    def __repr__(self):
        return f"Scene({list(self.effects)!r})"
