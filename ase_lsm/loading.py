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

Loader parameters are checked when the loader is made (a wrong one raises there,
naming the parameter, the value and the fix, before any step is run): the label must
be one of the scene's walls; velocities are finite 3-vectors; gains, speeds and step
counts positive or non-negative as documented; numpy scalars count as numbers.
"""
import numbers

import numpy as np

from .effects.selection import integer
from .effects.walls import ElasticWall
from .state.walls import WallState  # noqa: F401  (re-exported: calc.walls[label])


def _wall_of(dyn, label, who):
    """The WallState of ``label`` in the calculator of ``dyn.atoms`` (checked)."""
    calc = getattr(getattr(dyn, "atoms", None), "calc", None)
    walls = getattr(calc, "walls", None)
    if not isinstance(walls, dict):
        raise TypeError(f"{who}: dyn.atoms has no LatticeSolid with walls (calc = "
                        f"{type(calc).__name__}); attach atoms.calc = LatticeSolid([..., "
                        "ElasticWall(label, ...)]) before making the loader")
    if not isinstance(label, str) or label not in walls:
        have = (f"the scene's walls are {sorted(walls)}" if walls else
                "the scene has no walls: add an ElasticWall or BondedWall effect")
        raise ValueError(f"{who}: no wall labelled {label!r}; {have}")
    return walls[label]


def _real(who, name, value, fix):
    """A real number (Python or numpy scalar) as float; TypeError otherwise."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"{who}: {name} must be a number, got {value!r}; {fix}")
    return float(value)


class WallMover:
    """Move a wall at a prescribed velocity [length / time]: an ASE observer.

    Parameters
    ----------
    dyn : ASE dynamics whose atoms carry the LatticeSolid with the wall
    label : str, one of the scene's wall labels
    velocity : 3-vector [length / time], finite; or, with ``along="normal"``, a
        number: the speed along the wall's normal (positive moves the wall into the
        sample, i.e. compresses it). A bare number without ``along`` is refused: it
        would be ambiguous (ASE-style broadcasting would move the wall diagonally).
    ramp : int >= 0, steps over which the speed rises linearly from 0 (no shock)
    along : None or "normal"
    """

    #: it reads no energy: a step after which only loaders run computes forces only
    #: (``ase_lsm.md.verlet.reads_energy``)
    reads_energy = False
    #: it changes only a wall (an input outside the Atoms): after loaders alone the
    #: next step compares no arrays (``ase_lsm.md.verlet.declared_changes``)
    changes = ("inputs",)

    def __init__(self, dyn, label, velocity, ramp=0, along=None):
        who = "WallMover"
        self.dyn = dyn
        self.wall = _wall_of(dyn, label, who)
        if along not in (None, "normal"):
            raise ValueError(f"{who}: along={along!r}; the one direction it takes is "
                             "along='normal' (with a scalar velocity)")
        if along == "normal":
            v = _real(who, "velocity", velocity,
                      "with along='normal' velocity is the speed along the wall normal")
            if not np.isfinite(v):
                raise ValueError(f"{who}: velocity must be finite, got {velocity!r}")
            vel = v * self.wall.normal
        else:
            if np.ndim(velocity) == 0:
                v = _real(who, "velocity", velocity, "give a 3-vector (vx, vy, vz)")
                raise ValueError(
                    f"{who}: velocity={velocity!r} is a number; give a 3-vector, e.g. "
                    f"velocity=(0, {-abs(v)!r}, 0), or the speed along the wall "
                    f"normal with along='normal' (normal of {label!r}: "
                    f"{self.wall.normal.tolist()})")
            try:
                vel = np.array(velocity, dtype=float)
            except (TypeError, ValueError):
                raise TypeError(f"{who}: velocity must be a 3-vector of numbers, got "
                                f"{velocity!r}") from None
            if vel.shape != (3,):
                raise ValueError(f"{who}: velocity must be a 3-vector (vx, vy, vz), got "
                                 f"{velocity!r} (shape {vel.shape})")
            if not np.all(np.isfinite(vel)):
                raise ValueError(f"{who}: velocity must be finite, got {velocity!r}")
        self.velocity = vel
        self.ramp = integer(f"{who}: ramp", ramp, minimum=0,
                            fix="ramp is a number of steps (0: full speed at once)")
        self.calls = 0

    def __call__(self):
        self.calls += 1
        s = min(1.0, self.calls / self.ramp) if self.ramp else 1.0
        v = s * self.velocity
        self.wall.velocity = v
        self.wall.move_by(v * self.dyn.dt)


class WallServo:
    """Hold the normal force on a wall at ``target`` [force] with a velocity servo.

    The wall moves along its normal with ``v = gain * (target - F_n)`` where ``F_n`` is
    the particles' force on the wall along its normal (positive = pushing the wall
    out), limited to ``max_speed``.

    Parameters
    ----------
    target : finite number [force]; an ``ElasticWall`` only pushes (``F_n >= 0``), so
        its target must be >= 0 (a pulling target needs a ``BondedWall``)
    gain : positive finite number [length / (time force)]
    max_speed : positive number [length / time], inf for no limit
    """

    reads_energy = False        # (the wall force only, as WallMover)
    changes = ("inputs",)       # (a wall only, as WallMover)

    def __init__(self, dyn, label, target, gain, max_speed=np.inf):
        who = "WallServo"
        self.dyn = dyn
        self.wall = _wall_of(dyn, label, who)
        self.target = _real(who, "target", target, "target is a normal force")
        if not np.isfinite(self.target):
            raise ValueError(f"{who}: target must be finite, got {target!r}")
        if isinstance(self.wall.effect, ElasticWall) and self.target < 0:
            raise ValueError(
                f"{who}: target={target!r} cannot be reached by the ElasticWall "
                f"{label!r}: it only pushes (normal force >= 0); use a target >= 0, "
                "or a BondedWall to pull")
        self.gain = _real(who, "gain", gain, "gain is in length / (time force)")
        if not (np.isfinite(self.gain) and self.gain > 0):
            raise ValueError(f"{who}: gain must be positive and finite, got {gain!r} "
                             "(v = gain * (target - F_n); a gain <= 0 drives the force "
                             "away from the target)")
        self.max_speed = _real(who, "max_speed", max_speed,
                               "max_speed is a speed limit (inf: none)")
        if not self.max_speed > 0:
            raise ValueError(f"{who}: max_speed must be > 0 (inf for no limit), got "
                             f"{max_speed!r}")

    @property
    def normal_force(self):
        return float(-self.wall.force @ self.wall.normal)

    def __call__(self):
        err = self.target - self.normal_force
        v = np.clip(self.gain * err, -self.max_speed, self.max_speed)
        vel = v * self.wall.normal
        self.wall.velocity = vel
        self.wall.move_by(vel * self.dyn.dt)
