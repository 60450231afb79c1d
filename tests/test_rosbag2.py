"""rosbag2-compatible recordings: ``icl record --bag`` makes a folder that the independent
``rosbags`` reader opens (connections, counts, QoS profiles, type hashes, messages), the MCAP
carries rosbag2's channel metadata and metadata record, and ``icl replay`` restores each topic's
recorded QoS (a latched topic reaches a late transient-local subscriber)."""
from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml
from mcap.stream_reader import MAGIC_SIZE
from mcap.reader import make_reader
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

from icl_bringup.ros.mcap_io import (LEGACY_DURABILITY_KEY, METADATA_FILE, RecordingWriter, iter_records,
                                     parse_offered_qos, type_hash)
from icl_common.core.topics import CAMERA_TOPIC, CMD_VEL_TOPIC, STAGES_TOPIC

pytestmark = pytest.mark.ros

FOREVER = QosTime(9223372036, 854775807)  # rmw's infinite duration, as publishers report it


def offer(reliability: QosReliability, durability: QosDurability) -> Qos:
    """A publisher's offer as the graph reports it (history unknown, infinite durations)."""
    return Qos(QosHistory.UNKNOWN, 0, reliability, durability, FOREVER, FOREVER, QosLiveliness.AUTOMATIC, FOREVER, False)


LATCHED = offer(QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL)
SENSOR = offer(QosReliability.BEST_EFFORT, QosDurability.VOLATILE)
COMMAND = offer(QosReliability.RELIABLE, QosDurability.VOLATILE)
TYPES = {"/latched": "std_msgs/msg/String", "/chatter": "std_msgs/msg/String", "/camera": "sensor_msgs/msg/Image"}
N_CHATTER = 20
GAP_NS = 250_000_000  # 4.75 s of chatter: time for a late subscriber to match while the replay runs
#: The graph's names as the recorder sees them (resolved in the root namespace).
CAMERA, STAGES, CMD_VEL = (f"/{name}" for name in (CAMERA_TOPIC, STAGES_TOPIC, CMD_VEL_TOPIC))


