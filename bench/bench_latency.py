"""Sense-to-act latency of the policy node over DDS against the same policy called in one process.

Frames are real renders of the kitchen (distinct states of a seeded random walk, the paper's
plan). Both cases run the same checkpoint on the same frames:

- ``in_process`` (the baseline): ``Policy.act(frame, stage text)`` called directly;
- ``dds``: a ``policy_node`` process (own ROS domain, localhost discovery, Fast DDS); this script
  plays the sim: it publishes the plan, then each frame on ``/camera/image_raw`` and its
  ``/sim/state`` document (a ``SimState`` of the same stamp whose task is the plan), as the sim
  node does, and times from the frame's publication to the arrival of the
  command (a ``/cmd_vel`` Twist, or a ``/gripper`` request, which it serves). Lock-step: the next
  frame goes out when the command has arrived.

Latencies are per frame, after ``--warmup`` frames; the figures are p50 / p95 / mean in ms.
Writes ``bench/results/latency.json``.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from geometry_msgs.msg import Twist
from sensor_msgs.msg import Image
from std_msgs.msg import String
from std_srvs.srv import SetBool

from icl_common.core import topics
from icl_common.core.processes import ros_environment, stop_process
from icl_common.ros.nodes import COMMAND_QOS, LATCHED_QOS, ContextNode
from icl_instruction_node.core.parser import PAPER_PLAN
from icl_instruction_node.core.plan import Plan
from icl_policy_node.core.commands import image_fields
from icl_policy_node.core.policy import Policy
from icl_policy_node.ros.shipped_checkpoint import shipped_checkpoint_path
from icl_sim_node.core.sim_state import SimState, TaskStatus
from icl_sim_node.core.world import KitchenWorld, WorldConfig

RESULT = Path(__file__).resolve().parent / "results" / "latency.json"
VENV_BIN = Path(sys.executable).parent


def kitchen_frames(count: int, image_size: int, seed: int) -> list[np.ndarray]:
    """``count`` renders of a seeded random walk (forward/left/right) in the kitchen layout."""
    rng = np.random.default_rng(seed)
    with KitchenWorld(WorldConfig(layout="kitchen", image_size=image_size, seed=seed)) as world:
        world.reset(seed=seed)
        frames = [world.render()]
        while len(frames) < count:
            world.step(int(rng.integers(0, 3)))
            frames.append(world.render())
    return frames


def summary(seconds: list[float]) -> dict[str, float]:
    """p50, p95 and mean in milliseconds."""
    ms = np.asarray(seconds) * 1e3
    return {"p50_ms": round(float(np.percentile(ms, 50)), 3), "p95_ms": round(float(np.percentile(ms, 95)), 3),
            "mean_ms": round(float(ms.mean()), 3), "n": int(ms.size)}


def in_process(policy: Policy, frames: list[np.ndarray], plan: Plan, warmup: int) -> list[float]:
    """Seconds per ``policy.act`` call on each frame (after ``warmup`` untimed calls)."""
    for frame in frames[:warmup]:
        policy.act(frame, plan)
    times = []
    for frame in frames[warmup:]:
        start = time.perf_counter()
        policy.act(frame, plan)
        times.append(time.perf_counter() - start)
    return times


class FakeSim(ContextNode):
    """Publishes frames and state documents like the sim node; notes when a command arrives."""

    def __init__(self, domain_id: int, plan: Plan) -> None:
        super().__init__("bench_sim", domain_id, spin_period=0.01)
        self.plan = plan
        self.camera = self.node.create_publisher(Image, topics.CAMERA_TOPIC, LATCHED_QOS)
        self.state = self.node.create_publisher(String, topics.SIM_STATE_TOPIC, LATCHED_QOS)
        self.plans = self.node.create_publisher(String, topics.STAGES_TOPIC, LATCHED_QOS)
        self.commands = 0
        self.command_time = 0.0
        self.step = 0
        self.node.create_subscription(Twist, topics.CMD_VEL_TOPIC, self._on_twist, COMMAND_QOS)
        self.node.create_service(SetBool, topics.GRIPPER_SERVICE, self._on_gripper)

    def _command(self) -> None:
        self.command_time = time.perf_counter()
        self.commands += 1

    def _on_twist(self, msg: Twist) -> None:
        if msg.linear.x != 0.0 or msg.angular.z != 0.0:  # the zero Twist of a stop is no decision
            self._command()

    def _on_gripper(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        self._command()
        response.success, response.message = True, "bench"
        return response

    def publish(self, frame: np.ndarray, event: str) -> float:
        """Publish ``frame`` then its state document (as the sim does); returns the frame's time."""
        self.step += 1
        message = Image(**image_fields(frame))
        message.header.stamp.sec = self.step  # distinct stamps: the policy pairs frame and document by stamp
        document = SimState(step=self.step, event=event, episode=1, episode_step=self.step - 1, stamp=(self.step, 0),
                            task=TaskStatus(self.plan, stage=-1, subtask_index=0))
        sent = time.perf_counter()
        self.camera.publish(message)
        self.state.publish(String(data=document.to_json()))
        return sent



