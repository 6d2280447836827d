"""Loading: kinematic walls moved by prescribed velocity or by a force servo.

A wall's state (``WallState``) lives in the calculator (``calc.walls[label]``): its
current origin, its displacement since the start, its velocity, the force the
particles exert on it at the last evaluation, and the work it has done on the sample.
The work is exact: a kinematic wall moved while the particles stand still changes the
energy by exactly the change of its potential energy, which the calculator books when
it evaluates the moved wall at the same particle positions (the next force call).
Loaders are ASE observers (``dyn.attach(loader, interval=1)``), called after every step
in the order attached; they move the wall for the next step, so any ASE dynamics and
its Trajectory/logging keep working (ESyS's ``addPreTimeStepRunnable`` in ASE form).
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


class WallMover:
    """Move a wall at a prescribed velocity [length / time]: an ASE observer.

    ``ramp`` steps (optional) raise the speed linearly from 0, avoiding a shock.
    """

    def __init__(self, dyn, label, velocity, ramp=0):
        self.dyn = dyn
        self.wall = dyn.atoms.calc.walls[label]
        self.velocity = np.asarray(velocity, dtype=float)
        self.ramp = int(ramp)
        self.calls = 0

    def __call__(self):
        self.calls += 1
        s = min(1.0, self.calls / self.ramp) if self.ramp else 1.0
        v = s * self.velocity
        self.wall.velocity = v
        self.wall.move_by(v * self.dyn.dt)


class WallServo:
    """Hold the normal force on a wall at ``target`` [force] with a velocity servo.

    The wall moves along its normal with ``v = gain * (F_n - target)`` where ``F_n`` is
    the particles' force on the wall along its normal (positive = pushing the wall
    out), limited to ``max_speed``. ``gain`` [length / (time force)].
    """

    def __init__(self, dyn, label, target, gain, max_speed=np.inf):
        self.dyn = dyn
        self.wall = dyn.atoms.calc.walls[label]
        self.target = float(target)
        self.gain = float(gain)
        self.max_speed = float(max_speed)

    @property
    def normal_force(self):
        return float(-self.wall.force @ self.wall.normal)

    def __call__(self):
        err = self.target - self.normal_force
        v = np.clip(self.gain * err, -self.max_speed, self.max_speed)
        vel = v * self.wall.normal
        self.wall.velocity = vel
        self.wall.move_by(vel * self.dyn.dt)
