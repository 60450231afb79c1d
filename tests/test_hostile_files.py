"""Crafted recordings, malformed samples and faults of the disk: each gets a one-line refusal or a
counted skip, within bounded memory and time, and nothing a sender does cuts off the others.

The crafted MCAP files are built from mcap's own record classes (or its writer), with the lengths,
sizes and CRCs a hostile file would claim.
"""
from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import time
import zlib
from pathlib import Path

import pytest
import yaml
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Channel, DataEnd, Footer, Header, Message, Schema
from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
from mcap.writer import MCAP0_MAGIC, Writer

from icl_bringup.ros.mcap_io import (MAX_CHUNK_BYTES, MAX_MESSAGE_BYTES, METADATA_FILE, ReadReport, RecordingFailed,
                                     RecordingWriter, WriterOptions, iter_records)

GOOD = b"\x00\x01\x00\x00\x06\x00\x00\x00hello\x00"  # std_msgs/String "hello" as CDR


def _head(builder: RecordBuilder, topic: str = "/chatter", schema_name: str = "std_msgs/msg/String",
          metadata: dict[str, str] | None = None) -> None:
    Header(profile=Profile.ROS2, library="crafted").write(builder)
    Schema(id=1, name=schema_name, encoding=SchemaEncoding.ROS2, data=b"string data\n").write(builder)
    Channel(id=1, topic=topic, message_encoding=MessageEncoding.CDR, schema_id=1, metadata=metadata or {}).write(builder)


def _message_bytes(log_time: int, data: bytes) -> bytes:
    builder = RecordBuilder()
    Message(channel_id=1, log_time=log_time, publish_time=log_time, sequence=0, data=data).write(builder)
    return builder.end()


def _chunk_record(records: bytes, compressed: bytes, compression: str = "zstd", uncompressed_size: int | None = None,
                  crc: int | None = None, data_length: int | None = None) -> bytes:
    """A Chunk record holding ``compressed``, claiming what it is told to (defaults: the truth)."""
    body = struct.pack("<QQQI", 0, 0, len(records) if uncompressed_size is None else uncompressed_size,
                       zlib.crc32(records) if crc is None else crc)
    body += struct.pack("<I", len(compression)) + compression.encode()
    body += struct.pack("<Q", len(compressed) if data_length is None else data_length) + compressed
    return struct.pack("<BQ", Opcode.CHUNK, len(body)) + body


def _crafted(path: Path, *middle: bytes, end: bool = True, **head) -> Path:
    """An MCAP file: magic, header, schema and channel, the ``middle`` records, then (``end``) a data
    end, a footer and the magic again."""
    builder = RecordBuilder()
    _head(builder, **head)
    data = MCAP0_MAGIC + builder.end() + b"".join(middle)
    if end:
        tail = RecordBuilder()
        DataEnd(data_section_crc=0).write(tail)
        Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(tail)
        data += tail.end() + MCAP0_MAGIC
    path.write_bytes(data)
    return path