def over_dds(checkpoint: Path, frames: list[np.ndarray], plan: Plan, warmup: int, domain_id: int,
             torch_threads: int, log: Path) -> list[float]:
    """Seconds from each frame's publication to the policy node's command (after ``warmup`` frames)."""
    with open(log, "w") as output:
        node = subprocess.Popen([str(VENV_BIN / "policy_node"), "--ros-args", "-p", f"checkpoint:={checkpoint}",
                                 "-p", "max_steps:=1000000", "-p", f"torch_threads:={torch_threads}"],
                                env=ros_environment(domain_id), stdout=output, stderr=subprocess.STDOUT,
                                start_new_session=True)
    sim = FakeSim(domain_id, plan)
    try:
        sim.spin_until(lambda: sim.plans.get_subscription_count() >= 1 and sim.camera.get_subscription_count() >= 1
                       and sim.state.get_subscription_count() >= 1, 60, "the policy node")
        sim.plans.publish(String(data=plan.to_json()))
        times = []
        for index, frame in enumerate(frames):
            sent = sim.publish(frame, "reset" if index == 0 else "action")
            sim.spin_until(lambda: sim.commands > index, 30, f"the command for frame {index}")
            if index >= warmup:
                times.append(sim.command_time - sent)
        return times
    finally:
        sim.close()
        stop_process(node, timeout=20.0)


def main(argv: list[str] | None = None) -> int:
    """Run both cases and write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, default=shipped_checkpoint_path())
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--torch-threads", type=int, default=1, help="in both cases (the node's default is 1)")
    parser.add_argument("--domain-id", type=int, default=220 + os.getpid() % 10)
    parser.add_argument("--output", type=Path, default=RESULT)
    args = parser.parse_args(argv)
    if not args.checkpoint.is_file():
        parser.error(f"checkpoint {str(args.checkpoint)!r} does not exist (train one or pass --checkpoint)")
    if args.frames <= args.warmup + 1:
        parser.error(f"--frames ({args.frames}) must exceed --warmup + 1 ({args.warmup + 1})")
    torch.set_num_threads(args.torch_threads)
    policy = Policy.from_checkpoint(args.checkpoint)
    frames = kitchen_frames(args.frames, policy.config.image_size, args.seed)
    baseline = in_process(policy, frames, PAPER_PLAN, args.warmup)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as folder:
        dds = over_dds(args.checkpoint.resolve(), frames, PAPER_PLAN, args.warmup, args.domain_id,
                       args.torch_threads, Path(folder) / "policy_node.log")
    result = {
        "benchmark": "latency",
        "what": "camera frame published -> command received (Twist or /gripper request), ms",
        "checkpoint": str(args.checkpoint), "image_size": policy.config.image_size, "encoder": policy.config.encoder,
        "frames": args.frames, "warmup": args.warmup, "seed": args.seed, "torch_threads": args.torch_threads,
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version()},
        "in_process": summary(baseline),
        "dds": summary(dds),
    }
    result["dds_over_in_process_p50"] = round(result["dds"]["p50_ms"] / result["in_process"]["p50_ms"], 2)
    result["dds_overhead_p50_ms"] = round(result["dds"]["p50_ms"] - result["in_process"]["p50_ms"], 3)
    args.output.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
