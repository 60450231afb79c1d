"""MCAP recording rate of camera frames: the recorder's writer against a raw file write (same run).

Frames are real renders of the kitchen (128x128 and 224x224 rgb8, distinct states of a seeded
random walk, so no frame repeats), serialised once to CDR as
``sensor_msgs/Image`` — the recorder receives CDR bytes from DDS and never serialises. Each
case writes the same messages to a fresh file; the figure is payload MB/s (1 MB = 1e6 bytes)
of the median of ``--repeats`` runs, with the file size relative to the payload.

Cases: ``raw_write`` (baseline: the CDR bytes appended to a plain file), and the MCAP writer
(:class:`icl_bringup.ros.mcap_io.RecordingWriter`, 1 MiB chunks) with compression none, lz4, zstd.
Writes bench/results/mcap.json.
"""
from __future__ import annotations

import argparse
import random
import statistics
import tempfile
import time
from pathlib import Path

from rclpy.expand_topic_name import expand_topic_name
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Image

from icl_bringup.core.bench import Figure, write_result
from icl_bringup.ros.mcap_io import COMPRESSIONS, RecordingWriter, WriterOptions
from icl_common.core.topics import CAMERA_TOPIC
from icl_sim_node.core.world import KitchenWorld, WorldConfig

RESULT = Path(__file__).resolve().parent / "results" / "mcap.json"
#: the camera topic as the recorder names it in a graph in the root namespace
TOPIC, TYPE = expand_topic_name(CAMERA_TOPIC, "icl_recorder", "/"), "sensor_msgs/msg/Image"


def rendered_frames(size: int, count: int, seed: int) -> list[bytes]:
    """CDR bytes of ``count`` distinct camera frames along a seeded random walk in the kitchen."""
    rng = random.Random(seed)
    payloads: list[bytes] = []
    seen: set[tuple] = set()
    with KitchenWorld(WorldConfig(image_size=size, seed=seed, render_cache_size=0)) as world:
        for _ in range(50 * count):
            if len(payloads) == count:
                break
            world.step(rng.choice((0, 0, 1, 2)))
            if world.state_key() in seen:
                continue  # a state seen before (a blocked move, a turn back): its frame would repeat
            seen.add(world.state_key())
            pixels = world.render()
            frame = Image(height=size, width=size, encoding="rgb8", step=size * 3)
            frame.header.frame_id = "camera"
            frame.data = pixels.tobytes()
            payloads.append(serialize_message(frame))
    if len(payloads) < count:
        raise RuntimeError(f"the walk found only {len(payloads)} distinct frames; ask for fewer than {count}")
    return payloads


def write_raw(path: Path, payloads: list[bytes]) -> None:
    """Baseline: append the bytes to a plain file."""
    with open(path, "wb") as stream:
        for payload in payloads:
            stream.write(payload)


def write_mcap(path: Path, payloads: list[bytes], compression: str) -> None:
    """The recorder's path: one channel, one message per payload, finished file."""
    writer = RecordingWriter(path, WriterOptions(compression=compression))
    writer.add_topic(TOPIC, TYPE)
    for index, payload in enumerate(payloads):
        writer.write(TOPIC, payload, log_time_ns=index * 1_000_000)
    writer.close()


def measure(case: str, payloads: list[bytes], repeats: int, folder: Path) -> dict:
    """Median MB/s over ``repeats`` writes of ``payloads`` and the resulting file size ratio."""
    payload_bytes = sum(len(p) for p in payloads)
    seconds, size = [], 0
    for repeat in range(repeats):
        path = folder / f"{case}-{repeat}.bin"
        start = time.perf_counter()
        if case == "raw_write":
            write_raw(path, payloads)
        else:
            write_mcap(path, payloads, case.removeprefix("mcap_"))
        seconds.append(time.perf_counter() - start)
        size = path.stat().st_size
        path.unlink()
    median = statistics.median(seconds)
    return {"mb_per_s": round(payload_bytes / median / 1e6, 1), "frames_per_s": round(len(payloads) / median, 1),
            "median_s": round(median, 4), "file_over_payload": round(size / payload_bytes, 4)}


def main() -> int:
    """Run every case for each frame size and write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=500, help="frames per size (default 500)")
    parser.add_argument("--repeats", type=int, default=3, help="runs per case, median reported (default 3)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[128, 224], help="frame sides (default 128 224)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--output", type=Path, default=RESULT)
    args = parser.parse_args()
    cases = ["raw_write", *(f"mcap_{name}" for name in COMPRESSIONS)]
    results: dict[str, dict] = {}
    with tempfile.TemporaryDirectory(prefix="bench-mcap-") as folder:
        for size in args.sizes:
            payloads = rendered_frames(size, args.frames, args.seed)
            by_case = {case: measure(case, payloads, args.repeats, Path(folder)) for case in cases}
            baseline = by_case["raw_write"]["mb_per_s"]
            for figures in by_case.values():
                figures["vs_raw_write"] = round(figures["mb_per_s"] / baseline, 3)
            results[f"{size}x{size}"] = {"payload_bytes_per_frame": len(payloads[0]), "cases": by_case}
            print(f"{size}x{size}: " + ", ".join(f"{case} {f['mb_per_s']} MB/s" for case, f in by_case.items()))
    report = {
        "benchmark": "mcap",
        "what": "payload MB/s of rendered rgb8 frames written to MCAP (1 MiB chunks) vs a raw file write",
        "frames": args.frames, "repeats": args.repeats, "seed": args.seed,
        "results": results,
    }
    headline = [Figure(f"MCAP writer, zstd, {size} frames", entry["cases"]["mcap_zstd"]["mb_per_s"], "MB/s",
                       "raw file write of the same bytes", entry["cases"]["raw_write"]["mb_per_s"])
                for size, entry in results.items()]
    write_result(args.output, report, headline)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
