"""Physical effects a scene can list. Only listed effects are computed."""
from .base import Effect
from .bond import ElasticBond
from .repulsion import Repulsion

__all__ = ["Effect", "ElasticBond", "Repulsion"]
