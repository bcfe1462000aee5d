"""Small geometry primitives shared by every layer.

Frames: the world (``map``) frame is x right / y up, metres; headings ``theta`` are radians,
counter-clockwise from +x, normalised to (-pi, pi].
"""

from __future__ import annotations

import math
from dataclasses import dataclass


def wrap_angle(a: float) -> float:
    """Normalise an angle (rad) to (-pi, pi]."""
    a = math.fmod(a + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


@dataclass(frozen=True, slots=True)
class Pose2D:
    """A planar pose: position (m) and heading (rad) in the world frame."""

    x: float
    y: float
    theta: float = 0.0

    def distance_to(self, other: Pose2D) -> float:
        """Euclidean distance (m) between the positions."""
        return math.hypot(other.x - self.x, other.y - self.y)

    def compose(self, dx: float, dy: float, dtheta: float) -> Pose2D:
        """Apply a displacement given in this pose's own frame (m, m, rad)."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        return Pose2D(self.x + c * dx - s * dy, self.y + s * dx + c * dy,
                      wrap_angle(self.theta + dtheta))

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.theta)


@dataclass(frozen=True, slots=True)
class Twist2D:
    """A planar velocity command: linear ``v`` (m/s, +forward) and angular ``w`` (rad/s, +CCW)."""

    v: float = 0.0
    w: float = 0.0


ZERO_TWIST = Twist2D(0.0, 0.0)
