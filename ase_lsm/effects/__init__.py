"""Physical effects a scene can list. Only listed effects are computed."""
from .base import Effect
from .bond import ElasticBond
from .repulsion import Repulsion
from .friction import Friction, RotationalFriction
from .rotational_bond import RotationalBond
from .body import Gravity, ExternalForce
from .damping import ViscousDamping, LocalDamping
from .walls import ElasticWall, BondedWall
from .hertz_mindlin import HertzMindlin, RotationalHertzMindlin

__all__ = ["Effect", "ElasticBond", "Repulsion", "Friction", "Gravity",
           "ExternalForce", "ViscousDamping", "LocalDamping", "ElasticWall",
           "BondedWall", "RotationalBond", "RotationalFriction", "HertzMindlin",
           "RotationalHertzMindlin"]