def _zstd_of_zeros(size: int) -> bytes:
    """``size`` zero bytes zstd-compressed, streamed (never ``size`` bytes in memory at once)."""
    compressor = zstandard.ZstdCompressor().compressobj()
    block, parts = bytes(1 << 20), []
    for _ in range(size // len(block)):
        parts.append(compressor.compress(block))
    return b"".join(parts) + compressor.flush()


def _replay(*args: str) -> subprocess.CompletedProcess:
    """``icl replay`` in a process of its own, on a domain nobody uses, with a time limit."""
    from icl_common.core.processes import VENV_BIN, ros_environment
    from ros_harness import next_domain_id

    return subprocess.run([str(VENV_BIN / "icl"), "replay", *args], env=ros_environment(next_domain_id()),
                          capture_output=True, text=True, timeout=60)


def _one_line_refusal(result: subprocess.CompletedProcess, named: str) -> None:
    assert result.returncode == 1, result.stderr
    assert "Traceback" not in result.stderr and named in result.stderr, result.stderr
    assert len(result.stderr.strip().splitlines()) <= 3, result.stderr


# --- finding: crafted bags -----------------------------------------------------------------

def test_a_yaml_alias_bomb_in_offered_qos_profiles_is_refused_at_once(tmp_path: Path) -> None:
    """1.3 kB of YAML whose ``depth`` is 9**9 items: refused without walking them."""
    from icl_bringup.ros.mcap_io import _legacy_profiles, offered_qos_yaml

    anchors = "  a0: &a0 [x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"  a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]\n" for i in range(1, 9))
    text = offered_qos_yaml(_legacy_profiles("volatile")).replace("  depth: 0\n", anchors + "  depth: *a8\n")
    assert len(text) < 2000
    recording = _crafted(tmp_path / "bomb.mcap", _message_bytes(0, GOOD), metadata={"offered_qos_profiles": text})
    started = time.monotonic()
    result = _replay(str(recording))
    assert time.monotonic() - started < 30
    _one_line_refusal(result, "offered_qos_profiles holds a profile with a bad depth, duration or flag: depth=[[[[...]")


@pytest.mark.parametrize("claimed", [2**40, 2**63, 2**64 - 1])
def test_a_chunk_claiming_more_bytes_than_the_file_has_ends_the_read_with_a_note(tmp_path: Path, claimed: int) -> None:
    records = _message_bytes(0, GOOD)
    good_chunk = _chunk_record(records, zstandard.compress(records))
    liar = _chunk_record(records, zstandard.compress(records), data_length=claimed)
    recording = _crafted(tmp_path / "claims.mcap", good_chunk, liar)
    report = ReadReport()
    assert [m.cdr for m in iter_records(recording, report)] == [GOOD]
    assert report.stopped and f"claims {claimed} bytes" in report.stopped


@pytest.mark.parametrize("claimed", [2**40, 2**63])
def test_a_chunk_claiming_a_huge_uncompressed_size_is_skipped_unread(tmp_path: Path, claimed: int) -> None:
    records = _message_bytes(0, GOOD)
    recording = _crafted(tmp_path / "huge.mcap", _chunk_record(records, zstandard.compress(records), uncompressed_size=claimed),
                         _chunk_record(records, zstandard.compress(records)))
    report = ReadReport()
    assert [m.cdr for m in iter_records(recording, report)] == [GOOD]
    assert report.skipped == {f"chunks larger than {MAX_CHUNK_BYTES} bytes uncompressed (the size bound)": 1}


def test_a_zstd_bomb_is_decompressed_only_to_its_stated_size(tmp_path: Path) -> None:
    """A chunk that says 1 kB and decompresses to 1 GiB: at most 1 kB + 1 byte is decompressed."""
    import resource

    records = _message_bytes(0, GOOD)
    bomb = _chunk_record(records, _zstd_of_zeros(1 << 30), uncompressed_size=1000)
    recording = _crafted(tmp_path / "bomb.mcap", bomb, _chunk_record(records, zstandard.compress(records)))
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    report = ReadReport()
    assert [m.cdr for m in iter_records(recording, report)] == [GOOD]
    assert report.skipped == {"chunks whose data is not their stated size": 1}
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 200_000  # kB: far from 1 GiB


