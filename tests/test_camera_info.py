"""The sim's camera model: CameraInfo intrinsics and the fixed frames agree with PyBullet's render."""
from __future__ import annotations

import math

import numpy as np
import pybullet
import pytest

from icl_common.core import topics
from icl_sim_node.core.camera_model import (
    CAMERA_OPTICAL_FRAME, CAMERA_TRANSFORMS, camera_info_topic, intrinsics,
)
from icl_sim_node.core.scene import CAMERA_HEIGHT, FOV_DEG, camera_matrices
from icl_sim_node.core.twist_motion import planar_pose, yaw_quaternion

#: Grid poses (cell x, cell y, heading) and world points in front of the camera there.
POSES = [(0, 0, 0), (3, 5, 1), (7, 2, 2), (4, 4, 3)]
OFFSETS = [(1.5, 0.0, 0.0), (2.0, 0.6, 0.4), (1.2, -0.5, -0.3), (3.0, 1.0, 0.8)]  # ahead, left, up of the camera


def _world_point(pose: tuple[int, int, int], offset: tuple[float, float, float]) -> np.ndarray:
    """A point ``offset`` (ahead, left, up from the camera's eye) seen from grid ``pose``."""
    x, y, yaw = planar_pose(*pose)
    ahead, left, up = offset
    return np.array([x + ahead * math.cos(yaw) - left * math.sin(yaw), y + ahead * math.sin(yaw) + left * math.cos(yaw),
                     CAMERA_HEIGHT + up])


def _gl_pixel(point: np.ndarray, pose: tuple[int, int, int], size: int) -> tuple[float, float]:
    """Pixel (u, v) of a world point through PyBullet's view and projection matrices (OpenGL:
    clip = P V p, NDC = clip / w), mapped to pixels as ER_TINY_RENDERER rasterises (each pixel
    sampled at its corner, rows flipped: u = (x + 1) / 2 * size, v = (1 - y) / 2 * size - 1;
    :func:`test_rendered_balls_lie_at_their_projections` checks that on its renders)."""
    x, y, _ = planar_pose(*pose)
    view, projection = camera_matrices(x, y, pose[2])
    clip = np.array(projection).reshape(4, 4).T @ np.array(view).reshape(4, 4).T @ np.append(point, 1.0)
    ndc = clip[:3] / clip[3]
    return (ndc[0] + 1) / 2 * size, (1 - ndc[1]) / 2 * size - 1


