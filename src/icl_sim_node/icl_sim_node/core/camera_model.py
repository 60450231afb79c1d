"""The sim camera as ROS describes cameras, without rclpy: the pinhole intrinsics of the PyBullet
render (what ``sensor_msgs/CameraInfo`` carries) and the fixed frames from the robot's base to the
camera's optical frame (docs/ros.md, "Frames").

PyBullet renders with an OpenGL projection of vertical field of view ``FOV_DEG`` and aspect 1 on a
square image (:func:`icl_sim_node.core.scene.camera_matrices`), so ``fx = fy = (size / 2) /
tan(FOV / 2)``; there is no distortion. The principal point is where ``ER_TINY_RENDERER`` puts the
optical axis, in CameraInfo's pixel coordinates (the top-left pixel's centre is (0, 0)):
``cx = size / 2``, ``cy = size / 2 - 1``, not the ideal image centre ``(size - 1) / 2``, because
the tiny renderer samples each pixel at its corner and flips the rows. Measured on its renders
(a ball on the axis has its mask centred there at every size; ``tests/test_camera_info.py``).

Frames, REP 103/105: ``odom`` -> ``base_link`` (the ``/odom`` pose: the cell's centre on the floor,
yaw = heading x 90 degrees) -> ``camera_link`` (fixed: ``CAMERA_HEIGHT`` up, pitched
``-CAMERA_PITCH_DEG`` down; x forward, z up) -> ``camera_optical_frame`` (fixed: z forward, x right,
y down), the frame of the images and the camera info.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from icl_sim_node.core.scene import CAMERA_HEIGHT, CAMERA_PITCH_DEG, FOV_DEG

ODOM_FRAME = "odom"
BASE_FRAME = "base_link"
CAMERA_LINK_FRAME = "camera_link"
#: The frame id of the images and camera info.
CAMERA_OPTICAL_FRAME = "camera_optical_frame"
#: CameraInfo's model for "no distortion" (all five coefficients 0).
DISTORTION_MODEL = "plumb_bob"


@dataclass(frozen=True)
class CameraIntrinsics:
    """A distortion-free pinhole camera: image size, focal lengths and principal point in pixels."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def k(self) -> tuple[float, ...]:
        """CameraInfo ``k``: the 3 x 3 camera matrix, row-major."""
        return (self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)

    @property
    def p(self) -> tuple[float, ...]:
        """CameraInfo ``p``: the 3 x 4 projection matrix of a monocular camera, row-major."""
        return (self.fx, 0.0, self.cx, 0.0, 0.0, self.fy, self.cy, 0.0, 0.0, 0.0, 1.0, 0.0)

    def project(self, point: tuple[float, float, float]) -> tuple[float, float]:
        """Pixel ``(u, v)`` of a point in the optical frame (z forward, in front: z > 0)."""
        x, y, z = point
        if not z > 0:
            raise ValueError(f"point {point} is not in front of the camera (z must be > 0)")
        return self.fx * x / z + self.cx, self.fy * y / z + self.cy


def intrinsics(size: int, fov_deg: float = FOV_DEG) -> CameraIntrinsics:
    """The intrinsics of the sim's square ``size`` x ``size`` render (vertical FOV ``fov_deg``)."""
    if size <= 0 or not 0 < fov_deg < 180:
        raise ValueError(f"need an image size > 0 and a field of view in (0, 180) degrees, got {size}, {fov_deg}")
    focal = (size / 2) / math.tan(math.radians(fov_deg) / 2)
    return CameraIntrinsics(size, size, focal, focal, size / 2, size / 2 - 1)


@dataclass(frozen=True)
class StaticTransform:
    """A fixed transform: the pose of ``child`` in ``parent`` (translation in metres; roll, pitch,
    yaw in radians about the parent's fixed x, y, z axes, as tf2's ``setRPY``)."""

    parent: str
    child: str
    translation: tuple[float, float, float]
    rpy: tuple[float, float, float]

    def matrix(self) -> np.ndarray:
        """4 x 4 homogeneous transform taking ``child`` coordinates to ``parent`` coordinates."""
        roll, pitch, yaw = self.rpy
        rx = np.array([[1, 0, 0], [0, math.cos(roll), -math.sin(roll)], [0, math.sin(roll), math.cos(roll)]])
        ry = np.array([[math.cos(pitch), 0, math.sin(pitch)], [0, 1, 0], [-math.sin(pitch), 0, math.cos(pitch)]])
        rz = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
        transform = np.eye(4)
        transform[:3, :3] = rz @ ry @ rx
        transform[:3, 3] = self.translation
        return transform

    def command(self) -> str:
        """The ``static_transform_publisher`` command line (tf2_ros, a ROS install) that broadcasts it."""
        (x, y, z), (roll, pitch, yaw) = self.translation, self.rpy
        return (f"ros2 run tf2_ros static_transform_publisher --x {x:g} --y {y:g} --z {z:g} --roll {roll:.6g} "
                f"--pitch {pitch:.6g} --yaw {yaw:.6g} --frame-id {self.parent} --child-frame-id {self.child}")


#: base_link -> camera_link -> camera_optical_frame, fixed (the sim broadcasts no TF: no tf2 here).
CAMERA_TRANSFORMS: tuple[StaticTransform, ...] = (
    StaticTransform(BASE_FRAME, CAMERA_LINK_FRAME, (0.0, 0.0, CAMERA_HEIGHT), (0.0, -math.radians(CAMERA_PITCH_DEG), 0.0)),
    StaticTransform(CAMERA_LINK_FRAME, CAMERA_OPTICAL_FRAME, (0.0, 0.0, 0.0), (-math.pi / 2, 0.0, -math.pi / 2)),
)


def camera_info_topic(image_topic: str) -> str:
    """The camera info topic beside ``image_topic``, as image_transport's camera publisher names
    it: ``camera/image_raw`` -> ``camera/camera_info``, ``/r1/img`` -> ``/r1/camera_info``."""
    namespace, _, _ = image_topic.rpartition("/")
    return f"{namespace}/camera_info" if namespace or image_topic.startswith("/") else "camera_info"