def test_messages_over_the_size_bound_are_skipped_and_not_published(tmp_path: Path) -> None:
    recording = tmp_path / "big.mcap"
    with open(recording, "wb") as stream:  # what an honest writer makes of 3 huge messages: 20 kB
        writer = Writer(stream)
        writer.start(profile=Profile.ROS2, library="crafted")
        schema = writer.register_schema("std_msgs/msg/String", SchemaEncoding.ROS2, b"string data\n")
        channel = writer.register_channel("/chatter", MessageEncoding.CDR, schema)
        huge = GOOD[:4] + struct.pack("<I", MAX_MESSAGE_BYTES) + bytes(MAX_MESSAGE_BYTES)
        for i, data in enumerate([GOOD, huge, huge, huge, GOOD]):
            writer.add_message(channel, log_time=i, data=data, publish_time=i)
        writer.finish()
    assert recording.stat().st_size < 100_000
    report = ReadReport()
    assert [m.cdr for m in iter_records(recording, report)] == [GOOD, GOOD]
    assert report.skipped == {f"messages larger than {MAX_MESSAGE_BYTES} bytes (the size bound)": 3}
    result = _replay(str(recording))
    assert result.returncode == 0, result.stderr
    assert f"skipped 3 messages larger than {MAX_MESSAGE_BYTES} bytes" in result.stderr


@pytest.mark.parametrize("damage", ["crc", "zstd", "lz4"])
def test_a_chunk_with_a_bad_crc_or_data_is_skipped_and_counted(tmp_path: Path, damage: str) -> None:
    records = _message_bytes(0, GOOD)
    if damage == "crc":
        bad = _chunk_record(records, zstandard.compress(records), crc=zlib.crc32(records) ^ 1)
        reason = "chunks whose CRC does not match their data"
    else:
        bad = _chunk_record(records, b"\x28\xb5\x2f\xfd" + b"\xff" * 40, compression=damage)
        reason = "chunks whose data does not decompress"
    recording = _crafted(tmp_path / "bad.mcap", bad, _chunk_record(records, zstandard.compress(records)))
    report = ReadReport()
    assert [m.cdr for m in iter_records(recording, report)] == [GOOD]
    assert report.skipped == {reason: 1}


def test_a_5000_character_schema_name_is_refused_in_one_line(tmp_path: Path) -> None:
    recording = _crafted(tmp_path / "name.mcap", _message_bytes(0, GOOD), schema_name="a" * 5000 + "/msg/String")
    _one_line_refusal(_replay(str(recording)), "longer than 255 characters")
    recording = _crafted(tmp_path / "name2.mcap", _message_bytes(0, GOOD), schema_name="a" * 240 + "/msg/S")
    _one_line_refusal(_replay(str(recording)), "its package is not an installed ROS message package")


@pytest.mark.parametrize("topic", ["/rosout", "/parameter_events", "no topic", "/a//b"])
def test_infrastructure_topics_and_bad_names_are_not_replayed(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                              topic: str) -> None:
    from icl_bringup.ros.mcap_replay import load_messages

    recording = _crafted(tmp_path / "infra.mcap", _message_bytes(0, GOOD), topic=topic)
    with pytest.raises(ValueError, match="holds nothing to replay"):
        load_messages(recording, None)
    assert "skipped 1 messages on " in capsys.readouterr().err
    _one_line_refusal(_replay(str(recording)), "holds nothing to replay")


def test_a_2_to_the_63_ns_gap_is_shortened_with_a_note(capsys: pytest.CaptureFixture[str]) -> None:
    from icl_bringup.ros.mcap_io import RecordedMessage
    from icl_bringup.ros.mcap_replay import MAX_GAP_S, schedule

    messages = [RecordedMessage("/chatter", "std_msgs/msg/String", t, t, GOOD, ())
                for t in (0, 10**8, 2**63, 2**63 + 10**8, 2**64 - 1)]
    assert schedule(messages, 1e-3) == [0.0, MAX_GAP_S, 2 * MAX_GAP_S, 3 * MAX_GAP_S, 4 * MAX_GAP_S]
    assert f"shortened 4 gaps between messages longer than {MAX_GAP_S:.0f} s (at --rate 0.001)" in capsys.readouterr().err
    assert schedule(messages, 1.0) == pytest.approx([0.0, 0.1, 0.1 + MAX_GAP_S, 0.2 + MAX_GAP_S, 0.2 + 2 * MAX_GAP_S])


# --- finding: a malformed sample and the sender's later messages ---------------------------