def _write_bag(folder: Path) -> RecordingWriter:
    """A bag folder with a latched plan at t=0, a best-effort 2x2 frame and N_CHATTER chatter messages."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    writer = RecordingWriter.create_bag(folder)
    writer.add_topic("/latched", TYPES["/latched"], [LATCHED])
    writer.add_topic("/camera", TYPES["/camera"], [SENSOR])
    writer.add_topic("/chatter", TYPES["/chatter"], [COMMAND])
    start = 1_700_000_000_000_000_000
    writer.write("/latched", serialize_message(String(data="find the bread")), start)
    writer.write("/camera", serialize_message(Image(height=2, width=2, encoding="rgb8", step=6, data=bytes(range(12)))), start)
    for i in range(N_CHATTER):
        writer.write("/chatter", serialize_message(String(data=f"hello {i}")), start + i * GAP_NS)
    writer.close()
    return writer


def _rosbags_read(folder: Path) -> tuple[dict, dict[str, list]]:
    """The connections of the bag by topic and its messages deserialized by rosbags from the
    definitions the bag holds (nothing of ROS or of this project is used to read it)."""
    typestore = get_typestore(Stores.EMPTY)
    messages: dict[str, list] = {}
    with Reader(folder) as reader:
        connections = {connection.topic: connection for connection in reader.connections}
        for connection in reader.connections:
            typestore.register(get_types_from_msg(connection.msgdef.data, connection.msgtype))
        for connection, _, data in reader.messages():
            messages.setdefault(connection.topic, []).append(typestore.deserialize_cdr(data, connection.msgtype))
        assert reader.message_count == sum(len(m) for m in messages.values())
        assert reader.ros_distro == "jazzy"
    for connection in connections.values():  # the bag's definitions are the installed types'
        assert typestore.hash_rihs01(connection.msgtype) == connection.digest == type_hash(connection.msgtype)
    return connections, messages


def test_a_bag_folder_reads_back_with_rosbags_and_carries_rosbag2_metadata(tmp_path: Path) -> None:
    folder = tmp_path / "run"
    writer = _write_bag(folder)
    assert sorted(p.name for p in folder.iterdir()) == ["metadata.yaml", "run_0.mcap"]
    assert writer.path == folder / "run_0.mcap"
    connections, messages = _rosbags_read(folder)
    assert {topic: c.msgtype for topic, c in connections.items()} == TYPES
    assert {topic: c.msgcount for topic, c in connections.items()} == {"/latched": 1, "/camera": 1, "/chatter": N_CHATTER}
    assert {topic: c.ext.offered_qos_profiles for topic, c in connections.items()} == {
        "/latched": [LATCHED], "/camera": [SENSOR], "/chatter": [COMMAND]}
    assert messages["/latched"][0].data == "find the bread"
    assert [m.data for m in messages["/chatter"]] == [f"hello {i}" for i in range(N_CHATTER)]
    assert (messages["/camera"][0].width, bytes(messages["/camera"][0].data)) == (2, bytes(range(12)))

    text = (folder / METADATA_FILE).read_text()
    assert "&id" not in text and not (folder / f".{METADATA_FILE}.tmp").exists()  # no YAML aliases, no leftovers
    info = yaml.safe_load(text)["rosbag2_bagfile_information"]
    assert (info["version"], info["storage_identifier"], info["ros_distro"]) == (9, "mcap", "jazzy")
    assert info["relative_file_paths"] == ["run_0.mcap"] and info["message_count"] == N_CHATTER + 2
    assert info["duration"]["nanoseconds"] == (N_CHATTER - 1) * GAP_NS
    assert info["files"][0]["path"] == "run_0.mcap" and info["files"][0]["message_count"] == N_CHATTER + 2
    latched = next(t["topic_metadata"] for t in info["topics_with_message_count"] if t["topic_metadata"]["name"] == "/latched")
    assert latched["offered_qos_profiles"][0]["durability"] == "transient_local"  # v9: policy names
    assert latched["offered_qos_profiles"][0]["deadline"] == {"sec": 9223372036, "nsec": 854775807}

    with (folder / "run_0.mcap").open("rb") as stream:
        reader = make_reader(stream)
        records = {record.name: record.metadata for record in reader.iter_metadata()}
        channels = {c.topic: c.metadata for c in reader.get_summary().channels.values()}
    assert set(records) == {"rosbag2"} and records["rosbag2"]["ROS_DISTRO"] == "jazzy"
    assert yaml.safe_load(records["rosbag2"]["serialized_metadata"]) == info
    assert channels["/camera"]["topic_type_hash"] == type_hash("sensor_msgs/msg/Image")
    assert type_hash("sensor_msgs/msg/Image").startswith("RIHS01_")
    assert parse_offered_qos(channels["/camera"]["offered_qos_profiles"]) == (SENSOR,)
    assert "reliability: best_effort" in channels["/camera"]["offered_qos_profiles"]


def test_schema_text_is_laid_out_as_rosbag2_writes_it() -> None:
    """rosbag2's LocalMessageDefinitionSource: the .msg file verbatim, then depth-first each
    dependency not yet written, in name order, after a newline and the separator."""
    from icl_bringup.ros.mcap_io import DEFINITION_SEPARATOR, message_definition, message_package_share

    text = message_definition("nav_msgs/msg/Odometry")
    odometry = (message_package_share("nav_msgs") / "msg" / "Odometry.msg").read_text()
    assert text.startswith(odometry + "\n" + DEFINITION_SEPARATOR + "\nMSG: geometry_msgs/PoseWithCovariance\n")
    names = [line.removeprefix("MSG: ") for line in text.splitlines() if line.startswith("MSG: ")]
    assert names == ["geometry_msgs/PoseWithCovariance", "geometry_msgs/Pose", "geometry_msgs/Point", "geometry_msgs/Quaternion",
                     "geometry_msgs/TwistWithCovariance", "geometry_msgs/Twist", "geometry_msgs/Vector3",
                     "std_msgs/Header", "builtin_interfaces/Time"]
    typestore = get_typestore(Stores.EMPTY)  # an independent parser reads it as the installed type
    typestore.register(get_types_from_msg(text, "nav_msgs/msg/Odometry"))
    assert typestore.hash_rihs01("nav_msgs/msg/Odometry") == type_hash("nav_msgs/msg/Odometry") != ""


def test_recorder_records_a_best_effort_camera_a_latched_plan_and_commands_into_a_bag(
        ros_domain: int, ros_client, tmp_path: Path) -> None:
    from geometry_msgs.msg import Twist
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    from icl_common.ros.nodes import COMMAND_QOS, LATCHED_QOS
    from ros_harness import NodeProcess, icl_command

    node = ros_client.node
    camera = node.create_publisher(Image, CAMERA_TOPIC, qos_profile_sensor_data)  # best-effort, volatile
    plan = node.create_publisher(String, STAGES_TOPIC, LATCHED_QOS)
    cmd_vel = node.create_publisher(Twist, CMD_VEL_TOPIC, COMMAND_QOS)
    plan.publish(String(data="find the bread"))  # before the recorder exists: it gets it by durability
    folder = tmp_path / "session"
    mcap_file = folder / "session_0.mcap"
    command = icl_command("record", "--bag", str(folder), CAMERA_TOPIC, STAGES_TOPIC, CMD_VEL_TOPIC, "--flush-interval", "0.2")
    with NodeProcess(command, ros_domain) as recorder:
        for publisher in (camera, plan, cmd_vel):
            ros_client.spin_until(lambda: publisher.get_subscription_count() >= 1, 30, f"the recorder on {publisher.topic_name}")

        def on_disk(topic: str) -> int:
            """Messages of ``topic`` written so far (none while the recorder has made the file but not
            yet written its 8-byte magic: a loaded machine shows that moment)."""
            started = mcap_file.exists() and mcap_file.stat().st_size >= MAGIC_SIZE
            return sum(1 for m in iter_records(mcap_file) if m.topic == topic) if started else 0

        frame = Image(height=4, width=4, encoding="rgb8", step=12, data=bytes(48))
        turn = Twist()
        turn.angular.z = 1.0
        # best-effort and volatile deliveries may drop the first samples: send until some are on disk
        deadline = time.monotonic() + 30
        while on_disk(CAMERA) < 5 or on_disk(CMD_VEL) < 3:
            camera.publish(frame)
            cmd_vel.publish(turn)
            ros_client.spin_for(0.05)
            assert recorder.alive() and time.monotonic() < deadline, recorder.log()
        ros_client.spin_until(lambda: on_disk(STAGES) == 1, 10, "the latched plan on disk")
        assert recorder.stop(signal.SIGINT) == 0, recorder.log()
    connections, messages = _rosbags_read(folder)
    reliability = {topic: c.ext.offered_qos_profiles[0].reliability for topic, c in connections.items()}
    durability = {topic: c.ext.offered_qos_profiles[0].durability for topic, c in connections.items()}
    assert reliability == {CAMERA: QosReliability.BEST_EFFORT, STAGES: QosReliability.RELIABLE,
                           CMD_VEL: QosReliability.RELIABLE}
    assert durability == {CAMERA: QosDurability.VOLATILE, STAGES: QosDurability.TRANSIENT_LOCAL,
                          CMD_VEL: QosDurability.VOLATILE}
    assert {topic: c.msgcount for topic, c in connections.items()} == {topic: len(m) for topic, m in messages.items()}
    assert len(messages[CAMERA]) >= 5 and messages[CAMERA][0].width == 4
    assert [m.data for m in messages[STAGES]] == ["find the bread"]
    assert messages[CMD_VEL][0].angular.z == 1.0
    assert "wrote" in recorder.log() and str(folder) in recorder.log()


def test_replay_restores_the_recorded_qos_so_a_late_subscriber_gets_the_latched_topic(
        ros_domain: int, ros_client, tmp_path: Path) -> None:
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    from ros_harness import NodeProcess, collect, icl_command

    folder = tmp_path / "run"
    _write_bag(folder)
    chatter = collect(ros_client, String, "/chatter", qos=10)
    with NodeProcess(icl_command("replay", str(folder)), ros_domain) as replay:
        ros_client.spin_until(lambda: len(chatter) >= 1, 30, "the replay to start")  # the latched plan is out
        late_latched = collect(ros_client, String, "/latched")  # reliable, transient-local
        late_volatile = collect(ros_client, String, "/latched", qos=QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        ros_client.spin_until(lambda: len(late_latched) >= 1, 20, "the latched message at the late subscriber")
        offered = {topic: ros_client.node.get_publishers_info_by_topic(topic)[0].qos_profile for topic in TYPES}
        ros_client.spin_until(lambda: not replay.alive(), 30, "the replay to finish")
        assert replay.process.returncode == 0, replay.log()
    assert [m.data for m in late_latched] == ["find the bread"]
    assert late_volatile == []  # it came by durability, not by a second publication
    assert offered["/latched"].durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert offered["/camera"].reliability == ReliabilityPolicy.BEST_EFFORT
    assert (offered["/chatter"].reliability, offered["/chatter"].durability) == (ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)


# --- bad input ------------------------------------------------------------------------------
def test_bag_onto_an_existing_folder_is_refused_and_nothing_is_overwritten(tmp_path: Path,
                                                                          capsys: pytest.CaptureFixture[str]) -> None:
    from icl_bringup.ros import recorder

    existing = tmp_path / "run"
    existing.mkdir()
    (existing / "metadata.yaml").write_text("keep me")
    with pytest.raises(SystemExit) as exited:
        recorder.main(["--bag", str(existing)])
    assert exited.value.code == 2 and f"bag folder {existing} exists; choose a new name" in capsys.readouterr().err
    assert [p.name for p in existing.iterdir()] == ["metadata.yaml"] and (existing / "metadata.yaml").read_text() == "keep me"
    for planted in (existing, tmp_path / "link"):  # a folder, or a symlink to one, made after the check
        if planted.name == "link":
            planted.symlink_to(existing)
        with pytest.raises(FileExistsError):
            RecordingWriter.create_bag(planted)
    assert [p.name for p in existing.iterdir()] == ["metadata.yaml"]


def test_bag_folder_planted_between_the_check_and_the_mkdir_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    from icl_bringup.ros import recorder

    folder = tmp_path / "run"
    checked = recorder.parse_args

    def check_then_plant(argv: list[str]) -> object:
        args = checked(argv)
        folder.mkdir()
        return args

    monkeypatch.setattr(recorder, "parse_args", check_then_plant)
    assert recorder.main(["--bag", str(folder)]) == 2
    assert f"bag folder {folder} appeared after it was checked" in capsys.readouterr().err
    assert list(folder.iterdir()) == []


def test_an_unwritable_bag_path_is_a_clear_error(capsys: pytest.CaptureFixture[str]) -> None:
    from icl_bringup.ros import recorder

    unwritable = Path("/sys/icl_record_test_bag")  # sysfs: no one may create a folder there
    assert recorder.main(["--bag", str(unwritable)]) == 2
    error = capsys.readouterr().err
    assert error.startswith(f"icl record: cannot create {unwritable}: ") and ("not permitted" in error or "denied" in error)
    assert not unwritable.exists()


@pytest.mark.parametrize(("metadata", "named"), [
    (None, "has no metadata.yaml (was the recorder killed?)"),
    ("rosbag2_bagfile_information: [", "metadata.yaml is unusable (not rosbag2 metadata: "),
    ("just text", "metadata.yaml is unusable (not rosbag2 metadata: "),
    ("rosbag2_bagfile_information: {relative_file_paths: 7}", "its relative_file_paths is not a list of file names"),
    ("rosbag2_bagfile_information: {relative_file_paths: [../../etc/passwd]}", "it lists passwd, which the folder lacks"),
    ("[" * 1_000, "metadata.yaml is unusable (not rosbag2 metadata: maximum recursion depth"),
])
def test_a_bag_without_a_usable_metadata_yaml_replays_its_mcap_files_with_a_note(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], metadata: str | None, named: str) -> None:
    from icl_bringup.ros.mcap_replay import load_messages

    folder = tmp_path / "run"
    _write_bag(folder)
    if metadata is None:
        (folder / METADATA_FILE).unlink()  # what a SIGKILLed recorder leaves
    else:
        (folder / METADATA_FILE).write_text(metadata)
    messages = load_messages(folder, None)
    assert len(messages) == N_CHATTER + 2 and messages[0].offered_qos in ((LATCHED,), (SENSOR,))
    error = capsys.readouterr().err
    assert error.startswith("icl replay: ") and named in error and "reading the folder's .mcap files" in error


def test_a_folder_that_is_no_bag_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from icl_bringup.ros import mcap_replay as replay

    (tmp_path / "notes.txt").write_text("no recording here")
    assert replay.main([str(tmp_path)]) == 1
    assert f"icl replay: {tmp_path} is not a recording: {tmp_path} has no metadata.yaml (was the recorder killed?), " \
           "and it holds no .mcap file" in capsys.readouterr().err


@pytest.mark.parametrize("qos_text", ["- 3", "{a: 1}", "- history: keep_last\n", "!!python/object:os.system x",
                                      "- {history: 1, depth: -1, reliability: 1, durability: 1, deadline: {sec: 0, nsec: 0}, "
                                      "lifespan: {sec: 0, nsec: 0}, liveliness: 1, liveliness_lease_duration: {sec: x, nsec: 0}, "
                                      "avoid_ros_namespace_conventions: false}"])
def test_a_channel_with_malformed_qos_profiles_is_refused_naming_it(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                                   qos_text: str) -> None:
    from icl_bringup.ros import mcap_replay as replay

    recording = tmp_path / "crafted.mcap"
    _crafted_recording(recording, {"offered_qos_profiles": qos_text})
    assert replay.main([str(recording)]) == 1
    error = capsys.readouterr().err
    assert error.startswith(f"icl replay: {recording}: channel /chatter: offered_qos_profiles ")


def test_recordings_without_qos_profiles_keep_the_old_rule(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """No profiles: reliable and volatile; the recorder's earlier ``icl_durability`` key: its durability."""
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    from icl_bringup.ros.mcap_replay import DEFAULT_QOS, channels_of, load_messages, publisher_qos

    plain, legacy = tmp_path / "plain.mcap", tmp_path / "legacy.mcap"
    _crafted_recording(plain, {})
    _crafted_recording(legacy, {LEGACY_DURABILITY_KEY: "transient_local"})
    assert channels_of(load_messages(plain, None))["/chatter"][1] == DEFAULT_QOS
    qos = channels_of(load_messages(legacy, None))["/chatter"][1]
    assert (qos.reliability, qos.durability) == (ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)
    assert publisher_qos("/mixed", [LATCHED, SENSOR]) == DEFAULT_QOS  # disagreeing publishers, as ros2 bag play
    assert "the recorded publishers of /mixed offered different QoS" in capsys.readouterr().err


def _crafted_recording(path: Path, channel_metadata: dict[str, str]) -> None:
    """A std_msgs/String recording on /chatter written with the mcap library alone."""
    from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
    from mcap.writer import Writer
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start(profile=Profile.ROS2, library="crafted")
        schema = writer.register_schema("std_msgs/msg/String", SchemaEncoding.ROS2, b"string data\n")
        channel = writer.register_channel("/chatter", MessageEncoding.CDR, schema, channel_metadata)
        writer.add_message(channel, log_time=0, data=serialize_message(String(data="hi")), publish_time=0)
        writer.finish()


def test_icl_record_help_names_the_bag_form() -> None:
    from ros_harness import icl_command

    result = subprocess.run(icl_command("record", "--help"), capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and "--bag DIR" in result.stdout and "metadata.yaml" in result.stdout
