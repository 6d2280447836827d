"""The Effect protocol: a frozen dataclass of parameters that a scene lists.

Each effect names its ``kind`` (``bond``: acts along the bond table; ``pair``: needs a
neighbour list of touching particles; ``particle``: per-particle force; ``wall``) and
what state it requires. The calculator derives everything it builds from the list of
effects (see ``scene.py``): nothing that no listed effect needs is allocated or computed.

Subclasses are filed in ``Effect.registry`` by class name (for ``todict()`` round trips,
checkpoints and the contract tests).
"""
from dataclasses import dataclass, fields, asdict
from typing import ClassVar
import math


def positive(name, value, allow_inf=False):
    """Validate a positive parameter and return it as float."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number, got {value!r}") from None
    if not (v > 0) or (math.isinf(v) and not allow_inf) or math.isnan(v):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v


@dataclass(frozen=True)
class Effect:
    kind: ClassVar[str] = ""
    needs_velocities: ClassVar[bool] = False
    rotational: ClassVar[bool] = False      # exerts torques: needs rotational particles
    registry: ClassVar[dict] = {}

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        Effect.registry[cls.__name__] = cls

    @property
    def name(self):
        return type(self).__name__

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
        return sub(**d)
