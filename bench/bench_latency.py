"""Sense-to-act latency of the policy node over DDS against the same policy called in one process
and against a bare rclpy echo (the floor of any node over DDS).

Frames are real renders of the kitchen (distinct states of a seeded random walk, the paper's
plan). The cases run the same checkpoint on the same frames:

- ``in_process``: ``Policy.act(frame, stage plan)`` called directly;
- ``echo`` (the floor): a process (``--echo-node``, run by :func:`icl_common.ros.nodes.run_node`
  like every node, with the policy's camera subscription) that answers each frame with a Twist
  at once: DDS, serialisation of the frame and two rclpy executors, no work;
- ``dds``: a ``policy_node`` process (sim mode); this script plays the sim: it publishes the
  plan, then each frame on ``camera/image_raw`` and its ``sim/state`` document (a ``SimState`` of
  the same stamp whose task is the plan), as the sim node does, and times from the frame's
  publication to the arrival of the command (a ``cmd_vel`` Twist, or a ``gripper`` request, which
  it serves). Lock-step: the next frame goes out when the command has arrived;
- ``dds_camera``: the same in camera mode (``mode:=camera``, ``min_action_period:=0``): the frame
  alone causes the command.

Each process has its own ROS domain, localhost discovery, Fast DDS. ``--runs`` repeats every
case, ``in_process`` included (interleaved, so a busy spell of the shared machine hits all of
them); each run's figures and the load average (1 min, ``os.getloadavg``) before it are kept, and
the summary is the run with the median ``dds`` p95. Latencies are per frame, after ``--warmup``
frames; the figures are p50 / p95 / mean in ms, each also as the excess over the echo of the same
run. Each run's ``budget_ms`` is what the node may take: its ``in_process`` p95 + its ``echo`` p95
+ :data:`NODE_ALLOWANCE_MS`; ``within_budget`` says whether its ``dds`` p95 stayed inside. The
headline's figures are each case's p95, the median over the runs (``median_p95_ms``).
Writes ``bench/results/latency.json`` (or ``--output``).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from geometry_msgs.msg import Twist
from rclpy import node as rclpy_node
from sensor_msgs.msg import Image
from std_msgs.msg import String
from std_srvs.srv import SetBool

from icl_bringup.core.bench import Figure, load_average, write_result
from icl_common.core import topics
from icl_common.core.processes import VENV_BIN, ros_environment, stop_process
from icl_common.ros.nodes import COMMAND_QOS, LATCHED_QOS, ContextNode, MatchingSubscription, run_node
from icl_instruction_node.core.parser import PAPER_PLAN
from icl_instruction_node.core.plan import Plan
from icl_policy_node.core.commands import image_fields
from icl_policy_node.core.policy import Policy
from icl_policy_node.ros.policy_node import CAMERA_DEPTH
from icl_policy_node.ros.shipped_checkpoint import shipped_checkpoint_path
from icl_sim_node.core.sim_state import SimState, TaskStatus
from icl_sim_node.core.world import KitchenWorld, WorldConfig

RESULT = Path(__file__).resolve().parent / "results" / "latency.json"
#: The process cases and the command line of each (after the interpreter or console script).
CASES = ("echo", "dds", "dds_camera")
#: What the policy node may add to inference and DDS (the echo) at p95, in ms.
NODE_ALLOWANCE_MS = 0.5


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



class EchoNode(rclpy_node.Node):
    """The floor: answers every camera frame with a forward Twist, at once (``--echo-node``)."""

    def __init__(self) -> None:
        super().__init__("bench_echo")
        self.twist = Twist()
        self.twist.linear.x = 0.25
        self.commands = self.create_publisher(Twist, topics.CMD_VEL_TOPIC, COMMAND_QOS)
        self.camera = MatchingSubscription(self, Image, topics.CAMERA_TOPIC, self._on_image, CAMERA_DEPTH)

    def _on_image(self, msg: Image) -> None:
        self.commands.publish(self.twist)


def node_command(case: str, checkpoint: Path, torch_threads: int) -> list[str]:
    """The argv of the process of ``case``."""
    if case == "echo":
        return [sys.executable, str(Path(__file__).resolve()), "--echo-node"]
    mode = ["-p", "mode:=camera", "-p", "min_action_period:=0.0"] if case == "dds_camera" else []
    return [str(VENV_BIN / "policy_node"), "--ros-args", "-p", f"checkpoint:={checkpoint}", "-p", "max_steps:=1000000",
            "-p", f"torch_threads:={torch_threads}", *mode]


def over_dds(command: list[str], frames: list[np.ndarray], plan: Plan, warmup: int, domain_id: int,
             log: Path) -> list[float]:
    """Seconds from each frame's publication to the command of the node ``command`` starts (after
    ``warmup`` frames)."""
    with open(log, "w") as output:
        node = subprocess.Popen(command, env=ros_environment(domain_id), stdout=output, stderr=subprocess.STDOUT,
                                start_new_session=True)
    sim = FakeSim(domain_id, plan)
    try:
        alive = lambda: _check_alive(node, log)  # noqa: E731
        sim.spin_until(lambda: sim.camera.get_subscription_count() >= 1, 60, "the node's camera subscription",
                       check=alive)
        sim.plans.publish(String(data=plan.to_json()))
        sim.publish(frames[0], "reset")
        deadline = time.monotonic() + 60  # the first command may be lost (the node's writer not matched yet)
        while sim.commands == 0:
            try:
                sim.spin_until(lambda: sim.commands > 0, 1.0, "the first command", check=alive)
            except TimeoutError:
                if time.monotonic() > deadline:
                    raise
                sim.publish(frames[0], "action")
        times = []
        for index, frame in enumerate(frames[1:], start=1):
            done = sim.commands
            sent = sim.publish(frame, "action")
            sim.spin_until(lambda: sim.commands > done, 30, f"the command for frame {index}", check=alive)
            if index >= warmup:
                times.append(sim.command_time - sent)
        return times
    finally:
        sim.close()
        stop_process(node, timeout=20.0)


def _check_alive(process: subprocess.Popen, log: Path) -> None:
    """A RuntimeError with the end of its log if the node process has ended."""
    if process.poll() is not None:
        raise RuntimeError(f"the node exited with status {process.returncode}: {log.read_text()[-2000:]}")


def median_over_runs(runs: list[dict], case: str) -> float:
    """The median over ``runs`` of ``case``'s p95 (the headline's figures: steadier than one run's
    on a shared machine)."""
    return round(float(np.median([run[case]["p95_ms"] for run in runs])), 3)


def run_cases(args: argparse.Namespace, policy: Policy, frames: list[np.ndarray], folder: Path) -> list[dict]:
    """``args.runs`` runs of every case; per run: each case's summary, the process cases' excess
    over the echo, the node's budget and the load average before the run."""
    runs = []
    for run in range(args.runs):
        load = load_average()
        cases = {"in_process": summary(in_process(policy, frames, PAPER_PLAN, args.warmup))}
        for offset, case in enumerate(CASES):
            seconds = over_dds(node_command(case, args.checkpoint.resolve(), args.torch_threads), frames, PAPER_PLAN,
                               args.warmup, args.domain_id + offset, folder / f"{case}.log")
            cases[case] = summary(seconds)
        for case in CASES[1:]:
            cases[case]["over_echo_p50_ms"] = round(cases[case]["p50_ms"] - cases["echo"]["p50_ms"], 3)
            cases[case]["over_echo_p95_ms"] = round(cases[case]["p95_ms"] - cases["echo"]["p95_ms"], 3)
        budget = round(cases["in_process"]["p95_ms"] + cases["echo"]["p95_ms"] + NODE_ALLOWANCE_MS, 3)
        runs.append({"run": run + 1, "load_average_1min": load, **cases, "budget_ms": budget,
                     "within_budget": cases["dds"]["p95_ms"] <= budget})
        figures = "; ".join(f"{case} p50 {cases[case]['p50_ms']} p95 {cases[case]['p95_ms']}"
                            for case in ("in_process", *CASES))
        print(f"run {run + 1}: load {load}; {figures}; budget {budget}", file=sys.stderr)
    return runs


