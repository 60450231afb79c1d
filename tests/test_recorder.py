"""The MCAP recorder: a session of the running sim node, read back with the mcap + mcap_ros2 readers."""
from __future__ import annotations

import json
import signal
import subprocess
from pathlib import Path

import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory

from icl_bringup.ros.mcap_io import (DEFINITION_SEPARATOR, RecordingWriter, WriterOptions, iter_records, message_definition,
                                     parse_offered_qos, type_hash)

pytestmark = pytest.mark.ros

TURNS = 5
#: What a default recording of the sim holds (the DESIGN.md topics the sim, the test and the
#: instruction publish, and the camera model beside the image).
SIM_TOPICS = {"/camera/image_raw": "sensor_msgs/msg/Image", "/camera/camera_info": "sensor_msgs/msg/CameraInfo",
              "/odom": "nav_msgs/msg/Odometry", "/sim/state": "std_msgs/msg/String",
              "/cmd_vel": "geometry_msgs/msg/Twist", "/instruction/stages": "std_msgs/msg/String"}


def test_schema_text_is_the_definition_with_its_dependencies() -> None:
    text = message_definition("nav_msgs/msg/Odometry")
    blocks = text.split(DEFINITION_SEPARATOR + "\n")
    names = [block.splitlines()[0] for block in blocks[1:]]
    assert "MSG: std_msgs/Header" in names and "MSG: builtin_interfaces/Time" in names
    assert "MSG: geometry_msgs/Quaternion" in names and len(names) == len(set(names))
    assert blocks[0].startswith("# This represents an estimate of a position and velocity")
    with pytest.raises(FileNotFoundError, match="nav_msgs/msg/Nope"):
        message_definition("nav_msgs/msg/Nope")
    with pytest.raises(ValueError, match="'Image'"):
        message_definition("Image")


