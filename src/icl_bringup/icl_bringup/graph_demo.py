"""``icl demo``: the whole graph on the paper's example instruction, each node its own process.

Starts the recorder, the sim, the instruction and the policy node (venv console scripts, one
ROS domain of its own, discovery limited to localhost), waits for discovery, publishes the
instruction, prints each stage as the sim's task verifier completes it, then the steps taken
against the oracle's shortest path, where the MCAP recording and the picture of the run are.
Exit codes: 0 success, 1 the task failed or the policy stopped without success, 2 bad
arguments, 3 timeout (a node did not come up or the run took too long). Every process it
started is stopped on any exit (SIGINT/SIGTERM included).
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from std_msgs.msg import String

from icl_instruction_node.plan import InstructionError, Plan
from icl_instruction_node.ros_common import ContextNode
from icl_policy_node.checkpoint import CheckpointError, load_checkpoint
from icl_policy_node.ros_conversions import ACTION_NAMES

EXIT_FAILED, EXIT_BAD_ARGS, EXIT_TIMEOUT = 1, 2, 3
PAPER_INSTRUCTION = "find the bread, take it, go to the fridge, and place the bread inside"
VENV_BIN = Path(sys.executable).parent
#: The package of each executable the demo starts (a colcon install keeps it in <prefix>/lib/<package>/).
EXECUTABLE_PACKAGES = {"record": "icl_bringup", "sim_node": "icl_sim_node", "instruction_node": "icl_instruction_node",
                       "policy_node": "icl_policy_node"}
#: Reliable, transient-local, deep: late joiners get the latched messages, nothing is dropped here.
OBSERVER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Topics the recorder must have subscribed before the instruction goes out.
RECORDED_TOPICS = ("/camera/image_raw", "/sim/state", "/instruction/stages", "/policy/status", "/cmd_vel")


class DemoTimeout(RuntimeError):
    """Something the demo waited for did not happen in time; the message says what."""


def ros_environment(domain_id: int) -> dict[str, str]:
    """The environment of every node process: its own domain, localhost discovery, Fast DDS."""
    return {**os.environ, "ROS_DOMAIN_ID": str(domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "RMW_IMPLEMENTATION": os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp"), "PYTHONUNBUFFERED": "1"}


def executable_path(script: str) -> Path:
    """Where the node executable ``script`` is: the console script beside this Python (the venv),
    else ``<prefix>/lib/<package>/<script>`` of a colcon or ROS install on ``AMENT_PREFIX_PATH``
    (what ``ros2 run`` finds). Raises ``RuntimeError`` naming the places looked at."""
    package = EXECUTABLE_PACKAGES[script]
    prefixes = [Path(prefix) for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if prefix]
    candidates = [VENV_BIN / script] + [prefix / "lib" / package / script for prefix in prefixes]
    for candidate in candidates:
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    raise RuntimeError(f"executable {script!r} of package {package!r} not found; looked in: "
                       f"{', '.join(str(candidate.parent) for candidate in candidates)}")


class NodeProcesses:
    """Node processes started in their own process groups, logs in ``log_dir``; stops them all on exit."""

    def __init__(self, domain_id: int, log_dir: Path) -> None:
        self.environment = ros_environment(domain_id)
        self.log_dir = log_dir
        self.started: list[tuple[str, subprocess.Popen]] = []

    def start(self, script: str, args: Sequence[str] = ()) -> subprocess.Popen:
        """Start the node executable ``script``; its output goes to ``<log_dir>/<script>.log``."""
        executable = executable_path(script)
        log = open(self.log_dir / f"{script}.log", "w")
        process = subprocess.Popen([str(executable), *args], env=self.environment, stdout=log,
                                   stderr=subprocess.STDOUT, start_new_session=True)
        log.close()  # the child holds its own copy
        self.started.append((script, process))
        return process

    def check_alive(self) -> None:
        """Raise if a started process has exited."""
        for script, process in self.started:
            if process.poll() is not None:
                raise RuntimeError(f"{script} exited with status {process.returncode}; see {self.log_dir / script}.log")

    def stop_all(self, timeout: float = 10.0) -> None:
        """SIGINT each process group (last started first), then SIGTERM, then SIGKILL."""
        for _, process in reversed(self.started):
            for signum, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
                if process.poll() is not None:
                    break
                try:
                    os.killpg(process.pid, signum)
                    process.wait(wait)
                except ProcessLookupError:
                    break
                except subprocess.TimeoutExpired:
                    continue
        self.started.clear()

    def __enter__(self) -> "NodeProcesses":
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop_all()


@dataclass
class RunRecord:
    """What the observer saw: the plan, the sim's documents of this task, frames and path."""

    plan: Plan | None = None
    instruction_error: str | None = None
    task_start: dict[str, Any] | None = None  # the sim's document where this plan's task began
    last_state: dict[str, Any] | None = None
    stages_done: int = 0
    documents: int = 0  # sim documents received, of any task
    views: int = 0  # of them, those that come with a frame ("action", "reset")
    #: (index of the document's frame among all frames received, pose dict, caption, completed a
    #: stage) per sim document of this task
    steps_seen: list[tuple[int, dict[str, int], str, bool]] = field(default_factory=list)
    policy_status: dict[str, Any] | None = None

    @property
    def task(self) -> dict[str, Any] | None:
        """The task part of the last sim document of this plan (None before the task began)."""
        if self.task_start is None or self.last_state is None:
            return None
        return self.last_state.get("task")

    @property
    def steps(self) -> int:
        """Primitives the sim carried out since this task began."""
        if self.task_start is None or self.last_state is None:
            return 0
        return self.last_state["episode_step"] - self.task_start["episode_step"]

    def finished(self) -> bool:
        """The task succeeded or failed, or the policy stopped."""
        task = self.task
        stopped = self.policy_status is not None and self.policy_status.get("done") and self.task_start is not None
        return bool((task and task.get("done")) or stopped)


