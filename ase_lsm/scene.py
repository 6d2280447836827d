"""Scene: the list of effects, and what it requires the calculator to build.

The requirement set is derived here once, so that "only listed effects are computed"
is a property of the code structure rather than a convention: the calculator allocates a
bond table only if a ``bond`` effect is listed and a neighbour list only if a ``pair``
effect is listed, and ``Scene.requires`` is what tests assert on.
"""
from .effects.base import Effect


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
        names = [e.name for e in effects]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"effect(s) {sorted(dup)} listed more than once; list each "
                             "effect once")
        self.effects = tuple(effects)
        self.bond = self._one("bond")
        self.repulsion = self._one("pair")
        self.needs_velocities = any(e.needs_velocities for e in effects)
        req = set()
        if self.bond is not None:
            req.add("bond_table")
        if self.repulsion is not None:
            req.add("neighbor_list")
        self.requires = frozenset(req)

    def _one(self, kind):
        found = [e for e in self.effects if e.kind == kind]
        return found[0] if found else None

    def __repr__(self):
        return f"Scene({list(self.effects)!r})"
