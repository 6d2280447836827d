"""WallState: a kinematic wall's position, force and work (state, no physics).

A wall's state lives in its effect's runtime (``calc.walls[label]`` is a view): its
current origin, its displacement since the start, its velocity, the force the
particles exert on it at the last evaluation and the origin it was evaluated at, the
force averaged over the last committed step, and the work it has done on the sample.
Loaders (``ase_lsm.loading``) move it between steps.
"""
import numpy as np


class WallState:
    """Mutable state of one wall (positions in [length], forces in [force])."""

    def __init__(self, effect):
        self.effect = effect
        self.origin0 = np.array(effect.origin, dtype=float)
        self.origin = self.origin0.copy()
        self.normal = np.array(effect.normal, dtype=float)
        self.velocity = np.zeros(3)
        self.force = np.zeros(3)      # force of the particles on the wall, last evaluation
        self.force_origin = self.origin.copy()   # where the wall was for that force
        self.step_force = np.zeros(3)  # mean force over the last committed step
        self.energy = 0.0             # wall-particle potential energy, last evaluation
        # work done by the wall on the particles: booked by the calculator as the change
        # of the wall's potential energy when it moved with the particles held still
        self.work = 0.0

    @property
    def displacement(self):
        return self.origin - self.origin0

    def move_by(self, delta):
        """Move the wall; the calculator books the work at its next evaluation."""
        self.origin += np.asarray(delta, dtype=float)

    def __repr__(self):
        return (f"WallState({self.effect.label!r}, origin={self.origin.tolist()}, "
                f"force={self.force.tolist()})")
