"""``icl replay``: a recording is republished, typed from its schema names, with its timing."""
from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from icl_bringup.mcap_io import RecordingWriter

pytestmark = pytest.mark.ros

N_CHATTER = 10
GAP_NS = 200_000_000  # 0.2 s between recorded messages: 1.8 s in all


def _make_recording(path: Path) -> None:
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    writer = RecordingWriter(path)
    writer.add_topic("/chatter", "std_msgs/msg/String")
    writer.add_topic("/camera/image_raw", "sensor_msgs/msg/Image")
    frame = Image(height=4, width=4, encoding="rgb8", step=12)
    frame.data = np.arange(48, dtype=np.uint8).tobytes()
    writer.write("/camera/image_raw", serialize_message(frame), log_time_ns=0)
    for i in range(N_CHATTER):
        writer.write("/chatter", serialize_message(String(data=f"hello {i}")), log_time_ns=i * GAP_NS)
    writer.close()


def _receive_times(messages: list, times: list) -> callable:
    def on_message(message: object) -> None:
        messages.append(message)
        times.append(time.monotonic())
    return on_message


def test_replay_republishes_every_message_with_its_timing(ros_domain: int, ros_client, tmp_path: Path) -> None:
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    from ros_harness import NodeProcess, collect, icl_command

    recording = tmp_path / "chatter.mcap"
    _make_recording(recording)
    chatter, arrivals = [], []
    ros_client.node.create_subscription(String, "/chatter", _receive_times(chatter, arrivals), 10)
    frames = collect(ros_client, Image, "/camera/image_raw", qos=10)  # recorded volatile
    args = [str(recording), "--rate", "2", "--wait-for-subscribers", "30"]
    with NodeProcess(icl_command("replay", *args), ros_domain) as replay:
        ros_client.spin_until(lambda: len(chatter) == N_CHATTER, 40, f"{N_CHATTER} replayed messages")
        ros_client.spin_until(lambda: not replay.alive(), 15, "the replay to finish")
        assert replay.process.returncode == 0
    assert [m.data for m in chatter] == [f"hello {i}" for i in range(N_CHATTER)]
    assert len(frames) == 1 and bytes(frames[0].data) == bytes(range(48)) and frames[0].encoding == "rgb8"
    span = arrivals[-1] - arrivals[0]
    recorded_span = (N_CHATTER - 1) * GAP_NS / 1e9
    assert 0.7 * recorded_span / 2 < span < 0.95 * recorded_span, f"rate 2 should halve the {recorded_span} s span, got {span:.2f} s"


def test_replay_loops_until_stopped(ros_domain: int, ros_client, tmp_path: Path) -> None:
    from std_msgs.msg import String

    from ros_harness import NodeProcess, icl_command

    recording = tmp_path / "chatter.mcap"
    _make_recording(recording)
    chatter: list = []
    ros_client.node.create_subscription(String, "/chatter", chatter.append, 10)
    args = [str(recording), "--rate", "20", "--loop", "--topics", "/chatter", "--wait-for-subscribers", "30"]
    with NodeProcess(icl_command("replay", *args), ros_domain) as replay:
        ros_client.spin_until(lambda: len(chatter) > 2 * N_CHATTER, 40, "a second pass of the recording")
        assert replay.stop(signal.SIGINT) == 0
    assert [m.data for m in chatter[N_CHATTER:2 * N_CHATTER]] == [f"hello {i}" for i in range(N_CHATTER)]


def test_replay_names_a_missing_recording(tmp_path: Path) -> None:
    from ros_harness import icl_command

    result = subprocess.run(icl_command("replay", str(tmp_path / "nope.mcap")), capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "no such recording" in result.stderr