def test_replay_raw_never_publishes_an_empty_sample(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """An empty sample stalls its Fast DDS writer: nothing after it would arrive."""
    from icl_bringup.ros.mcap_replay import channels_of, deserializable, load_messages

    recording = _crafted(tmp_path / "empty.mcap", *(_message_bytes(i, b"" if i == 0 else GOOD) for i in range(10)))
    messages = load_messages(recording, None)
    kept = deserializable(messages, channels_of(messages), recording, raw=True)
    assert [m.cdr for m in kept] == [GOOD] * 9
    assert "skipped 1 of 10 messages shorter than a CDR header" in capsys.readouterr().err


@pytest.mark.ros
def test_replay_raw_of_a_bag_with_an_empty_sample_delivers_every_good_instruction(
        ros_domain: int, ros_client, tmp_path: Path) -> None:
    from std_msgs.msg import String

    from icl_common.ros.nodes import EVENT_QOS
    from ros_harness import NodeProcess, icl_command

    instructions = [String(data=f"find the apple {i}") for i in range(9)]
    from rclpy.serialization import serialize_message

    payloads = [b"", *(serialize_message(message) for message in instructions)]
    recording = _crafted(tmp_path / "empty.mcap", *(_message_bytes(i * 1000, data) for i, data in enumerate(payloads)),
                         topic="/instruction")
    received: list = []
    ros_client.node.create_subscription(String, "/instruction", received.append, EVENT_QOS)
    with NodeProcess(icl_command("replay", str(recording), "--raw", "--wait-for-subscribers", "30"), ros_domain) as replay:
        ros_client.spin_until(lambda: not replay.alive(), 40, "the replay to finish")
        ros_client.spin_until(lambda: len(received) == 9, 10, "the 9 good instructions")
        assert replay.process.returncode == 0, replay.log()
    assert [m.data for m in received] == [m.data for m in instructions]


@pytest.mark.ros
def test_a_malformed_instruction_is_counted_as_dropped_and_the_senders_next_ones_answered(
        ros_domain: int, ros_client) -> None:
    from std_msgs.msg import String

    from icl_common.core import topics
    from icl_common.ros.nodes import EVENT_QOS, LATCHED_QOS
    from ros_harness import NodeProcess, collect, wait_for_subscribers

    errors = collect(ros_client, String, "/" + topics.INSTRUCTION_ERROR_TOPIC,
                     qos=EVENT_QOS.__class__(depth=100, reliability=LATCHED_QOS.reliability, durability=LATCHED_QOS.durability))
    plans = collect(ros_client, String, "/" + topics.STAGES_TOPIC,
                    qos=EVENT_QOS.__class__(depth=100, reliability=LATCHED_QOS.reliability, durability=LATCHED_QOS.durability))
    publisher = ros_client.node.create_publisher(String, "/" + topics.INSTRUCTION_TOPIC, EVENT_QOS)
    with NodeProcess("instruction_node", ros_domain) as node:
        wait_for_subscribers(ros_client, publisher)
        publisher.publish(b"\x00\x01\x00\x00\xff\xff\xff\x7f")  # a String of 2**31 characters in 4 bytes
        for i in range(5):
            publisher.publish(String(data="find the apple, take it"))
        ros_client.spin_until(lambda: len(plans) == 5 and errors, 30, "5 plans and the drop report")
        assert node.alive(), node.log()
    report = json.loads(errors[-1].data)
    assert report["dropped"] == 1 and report["text"] is None and "is not a std_msgs/String" in report["error"]


# --- finding: a full disk and a second Ctrl-C under icl record ------------------------------

@pytest.fixture
def small_disk(tmp_path: Path):
    """A 2 MiB tmpfs (needs root); skipped where it cannot be mounted."""
    mount = tmp_path / "disk"
    mount.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mount)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True)