def main(argv: list[str] | None = None) -> int:
    """Run every case and write the JSON (or, with ``--echo-node``, be the echo node)."""
    if argv is None:
        argv = sys.argv[1:]
    if argv[:1] == ["--echo-node"]:
        return run_node(EchoNode, "bench_echo", argv[1:])
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, default=shipped_checkpoint_path())
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--torch-threads", type=int, default=1, help="in every case (the node's default is 1)")
    parser.add_argument("--runs", type=int, default=3, help="runs of the process cases (default 3)")
    parser.add_argument("--domain-id", type=int, default=220 + os.getpid() % 10)
    parser.add_argument("--output", type=Path, default=RESULT)
    args = parser.parse_args(argv)
    if not args.checkpoint.is_file():
        parser.error(f"checkpoint {str(args.checkpoint)!r} does not exist (train one or pass --checkpoint)")
    if args.frames <= args.warmup + 1:
        parser.error(f"--frames ({args.frames}) must exceed --warmup + 1 ({args.warmup + 1})")
    if args.runs < 1:
        parser.error(f"--runs must be >= 1, got {args.runs}")
    torch.set_num_threads(args.torch_threads)
    policy = Policy.from_checkpoint(args.checkpoint)
    frames = kitchen_frames(args.frames, policy.config.task.image_size, args.seed)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as folder:
        runs = run_cases(args, policy, frames, Path(folder))
    median = sorted(runs, key=lambda run: run["dds"]["p95_ms"])[len(runs) // 2]
    result = {
        "benchmark": "latency",
        "what": "camera frame published -> command received (Twist or /gripper request), ms",
        "checkpoint": str(args.checkpoint), "image_size": policy.config.task.image_size,
        "encoder": policy.config.encoder.name,
        "frames": args.frames, "warmup": args.warmup, "seed": args.seed, "torch_threads": args.torch_threads,
        "node_allowance_ms": NODE_ALLOWANCE_MS,
        "median_run": median["run"],
        **{case: median[case] for case in ("in_process", *CASES, "budget_ms", "within_budget")},
        "runs_within_budget": sum(run["within_budget"] for run in runs),
        "load_average_1min": median["load_average_1min"],
        "runs": runs,
    }
    p95 = {case: median_over_runs(runs, case) for case in ("in_process", *CASES)}
    result["median_p95_ms"] = p95
    floor = ("bare rclpy Image -> Twist echo, p95", p95["echo"])
    headline = [Figure("frame -> command over DDS, sim mode, p95", p95["dds"], "ms", *floor),
                Figure("frame -> command over DDS, camera mode, p95", p95["dds_camera"], "ms", *floor),
                Figure("frame -> command over DDS, sim mode, p95", p95["dds"], "ms",
                       "Policy.act in one process, p95", p95["in_process"]),
                Figure("frame -> command over DDS, sim mode, p95", p95["dds"], "ms",
                       "Policy.act p95 + echo p95", round(p95["in_process"] + p95["echo"], 3))]
    write_result(args.output, result, headline)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