def _json_object(text: str) -> dict[str, Any]:
    """``text`` parsed as a JSON object; anything else gives ``{}`` (bad input never stops the demo)."""
    try:
        value = json.loads(text)
    except ValueError:
        return {}
    return value if isinstance(value, dict) else {}


class DemoObserver(ContextNode):
    """An rclpy node in the demo process: publishes the instruction, records what the graph does."""

    timeout_error = DemoTimeout

    def __init__(self, domain_id: int) -> None:
        super().__init__("icl_demo", domain_id, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.record = RunRecord()
        self.first_state: dict[str, Any] | None = None
        #: every camera frame received, in order; the sim publishes one just before each document
        self.frames: list[np.ndarray] = []
        self._frame_stamp: tuple[int, int] | None = None
        self._document_step: int | None = None
        self.instruction_pub = self.node.create_publisher(String, "/instruction", OBSERVER_QOS)
        self.node.create_subscription(String, "/instruction/stages", self._on_plan, OBSERVER_QOS)
        self.node.create_subscription(String, "/instruction/error", self._on_error, OBSERVER_QOS)
        self.node.create_subscription(String, "/sim/state", self._on_state, OBSERVER_QOS)
        self.node.create_subscription(String, "/policy/status", self._on_status, OBSERVER_QOS)
        self.node.create_subscription(Image, "/camera/image_raw", self._on_image, OBSERVER_QOS)
        self.on_stage: Callable[[int, str, int], None] = lambda index, text, steps: None

    def _on_plan(self, msg: String) -> None:
        try:
            self.record.plan = Plan.from_json(msg.data)
        except InstructionError as error:
            print(f"demo: ignoring a bad plan on /instruction/stages: {error}", file=sys.stderr)

    def _on_error(self, msg: String) -> None:
        self.record.instruction_error = _json_object(msg.data).get("error", msg.data)

    def _on_status(self, msg: String) -> None:
        self.record.policy_status = _json_object(msg.data)

    def _on_state(self, msg: String) -> None:
        state = _json_object(msg.data)
        if not {"step", "event", "episode_step", "ground_truth", "state_key"} <= set(state):
            return
        if state["step"] == self._document_step:
            return  # the same document delivered again
        self._document_step = state["step"]
        self.first_state = self.first_state or state
        record = self.record
        record.documents += 1
        record.views += state["event"] in ("action", "reset")  # the sim sends their frame just before
        if state["event"] == "plan_error" and record.plan is not None:
            record.instruction_error = f"the sim rejected the plan: {state.get('error')}"
        task = state.get("task")
        if record.plan is None or not task or task.get("plan") != record.plan.text:
            return
        if record.task_start is None or state["event"] == "reset":
            record.task_start, record.stages_done, record.steps_seen = state, 0, []
        record.last_state = state
        completed = []
        while record.stages_done < task["subtask_index"]:
            completed.append(record.stages_done)
            self.on_stage(record.stages_done, record.plan.stages[record.stages_done], record.steps)
            record.stages_done += 1
        outcome = state.get("outcome")
        done = " + ".join(f"{record.plan.subtasks[k].verb} {record.plan.subtasks[k].object}" for k in completed)
        caption = f"{record.steps}: {done or (ACTION_NAMES[outcome['action']] if outcome else state['event'])}"
        record.steps_seen.append((record.views - 1, state["ground_truth"]["pose"], caption, bool(completed)))

    def _on_image(self, msg: Image) -> None:
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if stamp == self._frame_stamp:
            return  # the same frame delivered again
        self._frame_stamp = stamp
        if msg.encoding == "rgb8" and len(msg.data) == msg.height * msg.width * 3:
            self.frames.append(np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.width, 3))

    def subscribers(self, topic: str) -> set[str]:
        """Names of the nodes subscribed to ``topic``."""
        return {info.node_name for info in self.node.get_subscriptions_info_by_topic(topic)}