def test_a_full_disk_keeps_what_was_written_readable_and_its_metadata(small_disk: Path) -> None:
    from rosbags.rosbag2 import Reader

    writer = RecordingWriter.create_bag(small_disk / "run", WriterOptions(chunk_size=64 * 1024, compression="none"))
    writer.add_topic("/chatter", "std_msgs/msg/String")
    payload = GOOD[:4] + struct.pack("<I", 10_001) + os.urandom(10_000) + b"\x00"
    written = 0
    with pytest.raises(RecordingFailed, match="^cannot write .*run_0.mcap: No space left on device$"):
        for written in range(10_000):
            writer.write("/chatter", payload, log_time_ns=written)
    with pytest.raises(RecordingFailed) as closed:
        writer.close()
    message = str(closed.value)
    assert "\n" not in message and "No space left on device" in message and "messages kept in" in message
    on_disk = list(iter_records(writer.path))
    assert 0 < len(on_disk) == writer.message_count < written
    metadata = yaml.safe_load((small_disk / "run" / METADATA_FILE).read_text())["rosbag2_bagfile_information"]
    assert metadata["message_count"] == len(on_disk) == metadata["topics_with_message_count"][0]["message_count"]
    with Reader(small_disk / "run") as reader:  # rosbags reads the bag as it is
        assert sum(1 for _ in reader.messages()) == len(on_disk)


@pytest.mark.ros
def test_icl_record_on_a_full_disk_says_so_in_one_line_and_keeps_the_recording(
        small_disk: Path, ros_domain: int, ros_client) -> None:
    from std_msgs.msg import String

    from ros_harness import NodeProcess, icl_command, wait_for_subscribers

    publisher = ros_client.node.create_publisher(String, "/chatter", 10)
    bag = small_disk / "run"
    with NodeProcess(icl_command("record", "--bag", str(bag), "--flush-interval", "0.1", "/chatter"), ros_domain) as recorder:
        wait_for_subscribers(ros_client, publisher)
        deadline = time.monotonic() + 60
        while recorder.alive() and time.monotonic() < deadline:
            publisher.publish(String(data=os.urandom(25_000).hex()))  # 50 kB that zstd cannot shrink much
            ros_client.spin_for(0.01)
        assert not recorder.alive(), "the recorder stops once the disk is full"
        log = recorder.log()
    assert recorder.process.returncode == 1 and "Traceback" not in log, log
    assert "icl record: cannot write run_0.mcap: No space left on device" in log, log
    metadata = yaml.safe_load((bag / METADATA_FILE).read_text())["rosbag2_bagfile_information"]
    assert metadata["message_count"] == len(list(iter_records(bag / "run_0.mcap"))) > 0


@pytest.mark.ros
def test_a_second_ctrl_c_while_icl_record_finishes_still_writes_the_metadata(
        tmp_path: Path, ros_domain: int, ros_client) -> None:
    from std_msgs.msg import String

    from ros_harness import NodeProcess, icl_command, wait_for_subscribers

    publisher = ros_client.node.create_publisher(String, "/chatter", 10)
    bag = tmp_path / "run"
    with NodeProcess(icl_command("record", "--bag", str(bag), "/chatter"), ros_domain) as recorder:
        wait_for_subscribers(ros_client, publisher)
        for i in range(20):
            publisher.publish(String(data=f"hello {i}"))
        ros_client.spin_for(0.5)
        deadline = time.monotonic() + 20
        while recorder.alive() and time.monotonic() < deadline:  # Ctrl-C, again and again, until it is done
            os.killpg(recorder.process.pid, signal.SIGINT)
            time.sleep(0.002)
        assert not recorder.alive()
        log = recorder.log()
    # the last Ctrl-Cs may land after the recording is finished and main has returned: SIGINT's own exit
    assert recorder.process.returncode in (0, -signal.SIGINT), log
    assert "Traceback" not in log and "KeyboardInterrupt" not in log and "icl record: wrote 20 messages" in log, log
    metadata = yaml.safe_load((bag / METADATA_FILE).read_text())["rosbag2_bagfile_information"]
    assert metadata["message_count"] == 20
