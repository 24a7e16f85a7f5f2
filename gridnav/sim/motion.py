"""A robot's discrete actions executed with actuation error, at continuous poses.

On the grid every action lands exactly on a grid pose. A real robot does not: its forward
step is a little long or short, each action leaves its heading a little off, and a
systematic bias (uneven wheels, a slipping floor) makes it drift. :func:`move` executes one
action of ``gridnav.data.schema.ACTION_NAMES`` from a continuous pose ``(x, y, yaw)`` with the
errors of an :class:`Actuation`, and :func:`blocked` says whether the move runs into the
scene's collision geometry (a :class:`gridnav.sim.scene.CollisionProbe`), in which case the robot
stays where it was. Pure numpy: no rendering, no policy.
"""

import math
from dataclasses import dataclass, replace

import numpy as np

from gridnav.data.schema import BACKWARD, FORWARD, TURN_LEFT, TURN_RIGHT


@dataclass(frozen=True)
class Actuation:
    """Actuation error per action, at drift level 1 (:meth:`scaled` multiplies every term).

    translation : standard deviation of a step's length, a fraction of the grid step α. A
        TurtleBot driving open loop on wheel odometry travels within a few per cent of the
        commanded distance on a hard floor: 5%.
    heading_deg : standard deviation of the heading error each action leaves, in degrees;
        open-loop quarter turns of a differential drive land within a few degrees: 3°.
    bias_deg : systematic heading error added by every action (drift), in degrees, positive
        counter-clockwise; wheels of slightly different radii: 1°.
    """

    translation: float = 0.05
    heading_deg: float = 3.0
    bias_deg: float = 1.0

    def scaled(self, level: float) -> "Actuation":
        """Every error term times ``level``: 0 is exact motion, 1 these values, 2 twice them."""
        if not (level >= 0 and math.isfinite(level)):
            raise ValueError(f"a drift level must be a finite number >= 0, got {level}")
        return replace(self, translation=self.translation * level, heading_deg=self.heading_deg * level,
                       bias_deg=self.bias_deg * level)


def move(pose, action: int, step_m: float, actuation: Actuation, rng: np.random.Generator) -> np.ndarray:
    """The pose ``(x, y, yaw)`` after ``action`` with actuation error (yaw in radians, in [0, 2π)).

    forward/backward: a step of α·(1 + ε), ε ~ N(0, translation²), along the current heading;
    turns: ±90°. Every action then leaves the heading off by N(0, heading_deg²) + bias_deg.
    With a zero Actuation the result is exactly the grid's move.
    """
    x, y, yaw = (float(v) for v in pose)
    if action in (FORWARD, BACKWARD):
        sign = 1.0 if action == FORWARD else -1.0
        length = step_m * (1.0 + (rng.normal(0.0, actuation.translation) if actuation.translation else 0.0))
        x, y = x + sign * length * math.cos(yaw), y + sign * length * math.sin(yaw)
    elif action in (TURN_LEFT, TURN_RIGHT):
        yaw += math.pi / 2 if action == TURN_LEFT else -math.pi / 2
    else:
        raise ValueError(f"unknown action {action!r}")
    error = (rng.normal(0.0, actuation.heading_deg) if actuation.heading_deg else 0.0) + actuation.bias_deg
    return np.array([x, y, (yaw + math.radians(error)) % (2 * math.pi)])


def blocked(probe, start, end, radius: float) -> bool:
    """Whether moving the robot from ``start`` to ``end`` runs into an obstacle: its disc
    checked at the end and at points along the way no more than radius/2 apart."""
    (x0, y0), (x1, y1) = np.asarray(start, dtype=float)[:2], np.asarray(end, dtype=float)[:2]
    points = max(1, math.ceil(math.hypot(x1 - x0, y1 - y0) / (radius / 2)))
    return any(not probe.disc_clear(x0 + (x1 - x0) * k / points, y0 + (y1 - y0) * k / points)
               for k in range(1, points + 1))


def pose_error(pose, target) -> tuple[float, float]:
    """(distance in metres, absolute heading difference in degrees) between two poses."""
    distance = math.hypot(float(pose[0]) - float(target[0]), float(pose[1]) - float(target[1]))
    turn = (math.degrees(float(pose[2]) - float(target[2])) + 180.0) % 360.0 - 180.0
    return distance, abs(turn)
