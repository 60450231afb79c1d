"""Message <-> numpy conversions for the policy node and the ROS trainer (no rclpy here).

* :func:`image_from_fields` checks a ``sensor_msgs/Image``'s fields (encoding ``rgb8``, the size
  the model expects, consistent ``step`` and data length) and returns an H x W x 3 uint8 array,
  or raises :class:`FrameError` naming the bad field.
* :func:`command_for_action` maps an agent action id (DESIGN.md: 0 forward, 1 left, 2 right,
  3 pick, 4 place; Table I: 5 open, 6 switch on, 7 fill, 8 pour, 9 wash) to what goes on the wire:
  a Twist's ``linear.x`` / ``angular.z`` or a call of one of the sim's interaction services
  (:data:`~icl_sim_node.core.sim_session.SERVICE_ACTIONS`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from icl_sim_node.core.sim_session import service_call
from icl_sim_node.core.world import ACTION_NAMES, N_AGENT_ACTIONS, Action, check_action

#: Twist of the forward primitive (m/s for one 1 s primitive of 0.25 m).
FORWARD_SPEED = 0.25
#: Twist of a 90-degree turn (rad/s for one 1 s primitive).
TURN_RATE = math.pi / 2
#: The only image encoding the MDQN takes.
IMAGE_ENCODING = "rgb8"
#: Most image data a frame may carry: a 1024 x 1024 rgb8 frame (the sim's default is 128 x 128).
MAX_IMAGE_BYTES = 1024 * 1024 * 3


class FrameError(ValueError):
    """A camera frame the policy cannot use; the message names the bad field and value."""


def image_from_fields(encoding: str, height: int, width: int, step: int, data: Any,
                      expected_size: int | None) -> np.ndarray:
    """Validate an rgb8 image's fields and return it as a fresh H x W x 3 uint8 array.

    ``data`` is anything with the buffer protocol (``bytes``, ``array.array('B')``, numpy).
    ``expected_size`` is the square side the model was trained on (``None``: any size).
    Rows padded beyond ``width * 3`` bytes (``step`` larger) are accepted and cropped. Data over
    :data:`MAX_IMAGE_BYTES` is refused before it is copied.
    """
    if encoding != IMAGE_ENCODING:
        raise FrameError(f"image encoding {encoding[:80]!r} is not supported; expected {IMAGE_ENCODING!r}")
    size = memoryview(data).nbytes
    if size > MAX_IMAGE_BYTES:
        raise FrameError(f"image data has {size} bytes; the limit is {MAX_IMAGE_BYTES} (1024 x 1024 rgb8)")
    if height <= 0 or width <= 0:
        raise FrameError(f"image size {width}x{height} is empty")
    if expected_size is not None and (height, width) != (expected_size, expected_size):
        raise FrameError(f"image size {width}x{height} does not match the model's {expected_size}x{expected_size}")
    row_bytes = width * 3
    if step < row_bytes:
        raise FrameError(f"image step {step} is smaller than width * 3 = {row_bytes}")
    buffer = np.frombuffer(memoryview(data).cast("B"), dtype=np.uint8)
    if buffer.size != step * height:
        raise FrameError(f"image data has {buffer.size} bytes; step {step} x height {height} = {step * height}")
    return buffer.reshape(height, step)[:, :row_bytes].reshape(height, width, 3).copy()


def image_fields(image: np.ndarray) -> dict[str, Any]:
    """The Image fields (encoding, height, width, step, data) of an H x W x 3 uint8 array."""
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise FrameError(f"expected an H x W x 3 uint8 image, got shape {image.shape} dtype {image.dtype}")
    height, width, _ = image.shape
    return {"encoding": IMAGE_ENCODING, "height": height, "width": width, "step": width * 3,
            "data": np.ascontiguousarray(image).tobytes()}


@dataclass(frozen=True)
class Command:
    """What one action sends: a Twist (``service is None``) or a call of the sim's interaction
    service ``service`` (its default name), a SetBool with ``data`` or (``data is None``) a Trigger."""

    action: int
    linear_x: float = 0.0
    angular_z: float = 0.0
    service: str | None = None
    data: bool | None = None

    @property
    def name(self) -> str:
        """The action's name (``forward``, ``left``, ...)."""
        return ACTION_NAMES[self.action]

    @property
    def is_motion(self) -> bool:
        """True for forward/left/right (a Twist), False for the others (a service call)."""
        return self.service is None


def command_for_action(action: int) -> Command:
    """The command of agent action ``action``; anything but an id 0..N_AGENT_ACTIONS-1 is a
    ``ValueError`` naming it and the allowed ones."""
    action = check_action(action, N_AGENT_ACTIONS)
    if action == Action.FORWARD:
        return Command(Action.FORWARD, linear_x=FORWARD_SPEED)
    if action == Action.LEFT:
        return Command(Action.LEFT, angular_z=TURN_RATE)
    if action == Action.RIGHT:
        return Command(Action.RIGHT, angular_z=-TURN_RATE)
    service, data = service_call(action)
    return Command(Action(action), service=service, data=data)
