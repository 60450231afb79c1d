"""``icl replay``: a recording is republished, typed from its schema names, with its timing; a
crafted one imports nothing but installed message packages and its undecodable messages are skipped."""
from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from icl_bringup.ros.mcap_io import RecordingWriter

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


@pytest.mark.slow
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
    from icl_bringup.ros import mcap_replay as replay

    corrupt = tmp_path / "corrupt.mcap"
    corrupt.write_bytes(content)
    assert replay.main([str(corrupt)]) == 1
    assert capsys.readouterr().err.startswith(f"icl replay: {corrupt} {named}")


def test_a_cut_off_recording_replays_what_it_holds_and_an_empty_one_says_so(tmp_path: Path) -> None:
    from icl_bringup.ros.mcap_io import iter_records
    from icl_bringup.ros.mcap_replay import load_messages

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
    from icl_bringup.ros import mcap_replay as replay

    recording = tmp_path / "run.mcap"
    _make_recording(recording)
    assert replay.main([str(recording), "--topics", "/odom", "/tf"]) == 1
    assert capsys.readouterr().err == (f"icl replay: {recording} holds nothing to replay "
                                       "(none on /odom, /tf; it holds /camera/image_raw, /chatter)\n")


@pytest.mark.parametrize(("options", "named"), [
    (["--rate", "0"], "--rate must be between 0.001 and 1000, got 0.0"),
    (["--rate", "nan"], "--rate must be between 0.001 and 1000, got nan"),
    (["--rate", "1e-300"], "--rate must be between 0.001 and 1000, got 1e-300"),
    (["--rate", "inf"], "--rate must be between 0.001 and 1000, got inf"),
    (["--wait-for-subscribers", "-1"], "--wait-for-subscribers must be 0 to 3600 seconds, got -1.0"),
    (["--wait-for-subscribers", "1e300"], "--wait-for-subscribers must be 0 to 3600 seconds, got 1e+300"),
    (["--rate", "fast"], "invalid float value: 'fast'"),
])
def test_bad_replay_options_exit_2_naming_the_value(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                     options: list[str], named: str) -> None:
    from icl_bringup.ros import mcap_replay as replay

    recording = tmp_path / "run.mcap"
    _make_recording(recording)
    with pytest.raises(SystemExit) as exited:
        replay.main([str(recording), *options])
    assert exited.value.code == 2 and named in capsys.readouterr().err


def test_bad_ros_arguments_are_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from icl_bringup.ros import mcap_replay as replay

    recording = tmp_path / "run.mcap"
    _make_recording(recording)
    with pytest.raises(SystemExit) as exited:
        replay.main([str(recording), "--ros-args", "-p"])
    assert exited.value.code == 2 and "icl replay: error: bad ROS arguments: " in capsys.readouterr().err


def _crafted_recording(path: Path, schema_name: str, payloads: list[bytes], topic: str = "/chatter") -> None:
    """An MCAP file written with the mcap library alone: one channel whose schema is named
    ``schema_name``, carrying ``payloads`` as they are."""
    from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
    from mcap.writer import Writer

    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start(profile=Profile.ROS2, library="crafted")
        schema = writer.register_schema(schema_name, SchemaEncoding.ROS2, b"string data\n")
        channel = writer.register_channel(topic, MessageEncoding.CDR, schema)
        for i, payload in enumerate(payloads):
            writer.add_message(channel, log_time=i * 1000, data=payload, publish_time=i * 1000)
        writer.finish()


@pytest.mark.parametrize("schema_name", ["this/msg/X", "antigravity/msg/Fly", "os/msg/PathLike", "../../tmp/msg/X",
                                         "icl_common/msg/X", "std_msgs/msg/__class__", "Image", "std_msgs/msg/Nope"])
def test_replay_imports_only_installed_message_packages(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                        schema_name: str) -> None:
    import sys

    from icl_bringup.ros import mcap_replay as replay

    recording = tmp_path / "crafted.mcap"
    _crafted_recording(recording, schema_name, [b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00"])
    assert replay.main([str(recording)]) == 1
    assert repr(schema_name) in capsys.readouterr().err  # the error names the schema
    assert "this" not in sys.modules and "antigravity" not in sys.modules


def test_messages_whose_cdr_does_not_deserialize_are_skipped_and_counted(tmp_path: Path,
                                                                         capsys: pytest.CaptureFixture[str]) -> None:
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from icl_bringup.ros.mcap_replay import channels_of, deserializable, load_messages

    good = serialize_message(String(data="hello"))
    recording = tmp_path / "mixed.mcap"
    _crafted_recording(recording, "std_msgs/msg/String", [good, good[:5], b"", b"\xff" * 64, good])
    messages = load_messages(recording, None)
    kept = deserializable(messages, channels_of(messages), recording)
    assert [m.cdr for m in kept] == [good, good]
    assert "skipped 3 of 5 messages whose CDR does not deserialize as their type (the first on /chatter at " \
           "log time 1000); --raw publishes them" in capsys.readouterr().err
    broken = tmp_path / "broken.mcap"
    _crafted_recording(broken, "std_msgs/msg/String", [b"", b"\x01"])
    messages = load_messages(broken, None)
    with pytest.raises(ValueError, match="holds nothing to replay \\(no message deserializes as its type\\)"):
        deserializable(messages, channels_of(messages), broken)


@pytest.mark.parametrize("raw", [False, True])
def test_replay_publishes_malformed_cdr_only_with_raw(ros_domain: int, ros_client, tmp_path: Path, raw: bool) -> None:
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from ros_harness import NodeProcess, icl_command

    good = serialize_message(String(data="hello"))
    payloads = [good, b"\x00\x01\x00\x00\xff\xff\xff\x7f", good]
    recording = tmp_path / "mixed.mcap"
    _crafted_recording(recording, "std_msgs/msg/String", payloads)
    received: list = []
    ros_client.node.create_subscription(String, "/chatter", received.append, 10, raw=True)
    args = [str(recording), "--wait-for-subscribers", "30", *(["--raw"] if raw else [])]
    with NodeProcess(icl_command("replay", *args), ros_domain) as replay:
        ros_client.spin_until(lambda: not replay.alive(), 40, "the replay to finish")
        ros_client.spin_until(lambda: len(received) >= (3 if raw else 2), 10, "the replayed messages")
        assert replay.process.returncode == 0
        assert ("skipped 1 of 3 messages" in replay.log()) != raw
    expected = payloads if raw else [good, good]
    assert [data[:len(sent)] for data, sent in zip(received, expected)] == expected  # DDS pads to 4 bytes
    assert len(received) == len(expected)
