"""Twist commands -> grid primitives, and grid poses -> metric poses, without rclpy.

* :func:`check_twist`: NaN/inf commands are rejected, finite ones clamped to the speed limits.
* :func:`discrete_primitive`: discrete mode, one Twist -> at most one primitive.
* :class:`TwistIntegrator`: continuous mode, velocity integrated at a fixed rate; a primitive is
  emitted each time 0.25 m (forward) or 90 degrees (left/right) have been accumulated.

The speeds are bounded by what a small indoor robot does: the speed-limit parameters go up to
:data:`MAX_LINEAR_SPEED` (2 m/s, eight cells a second) and :data:`MAX_ANGULAR_SPEED` (2π rad/s,
four quarter turns a second). The integrator's work per tick is bounded as well: it clips the
speeds to those bounds itself, integrates at most :data:`MAX_ADVANCE_S` of a late tick, and so
emits at most :data:`MAX_PRIMITIVES_PER_ADVANCE` primitives per tick, whatever it is sent.
* :func:`planar_pose` / :func:`yaw_quaternion`: a grid pose as metric ``(x, y, yaw)`` for ``/odom``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, Sequence

from icl_sim_node.core.objects import CELL_SIZE
from icl_sim_node.core.scene import cell_centre
from icl_sim_node.core.world import Action

#: How the sim turns Twists into primitives: one per Twist, or by integrating the velocity.
MOTION_MODES: tuple[str, ...] = ("discrete", "continuous")
#: The angle of one turn primitive.
TURN_ANGLE = math.pi / 2
#: The largest speed limits (m/s, rad/s) the sim accepts: the ``max_linear_speed`` and
#: ``max_angular_speed`` parameters' upper bounds, and what the integrator clips to.
MAX_LINEAR_SPEED = 2.0
MAX_ANGULAR_SPEED = 2.0 * math.pi
#: The most seconds one :meth:`TwistIntegrator.advance` integrates: a tick that comes late (the
#: node was busy) does not catch up on the whole gap.
MAX_ADVANCE_S = 0.5
#: The most primitives one :meth:`TwistIntegrator.advance` emits (forward and turns together):
#: what the largest speeds give in :data:`MAX_ADVANCE_S`.
MAX_PRIMITIVES_PER_ADVANCE = (math.floor(MAX_LINEAR_SPEED * MAX_ADVANCE_S / CELL_SIZE)
                              + math.floor(MAX_ANGULAR_SPEED * MAX_ADVANCE_S / TURN_ANGLE))


class SpeedLimits(Protocol):
    """The speed limits :func:`check_twist` clamps to (e.g. a ``SimNodeConfig``)."""

    max_linear_speed: float
    max_angular_speed: float


@dataclass(frozen=True)
class TwistCheck:
    """The usable ``(linear_x, angular_z)`` of a Twist, or ``None`` and the reason it was rejected."""

    linear_x: float
    angular_z: float
    rejected: str | None = None
    clamped: bool = False


def check_twist(linear: Sequence[float], angular: Sequence[float], limits: SpeedLimits) -> TwistCheck:
    """Reject a Twist with any NaN/inf component; clamp ``linear.x`` / ``angular.z`` to the limits.

    Only ``linear.x`` and ``angular.z`` drive the robot; the other components must still be finite.
    """
    components = (*linear, *angular)
    if not all(math.isfinite(value) for value in components):
        return TwistCheck(0.0, 0.0, rejected=f"Twist with a non-finite component ignored: "
                                             f"linear={tuple(linear)}, angular={tuple(angular)}")
    linear_x, angular_z = linear[0], angular[2]
    clamped_linear = max(-limits.max_linear_speed, min(limits.max_linear_speed, linear_x))
    clamped_angular = max(-limits.max_angular_speed, min(limits.max_angular_speed, angular_z))
    clamped = (clamped_linear, clamped_angular) != (linear_x, angular_z)
    return TwistCheck(clamped_linear, clamped_angular, clamped=clamped)


def discrete_primitive(linear_x: float, angular_z: float) -> Action | None:
    """DESIGN.md's discrete mapping: linear.x > 0 -> forward, else angular.z > 0 -> left, < 0 -> right.

    A zero Twist (or one that only asks to drive backwards, which the world cannot) gives ``None``.
    """
    if linear_x > 0:
        return Action.FORWARD
    if angular_z > 0:
        return Action.LEFT
    if angular_z < 0:
        return Action.RIGHT
    return None


class TwistIntegrator:
    """Continuous mode: integrates the commanded velocity and emits grid primitives.

    Forward distance accumulates only while ``linear.x > 0``; the turn angle accumulates with its
    sign. Each full 0.25 m gives one forward primitive, each full 90 degrees one left or right
    primitive; the remainder is kept. A command that is older than ``command_timeout_s`` counts as
    zero velocity, and a zero velocity drops the remainders (the robot stops where it is).

    Whatever it is given, one :meth:`advance` does bounded work: a command is clipped to
    :data:`MAX_LINEAR_SPEED` / :data:`MAX_ANGULAR_SPEED` (a non-finite one is zero), at most
    :data:`MAX_ADVANCE_S` seconds are integrated, and at most :data:`MAX_PRIMITIVES_PER_ADVANCE`
    primitives come out.
    """

    def __init__(self, cell_size: float = CELL_SIZE, command_timeout_s: float = 0.5):
        self.cell_size = cell_size
        self.command_timeout_s = command_timeout_s
        self.distance = 0.0
        self.angle = 0.0
        self._command = (0.0, 0.0)
        self._command_time = -math.inf

    def command(self, linear_x: float, angular_z: float, now_s: float) -> None:
        """Set the velocity in force from ``now_s`` on (checked by :func:`check_twist`; clipped to
        the largest speeds here too, a non-finite component counts as 0)."""
        self._command = (_clip(linear_x, MAX_LINEAR_SPEED), _clip(angular_z, MAX_ANGULAR_SPEED))
        self._command_time = now_s

    def advance(self, dt_s: float, now_s: float) -> list[Action]:
        """Integrate over ``dt_s`` seconds (at most :data:`MAX_ADVANCE_S`) ending at ``now_s``;
        return the primitives completed."""
        linear_x, angular_z = self._command
        if now_s - self._command_time > self.command_timeout_s or (linear_x <= 0 and angular_z == 0):
            self.distance = self.angle = 0.0
            return []
        dt_s = _clip(dt_s, MAX_ADVANCE_S, low=0.0)
        primitives: list[Action] = []
        if linear_x > 0:
            self.distance += linear_x * dt_s
            steps = int(self.distance // self.cell_size)
            self.distance -= steps * self.cell_size
            primitives += [Action.FORWARD] * steps
        self.angle += angular_z * dt_s
        turns = int(abs(self.angle) // TURN_ANGLE)
        if turns:
            primitives += [Action.LEFT if self.angle > 0 else Action.RIGHT] * turns
            self.angle -= math.copysign(turns * TURN_ANGLE, self.angle)
        return primitives[:MAX_PRIMITIVES_PER_ADVANCE]


def _clip(value: float, high: float, low: float | None = None) -> float:
    """``value`` within ``[low, high]`` (``low`` default ``-high``); a non-finite value is 0."""
    if not math.isfinite(value):
        return 0.0
    return max(-high if low is None else low, min(high, value))


def planar_pose(cell_x: int, cell_y: int, heading: int) -> tuple[float, float, float]:
    """Metric ``(x, y, yaw)`` of a grid pose: the cell's centre, yaw = heading * 90 degrees."""
    x, y = cell_centre((cell_x, cell_y))
    return x, y, heading * TURN_ANGLE


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """``(x, y, z, w)`` of a rotation by ``yaw`` about +z."""
    return 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)