def _parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    from icl_policy_node.policy_loader import shipped_checkpoint_path

    parser = argparse.ArgumentParser(prog="icl demo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--instruction", default=PAPER_INSTRUCTION, help="the instruction (default: the paper's)")
    parser.add_argument("--checkpoint", type=Path, default=shipped_checkpoint_path(), help="policy checkpoint")
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="folder of run.mcap, the picture, logs")
    parser.add_argument("--seed", type=int, default=0, help="the sim's seed (start pose)")
    parser.add_argument("--max-steps", type=int, default=200, help="the policy's step limit")
    parser.add_argument("--timeout", type=float, default=240.0, help="seconds for the whole run")
    parser.add_argument("--domain-id", type=int, default=120 + os.getpid() % 100,
                        help="ROS domain of the demo (default: 120..219, away from the tests' 1..100)")
    args = parser.parse_args(argv)
    if not args.checkpoint.is_file():
        parser.error(f"checkpoint {str(args.checkpoint)!r} does not exist")
    if args.max_steps <= 0 or args.timeout <= 0 or not 0 <= args.domain_id <= 232:
        parser.error(f"need --max-steps > 0, --timeout > 0 and --domain-id in 0..232, got "
                     f"{args.max_steps}, {args.timeout}, {args.domain_id}")
    return args


def _pictures(record: RunRecord, frames: list[np.ndarray], out: Path,
              instruction: str) -> tuple[Path, Path, int | None]:
    """Save the run's picture and the oracle's from the same start; returns both and the oracle's length.

    ``frames`` are all camera frames received: the k-th belongs to the k-th sim document with a
    frame (the sim publishes the frame, then the document; the observer was matched before the run).
    """
    from icl_sim_node.oracle import shortest_actions
    from icl_sim_node.pictures import Frame, episode_picture
    from icl_sim_node.world import KitchenWorld, Pose, WorldConfig

    assert record.task_start is not None and record.plan is not None and frames
    shown = [Frame(frames[index], Pose(pose["x"], pose["y"], pose["heading"]), caption, key)
             for index, pose, caption, key in record.steps_seen if index < len(frames)]
    config = WorldConfig(layout=record.task_start["ground_truth"]["layout"], image_size=frames[0].shape[0])
    with KitchenWorld(config) as world:
        run_picture = episode_picture(world, shown, f"policy, {record.steps} steps: {instruction}", out / "run.png")
        world.set_state(world.state_from_key(record.task_start["state_key"]))
        actions = shortest_actions(world, record.plan)
        oracle_frames = [Frame(world.render(), world.state.pose, "start")]
        for step, action in enumerate(actions or [], start=1):
            world.step(action)
            oracle_frames.append(Frame(world.render(), world.state.pose, f"{step}"))
        oracle_picture = episode_picture(world, oracle_frames, f"oracle, {len(actions or [])} steps: {instruction}",
                                         out / "oracle.png")
    return run_picture, oracle_picture, None if actions is None else len(actions)