def test_recorder_refuses_an_existing_output_file(tmp_path: Path) -> None:
    existing = tmp_path / "run.mcap"
    existing.write_bytes(b"keep me")
    from ros_harness import icl_command

    result = subprocess.run(icl_command("record", "-o", str(existing)), capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "exists" in result.stderr
    assert existing.read_bytes() == b"keep me"


def test_the_writer_creates_its_file_exclusively_and_never_follows_a_symlink(tmp_path: Path) -> None:
    victim = tmp_path / "victim.txt"
    victim.write_bytes(b"keep me")
    planted = tmp_path / "run.mcap"
    planted.symlink_to(victim)
    with pytest.raises(FileExistsError):
        RecordingWriter(planted)
    assert victim.read_bytes() == b"keep me"
    dangling = tmp_path / "dangling.mcap"
    dangling.symlink_to(tmp_path / "created_through_the_link")
    with pytest.raises(FileExistsError):
        RecordingWriter(dangling)
    assert not (tmp_path / "created_through_the_link").exists()


def test_recorder_refuses_a_symlink_planted_between_its_check_and_the_open(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    from icl_bringup.ros import recorder

    output, victim = tmp_path / "run.mcap", tmp_path / "victim"
    checked = recorder.parse_args

    def check_then_plant(argv: list[str]) -> object:
        args = checked(argv)
        output.symlink_to(victim)
        return args

    monkeypatch.setattr(recorder, "parse_args", check_then_plant)
    assert recorder.main(["-o", str(output)]) == 2
    assert f"output file {output} appeared after it was checked" in capsys.readouterr().err
    assert not victim.exists()
    monkeypatch.undo()
    with pytest.raises(SystemExit) as exited:  # a dangling symlink there already is refused by the check
        recorder.main(["-o", str(output)])
    assert exited.value.code == 2 and f"output file {output} exists" in capsys.readouterr().err


def test_a_default_recording_holds_the_camera_model_beside_the_image(tmp_path: Path) -> None:
    from icl_bringup.ros.recorder import DEFAULT_TOPICS, parse_args

    assert {"camera/image_raw", "camera/camera_info"} <= set(DEFAULT_TOPICS)
    assert parse_args(["-o", str(tmp_path / "run.mcap")]).topics == []  # no topic named: DEFAULT_TOPICS


@pytest.mark.parametrize(("options", "named"), [
    (["-o", "{tmp}/no/such/folder/run.mcap"], "output folder {tmp}/no/such/folder does not exist"),
    (["-o", "{tmp}/run.mcap", "--chunk-size", "0"], "--chunk-size must be positive, got 0"),
    (["-o", "{tmp}/run.mcap", "--flush-interval", "-1"], "--flush-interval must be positive, got -1.0"),
    (["-o", "{tmp}/run.mcap", "--discovery-period", "nan"], "--discovery-period must be positive, got nan"),
    (["-o", "{tmp}/run.mcap", "--flush-interval", "inf"], "--flush-interval must be at most 3600 seconds, got inf"),
    (["-o", "{tmp}/run.mcap", "--flush-interval", "1e300"], "--flush-interval must be at most 3600 seconds, got 1e+300"),
    (["-o", "{tmp}/run.mcap", "--discovery-period", "1e300"], "--discovery-period must be at most 3600 seconds, got 1e+300"),
    (["-o", "{tmp}/run.mcap", "--chunk-size", str(2**40)], f"--chunk-size must be at most 33554432 bytes, got {2**40}"),
    (["-o", "{tmp}/run.mcap", "--compression", "gzip"], "invalid choice: 'gzip'"),
    (["-o", "{tmp}/run.mcap", "--chunk-size", "big"], "invalid int value: 'big'"),
    ([], "one of the arguments -o/--output --bag is required"),
    (["-o", "{tmp}/" + "x" * 300 + ".mcap"], "File name too long"),
    (["-o", "{tmp}/run.mcap", "--bag", "{tmp}/run"], "argument --bag: not allowed with argument -o/--output"),
    (["--bag", "{tmp}/no/such/folder/run"], "output folder {tmp}/no/such/folder does not exist"),
    (["--bag", "{tmp}/" + "x" * 300], "File name too long"),
    (["--bag", "{tmp}/run", "bad topic!"], "not a topic name: bad topic! (Invalid topic name: topic name must not contain"),
])
def test_bad_recorder_options_exit_2_naming_the_value(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                       options: list[str], named: str) -> None:
    from icl_bringup.ros import recorder

    with pytest.raises(SystemExit) as exited:
        recorder.main([option.format(tmp=tmp_path) for option in options])
    assert exited.value.code == 2
    assert named.format(tmp=tmp_path) in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_bad_ros_arguments_exit_2_and_leave_no_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from icl_bringup.ros import recorder

    output = tmp_path / "run.mcap"
    with pytest.raises(SystemExit) as exited:
        recorder.main(["-o", str(output), "--ros-args", "--params-file", str(tmp_path / "nope.yaml")])
    assert exited.value.code == 2 and not output.exists()
    assert "icl record: error: bad ROS arguments: " in capsys.readouterr().err


def _record_a_session(ros_domain: int, ros_client, output: Path, recorder_args: list[str], stop_signal: int) -> None:
    """Run sim + recorder, drive TURNS left turns, wait until they are on disk, stop with ``stop_signal``."""
    from geometry_msgs.msg import Twist
    from std_msgs.msg import String

    from icl_common.ros.nodes import COMMAND_QOS
    from ros_harness import NodeProcess, collect, icl_command, sync_with_sim, wait_for_subscribers

    with NodeProcess("sim_node", ros_domain, ["--ros-args", "-p", "image_size:=32"]), \
            NodeProcess(icl_command("record", "-o", str(output), *recorder_args), ros_domain) as recorder:
        states = collect(ros_client, String, "/sim/state")
        cmd_vel = ros_client.node.create_publisher(Twist, "/cmd_vel", COMMAND_QOS)
        wait_for_subscribers(ros_client, cmd_vel, count=2, timeout=30)  # the sim and the recorder
        sync_with_sim(ros_client, states)  # one plan_error document, and /instruction/stages appears
        subscribers = {"/camera/image_raw": 1, "/odom": 1, "/sim/state": 2, "/instruction/stages": 2}
        ros_client.spin_until(lambda: all(ros_client.node.count_subscribers(topic) >= count for topic, count in subscribers.items()),
                              20, "the recorder's subscriptions")
        # The sim's latched writers keep one message: what it published before it matched the
        # recorder's readers may be only its last one. Start once the recorder has that one.
        synced_step = json.loads(states[-1].data)["step"]
        ros_client.spin_until(lambda: _last_step_on_disk(output) == synced_step, 15, "the recorder to catch up")
        turn = Twist()
        turn.angular.z = 1.0
        for expected in range(len(states) + 1, len(states) + TURNS + 1):
            cmd_vel.publish(turn)
            ros_client.spin_until(lambda: len(states) >= expected, 10, f"state {expected}")
        ros_client.spin_until(lambda: _last_step_on_disk(output) == synced_step + TURNS, 15, "the turns on disk")
        exit_code = recorder.stop(stop_signal)
        assert exit_code == (0 if stop_signal != signal.SIGKILL else -signal.SIGKILL), recorder.log()


def _last_step_on_disk(path: Path) -> int | None:
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String

    states = [m for m in iter_records(path) if m.topic == "/sim/state"] if path.exists() else []
    return json.loads(deserialize_message(states[-1].cdr, String).data)["step"] if states else None


def _check_states(states: list[dict]) -> None:
    """The start-up reset (unless the latched writer had replaced it), the sync probe's answer, the turns."""
    events = [state["event"] for state in states]
    assert events in (["reset", "plan_error", *["action"] * TURNS], ["plan_error", *["action"] * TURNS]), events
    steps = [state["step"] for state in states]
    assert steps == list(range(steps[0], steps[0] + len(steps)))


@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_recorded_session_reads_back_with_the_mcap_ros2_decoder(ros_domain: int, ros_client, tmp_path: Path,
                                                                 stop_signal: int) -> None:
    output = tmp_path / "run.mcap"
    _record_a_session(ros_domain, ros_client, output, ["--flush-interval", "0.2"], stop_signal)
    with output.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None, "a cleanly stopped recording has a summary"
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        assert {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()} == SIM_TOPICS
        # rosbag2's channel metadata (the publishers' offers, the type hash) and metadata record
        offers = {c.topic: parse_offered_qos(c.metadata["offered_qos_profiles"]) for c in summary.channels.values()}
        assert {offers[topic][0].durability.name for topic in ("/sim/state", "/instruction/stages")} == {"TRANSIENT_LOCAL"}
        assert offers["/cmd_vel"][0].durability.name == "VOLATILE" and all(len(o) >= 1 for o in offers.values())
        assert all(c.metadata["topic_type_hash"] == type_hash(SIM_TOPICS[c.topic]) != "" for c in summary.channels.values())
        assert [record.name for record in reader.iter_metadata()] == ["rosbag2"]
        decoded = list(reader.iter_decoded_messages(log_time_order=False))
    counts = {topic: sum(1 for _, c, _, _ in decoded if c.topic == topic) for topic in SIM_TOPICS if topic != "/sim/state"}
    assert counts == {"/camera/image_raw": TURNS + 1, "/camera/camera_info": TURNS + 1, "/odom": TURNS + 1,
                      "/cmd_vel": TURNS, "/instruction/stages": 1}
    _check_states([json.loads(m.data) for _, c, _, m in decoded if c.topic == "/sim/state"])
    log_times = [message.log_time for _, _, message, _ in decoded]
    assert log_times == sorted(log_times)
    by_topic = {c.topic: m for _, c, _, m in decoded}
    assert (by_topic["/camera/image_raw"].width, by_topic["/camera/image_raw"].encoding) == (32, "rgb8")
    assert by_topic["/cmd_vel"].angular.z == 1.0 and by_topic["/odom"].child_frame_id == "base_link"
    assert (by_topic["/camera/camera_info"].width, by_topic["/camera/camera_info"].header.frame_id) == \
        (32, by_topic["/camera/image_raw"].header.frame_id)


def test_a_sigkilled_recording_keeps_every_closed_chunk(ros_domain: int, ros_client, tmp_path: Path) -> None:
    output = tmp_path / "killed.mcap"
    _record_a_session(ros_domain, ros_client, output, ["--all", "--flush-interval", "0.2"], signal.SIGKILL)
    with output.open("rb") as stream, pytest.raises(McapError):
        make_reader(stream).get_summary()  # no footer: the writer really died
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    decoded: dict[str, list] = {}
    decoder_factory = DecoderFactory()
    with output.open("rb") as stream:
        try:
            for record in StreamReader(stream, validate_crcs=True).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    channel = channels[record.channel_id]
                    decode = decoder_factory.decoder_for(channel.message_encoding, schemas[channel.schema_id])
                    decoded.setdefault(channel.topic, []).append(decode(record.data))
        except McapError:
            pass  # the reader reached the unfinished end of the file
    assert set(decoded) == set(SIM_TOPICS), \
        "--all records every topic but /rosout and /parameter_events"
    _check_states([json.loads(m.data) for m in decoded["/sim/state"]])
    assert len(decoded["/camera/image_raw"]) == TURNS + 1


def test_writer_chunks_reach_the_disk_before_the_file_is_finished(tmp_path: Path) -> None:
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    path = tmp_path / "open.mcap"
    writer = RecordingWriter(path, WriterOptions(chunk_size=256, compression="lz4"))
    writer.add_topic("/chatter", "std_msgs/msg/String")
    written = 42  # deterministic sizes: the last chunk is still open after message 42
    for i in range(written):
        writer.write("/chatter", serialize_message(String(data=f"message {i:02d} " + "x" * 40)), log_time_ns=1000 + i)
    on_disk = [m.log_time_ns for m in iter_records(path)]  # while the writer is still open
    assert 0 < len(on_disk) < written and on_disk == list(range(1000, 1000 + len(on_disk)))
    writer.flush()
    assert len(list(iter_records(path))) == written
    writer.close()
    assert len(list(iter_records(path))) == written
