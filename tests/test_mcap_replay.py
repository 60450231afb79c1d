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


@pytest.mark.parametrize(("content", "named"), [
    (b"", "is not an MCAP recording (it ends before its first record)"),
    (b"PK\x03\x04 this is a zip, not a recording", "is not an MCAP recording (not a valid MCAP file, invalid magic"),
    (b"\x89MCAP0\r\n\x01" + b"\xff" * 20, "is not an MCAP recording (HEADER record has length"),
])
def test_replay_of_a_file_that_is_no_recording_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                                 content: bytes, named: str) -> None:
    from icl_bringup import replay

    corrupt = tmp_path / "corrupt.mcap"
    corrupt.write_bytes(content)
    assert replay.main([str(corrupt)]) == 1
    assert capsys.readouterr().err.startswith(f"icl replay: {corrupt} {named}")


def test_a_cut_off_recording_replays_what_it_holds_and_an_empty_one_says_so(tmp_path: Path) -> None:
    from icl_bringup.mcap_io import iter_records
    from icl_bringup.replay import load_messages

    recording = tmp_path / "run.mcap"
    _make_recording(recording)
    data = recording.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2 + 200])  # a whole chunk, then half the summary
    assert [m.cdr for m in load_messages(cut, None)] == [m.cdr for m in iter_records(recording)]
    empty = tmp_path / "empty.mcap"
    RecordingWriter(empty).close()
    with pytest.raises(ValueError, match=r"empty.mcap holds nothing to replay \(no messages\)"):
        load_messages(empty, None)


def test_replay_names_the_topics_a_recording_holds_when_none_is_wanted(tmp_path: Path,
                                                                       capsys: pytest.CaptureFixture[str]) -> None:
    from icl_bringup import replay

    recording = tmp_path / "run.mcap"
    _make_recording(recording)
    assert replay.main([str(recording), "--topics", "/odom", "/tf"]) == 1
    assert capsys.readouterr().err == (f"icl replay: {recording} holds nothing to replay "
                                       "(none on /odom, /tf; it holds /camera/image_raw, /chatter)\n")


@pytest.mark.parametrize(("options", "named"), [
    (["--rate", "0"], "--rate must be positive, got 0.0"),
    (["--rate", "nan"], "--rate must be positive, got nan"),
    (["--wait-for-subscribers", "-1"], "--wait-for-subscribers must be 0 or more seconds, got -1.0"),
    (["--rate", "fast"], "invalid float value: 'fast'"),
])
def test_bad_replay_options_exit_2_naming_the_value(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                     options: list[str], named: str) -> None:
    from icl_bringup import replay

    recording = tmp_path / "run.mcap"
    _make_recording(recording)
    with pytest.raises(SystemExit) as exited:
        replay.main([str(recording), *options])
    assert exited.value.code == 2 and named in capsys.readouterr().err


def test_bad_ros_arguments_are_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from icl_bringup import replay

    recording = tmp_path / "run.mcap"
    _make_recording(recording)
    with pytest.raises(SystemExit) as exited:
        replay.main([str(recording), "--ros-args", "-p"])
    assert exited.value.code == 2 and "icl replay: error: bad ROS arguments: " in capsys.readouterr().err