def _optical_point(point: np.ndarray, pose: tuple[int, int, int]) -> np.ndarray:
    """A world (``odom``) point in ``camera_optical_frame``: through the ``/odom`` pose of the grid
    pose (position and yaw quaternion, as the sim publishes it) and the documented fixed frames."""
    x, y, yaw = planar_pose(*pose)
    qx, qy, qz, qw = yaw_quaternion(yaw)
    odom_base = np.eye(4)
    odom_base[:3, :3] = [[1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
                         [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
                         [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)]]
    odom_base[:3, 3] = (x, y, 0.0)
    odom_optical = odom_base @ CAMERA_TRANSFORMS[0].matrix() @ CAMERA_TRANSFORMS[1].matrix()
    return (np.linalg.inv(odom_optical) @ np.append(point, 1.0))[:3]


@pytest.mark.parametrize("size", [64, 128, 224])
@pytest.mark.parametrize("pose", POSES)
def test_k_and_the_frames_project_a_point_where_pybullets_matrices_do(size: int, pose: tuple[int, int, int]) -> None:
    camera = intrinsics(size)
    for offset in OFFSETS:
        point = _world_point(pose, offset)
        optical = _optical_point(point, pose)
        assert optical[2] > 0, "in front: the optical z axis looks forward"
        assert np.allclose(camera.project(tuple(optical)), _gl_pixel(point, pose, size), atol=1e-6)


def test_the_optical_frame_is_z_forward_x_right_y_down() -> None:
    pose = (3, 3, 0)
    ahead, left, up = (_optical_point(_world_point(pose, offset), pose) for offset in
                       [(2.0, 0.0, 0.0), (2.0, 0.5, 0.0), (2.0, 0.0, 0.5)])
    assert ahead[2] > 0 and left[0] < ahead[0] and up[1] < ahead[1]


@pytest.mark.parametrize("size", [64, 128, 256])
def test_rendered_balls_lie_at_their_projections(size: int) -> None:
    """PyBullet's own render (ER_TINY_RENDERER): the mask of a small ball is centred on the pixel
    that K gives for its centre (a quarter pixel: the ball is a tessellated mesh), so the
    principal point is the render's, too ((size - 1) / 2 would be half a pixel off in u and v)."""
    pose = (2, 2, 1)
    x, y, _ = planar_pose(*pose)
    camera = intrinsics(size)
    client = pybullet.connect(pybullet.DIRECT)
    try:
        shape = pybullet.createVisualShape(pybullet.GEOM_SPHERE, radius=0.08, physicsClientId=client)
        for offset in OFFSETS[:3] + [(1.5, 0.0, -0.3)]:
            point = _world_point(pose, offset)
            ball = pybullet.createMultiBody(baseVisualShapeIndex=shape, basePosition=list(point), physicsClientId=client)
            seg = pybullet.getCameraImage(size, size, *camera_matrices(x, y, pose[2]),
                                          renderer=pybullet.ER_TINY_RENDERER, physicsClientId=client)[4]
            pybullet.removeBody(ball, physicsClientId=client)
            rows, cols = np.nonzero(np.asarray(seg).reshape(size, size) == ball)
            assert len(rows) > 10, f"the ball at {offset} is in view"
            u, v = camera.project(tuple(_optical_point(point, pose)))
            assert abs(cols.mean() - u) < 0.3 and abs(rows.mean() - v) < 0.3, (offset, cols.mean(), rows.mean(), u, v)
    finally:
        pybullet.disconnect(client)


def test_intrinsics_of_the_default_render() -> None:
    camera = intrinsics(128)
    assert camera.fx == camera.fy == pytest.approx(64 / math.tan(math.radians(FOV_DEG / 2)))
    assert (camera.cx, camera.cy, camera.width, camera.height) == (64.0, 63.0, 128, 128)
    assert camera.k == (camera.fx, 0.0, 64.0, 0.0, camera.fy, 63.0, 0.0, 0.0, 1.0)
    assert camera.p[:3] == camera.k[:3] and camera.p[3] == 0.0 and len(camera.p) == 12


@pytest.mark.parametrize(("size", "fov"), [(0, 75.0), (-3, 75.0), (128, 0.0), (128, 180.0), (128, math.nan)])
def test_bad_intrinsics_are_refused(size: int, fov: float) -> None:
    with pytest.raises(ValueError, match="image size > 0 and a field of view"):
        intrinsics(size, fov)


def test_a_point_behind_the_camera_is_refused() -> None:
    with pytest.raises(ValueError, match="not in front of the camera"):
        intrinsics(64).project((0.0, 0.0, -1.0))


@pytest.mark.parametrize(("image", "info"), [
    (topics.CAMERA_TOPIC, topics.CAMERA_INFO_TOPIC), ("/r1/front/image_raw", "/r1/front/camera_info"),
    ("/image", "/camera_info"), ("image", "camera_info"),
])
def test_the_info_topic_is_beside_the_image_as_image_transport_names_it(image: str, info: str) -> None:
    assert camera_info_topic(image) == info


def test_the_static_transform_commands_are_the_documented_ones() -> None:
    commands = [transform.command() for transform in CAMERA_TRANSFORMS]
    assert commands == [
        "ros2 run tf2_ros static_transform_publisher --x 0 --y 0 --z 0.9 --roll 0 --pitch 0.349066 --yaw 0 "
        "--frame-id base_link --child-frame-id camera_link",
        "ros2 run tf2_ros static_transform_publisher --x 0 --y 0 --z 0 --roll -1.5708 --pitch 0 --yaw -1.5708 "
        "--frame-id camera_link --child-frame-id camera_optical_frame",
    ]


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_the_sim_publishes_camera_info_beside_each_frame(ros_domain: int, ros_client) -> None:
    from sensor_msgs.msg import CameraInfo, Image
    from std_srvs.srv import Trigger

    from ros_harness import NodeProcess, collect

    images = collect(ros_client, Image, topics.CAMERA_TOPIC)
    infos = collect(ros_client, CameraInfo, topics.CAMERA_INFO_TOPIC)
    reset = ros_client.node.create_client(Trigger, topics.SIM_RESET_SERVICE)
    with NodeProcess("sim_node", ros_domain, ["--ros-args", "-p", "image_size:=64"]):
        ros_client.spin_until(lambda: images and infos, 30, "the first frame and camera info (latched)")
        assert ros_client.call(reset, Trigger.Request()).success
        ros_client.spin_until(lambda: len(images) >= 2 and len(infos) >= 2, 10, "the frame and info of the reset")
    camera = intrinsics(64)
    for image, info in zip(images, infos):
        assert info.header.stamp == image.header.stamp, "each info carries its frame's stamp"
        assert info.header.frame_id == image.header.frame_id == CAMERA_OPTICAL_FRAME
        assert (info.width, info.height, info.distortion_model) == (64, 64, "plumb_bob") and list(info.d) == [0.0] * 5
        assert np.allclose(info.k, camera.k) and np.allclose(info.p, camera.p) and np.allclose(info.r, np.eye(3).ravel())