def run_demo(args: argparse.Namespace) -> int:
    """Start the graph, run the instruction, report; returns the exit code."""
    out = args.out
    (out / "logs").mkdir(parents=True, exist_ok=True)
    recording = out / "run.mcap"
    recording.unlink(missing_ok=True)
    trained = load_checkpoint(args.checkpoint).config  # the sim must render what the policy was trained on
    print(f"ROS domain {args.domain_id}; node logs in {out / 'logs'}")
    with NodeProcesses(args.domain_id, out / "logs") as processes:
        processes.start("record", ["-o", str(recording)])
        processes.start("sim_node", ["--ros-args", "-p", f"seed:={args.seed}", "-p", f"layout:={trained.layout}",
                                     "-p", f"image_size:={trained.image_size}"])
        processes.start("instruction_node")
        processes.start("policy_node", ["--ros-args", "-p", f"checkpoint:={args.checkpoint}",
                                        "-p", f"max_steps:={args.max_steps}"])
        observer = DemoObserver(args.domain_id)
        try:
            return _drive(observer, processes, args, recording)
        finally:
            observer.close()


def _drive(observer: DemoObserver, processes: NodeProcesses, args: argparse.Namespace, recording: Path) -> int:
    deadline = time.monotonic() + args.timeout
    left = lambda: max(1.0, deadline - time.monotonic())  # noqa: E731 - a clock, read at each wait
    check = processes.check_alive
    observer.spin_until(lambda: observer.first_state is not None, left(), "the sim's first state", check)
    observer.spin_until(lambda: (observer.record.policy_status or {}).get("checkpoint_loads", 0) > 0, left(),
                        "the policy node to load its checkpoint", check)
    observer.spin_until(lambda: "icl_instruction" in observer.subscribers("/instruction"), left(),
                        "the instruction node", check)
    observer.spin_until(lambda: all("icl_recorder" in observer.subscribers(t) for t in RECORDED_TOPICS), left(),
                        "the recorder to subscribe", check)
    print(f"graph up; instruction: {args.instruction!r}")
    observer.on_stage = lambda index, text, steps: print(f"  stage {index + 1} done after {steps:3d} steps: {text}")
    observer.instruction_pub.publish(String(data=args.instruction))
    record = observer.record
    observer.spin_until(lambda: record.plan is not None or record.instruction_error is not None, left(),
                        "the plan", check)
    if record.plan is None:
        print(f"instruction rejected: {record.instruction_error}", file=sys.stderr)
        return EXIT_FAILED
    print(f"plan: {len(record.plan.subtasks)} stage(s): " + " | ".join(record.plan.stages))
    observer.spin_until(lambda: record.finished() or record.instruction_error is not None, left(),
                        "the task to finish", check)
    if record.instruction_error is not None:
        print(record.instruction_error, file=sys.stderr)
        return EXIT_FAILED
    _settle(observer)
    task = record.task or {}
    run_picture, oracle_picture, oracle_steps = _pictures(record, observer.frames, args.out, args.instruction)
    reason = task.get("reason") or (record.policy_status or {}).get("reason") or "stopped"
    print(f"result: {'success' if task.get('success') else f'no success ({reason})'}; "
          f"{record.steps} steps, oracle shortest path {oracle_steps if oracle_steps is not None else 'n/a'}")
    print(f"recording: {recording}")
    print(f"pictures: {run_picture} (the run), {oracle_picture} (the oracle from the same start)")
    return 0 if task.get("success") else EXIT_FAILED


def _settle(observer: DemoObserver, quiet: float = 1.0, limit: float = 5.0) -> None:
    """After the end, take the sim's last documents: spin until none came for ``quiet`` seconds."""
    end = time.monotonic() + limit
    while time.monotonic() < end:
        before = observer.record.documents
        quiet_end = time.monotonic() + quiet
        while time.monotonic() < quiet_end and observer.record.documents == before:
            observer.executor.spin_once(timeout_sec=0.05)
        if observer.record.documents == before:
            return


def main(argv: Sequence[str] | None = None) -> int:
    """``icl demo [--instruction TEXT] [--out DIR] ...``; see the module docstring for exit codes."""
    try:
        args = _parse_args(argv)
    except SystemExit as exit_:
        return int(exit_.code or 0) and EXIT_BAD_ARGS

    def stop(signum: int, frame: object) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        return run_demo(args)
    except DemoTimeout as error:
        print(f"demo: {error}", file=sys.stderr)
        return EXIT_TIMEOUT
    except CheckpointError as error:
        print(f"demo: {error}", file=sys.stderr)
        return EXIT_BAD_ARGS
    except RuntimeError as error:
        print(f"demo: {error}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print("demo: interrupted; all nodes stopped", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
