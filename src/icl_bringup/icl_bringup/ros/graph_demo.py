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

from icl_common.core import json_text, topics
from icl_common.core.processes import VENV_BIN, ros_environment, stop_process
from icl_common.ros.nodes import ContextNode
from icl_instruction_node.core.parser import PAPER_INSTRUCTION
from icl_instruction_node.core.plan import InstructionError, Plan
from icl_policy_node.core.checkpoint import CheckpointError, load_checkpoint
from icl_policy_node.core.commands import ACTION_NAMES
from icl_sim_node.core.layouts import KITCHEN, get_layout
from icl_sim_node.core.sim_state import FramePairing, SimState, SimStateError, TaskStatus

EXIT_FAILED, EXIT_BAD_ARGS, EXIT_TIMEOUT = 1, 2, 3
#: The package of each executable the demo starts (a colcon install keeps it in <prefix>/lib/<package>/).
EXECUTABLE_PACKAGES = {"record": "icl_bringup", "sim_node": "icl_sim_node", "instruction_node": "icl_instruction_node",
                       "policy_node": "icl_policy_node"}
#: Reliable, transient-local, deep: late joiners get the latched messages, nothing is dropped here.
OBSERVER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Topics the recorder must have subscribed before the instruction goes out.
RECORDED_TOPICS = (topics.CAMERA_TOPIC, topics.SIM_STATE_TOPIC, topics.STAGES_TOPIC, topics.POLICY_STATUS_TOPIC,
                   topics.CMD_VEL_TOPIC)


class DemoTimeout(RuntimeError):
    """Something the demo waited for did not happen in time; the message says what."""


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
        """Stop each process group (last started first): SIGINT, then SIGTERM, then SIGKILL."""
        for _, process in reversed(self.started):
            stop_process(process, timeout=timeout)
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
    task_start: SimState | None = None  # the sim's document where this plan's task began
    last_state: SimState | None = None
    stages_done: int = 0
    documents: int = 0  # sim documents received, of any task
    #: (frame, pose dict, caption, completed a stage) per sim document of this task, its frame
    #: paired by stamp (a plan document shows the frame of the view before: nothing moved)
    steps_seen: list[tuple[np.ndarray, dict[str, int], str, bool]] = field(default_factory=list)
    policy_status: dict[str, Any] | None = None

    @property
    def task(self) -> TaskStatus | None:
        """The task part of the last sim document of this plan (None before the task began)."""
        return self.last_state.task if self.last_state is not None else None

    @property
    def steps(self) -> int:
        """Primitives the sim carried out since this task began."""
        if self.task_start is None or self.last_state is None:
            return 0
        return self.last_state.episode_step - self.task_start.episode_step

    def of_task(self, state: SimState) -> bool:
        """Whether ``state`` belongs to this plan's task (by the plan's structure), since it began."""
        return (self.plan is not None and state.task is not None and state.task.plan == self.plan
                and (self.task_start is None or state.step >= self.task_start.step))

    def finished(self) -> bool:
        """The task succeeded or failed, or the policy stopped."""
        task = self.task
        stopped = self.policy_status is not None and self.policy_status.get("done") and self.task_start is not None
        return bool((task is not None and task.done) or stopped)


def _json_object(text: str) -> dict[str, Any]:
    """``text`` parsed as a JSON object; anything else gives ``{}`` (bad input never stops the demo)."""
    try:
        value = json_text.loads(text, "status")
    except ValueError:  # bad JSON, huge ints, deep nesting
        return {}
    return value if isinstance(value, dict) else {}


class DemoObserver(ContextNode):
    """An rclpy node in the demo process: publishes the instruction, records what the graph does."""

    timeout_error = DemoTimeout

    def __init__(self, domain_id: int) -> None:
        super().__init__("icl_demo", domain_id, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.record = RunRecord()
        self.first_state: SimState | None = None
        self._newest_step = 0  # of the newest sim document (a latched one may come twice)
        self._pairing: FramePairing[np.ndarray] = FramePairing()
        self._last_pair: tuple[np.ndarray, SimState] | None = None  # the newest view with its frame
        self.instruction_pub = self.node.create_publisher(String, topics.INSTRUCTION_TOPIC, OBSERVER_QOS)
        self.node.create_subscription(String, topics.STAGES_TOPIC, self._on_plan, OBSERVER_QOS)
        self.node.create_subscription(String, topics.INSTRUCTION_ERROR_TOPIC, self._on_error, OBSERVER_QOS)
        self.node.create_subscription(String, topics.SIM_STATE_TOPIC, self._on_state, OBSERVER_QOS)
        self.node.create_subscription(String, topics.POLICY_STATUS_TOPIC, self._on_status, OBSERVER_QOS)
        self.node.create_subscription(Image, topics.CAMERA_TOPIC, self._on_image, OBSERVER_QOS)
        self.on_stage: Callable[[int, str, int], None] = lambda index, text, steps: None

    def _on_plan(self, msg: String) -> None:
        try:
            self.record.plan = Plan.from_json(msg.data)
        except InstructionError as error:
            print(f"demo: ignoring a bad plan on {self.node.resolve_topic_name(topics.STAGES_TOPIC)}: {error}",
                  file=sys.stderr)

    def _on_error(self, msg: String) -> None:
        self.record.instruction_error = _json_object(msg.data).get("error", msg.data)

    def _on_status(self, msg: String) -> None:
        self.record.policy_status = _json_object(msg.data)

    def _on_state(self, msg: String) -> None:
        try:
            state = SimState.from_json(msg.data)
        except SimStateError:
            return  # bad input never stops the demo
        if state.step <= self._newest_step:
            return  # the same document delivered again
        self._newest_step = state.step
        self.first_state = self.first_state or state
        record = self.record
        record.documents += 1
        if state.event == "plan_error" and record.plan is not None:
            record.instruction_error = f"the sim rejected the plan: {state.error}"
        if record.of_task(state):
            self._progress(state)
        if state.has_frame:
            self._on_view(self._pairing.add_state(state))
        elif self._last_pair is not None and self._last_pair[1].stamp == state.stamp:
            self._on_view((self._last_pair[0], state))  # a plan document: the view before, unchanged

    def _progress(self, state: SimState) -> None:
        """Take a document of this plan's task: its start, the stages it completed."""
        record = self.record
        assert record.plan is not None and state.task is not None
        if record.task_start is None or state.event == "reset":
            record.task_start, record.stages_done, record.steps_seen = state, 0, []
        record.last_state = state
        while record.stages_done < state.task.subtask_index:
            self.on_stage(record.stages_done, record.plan.stages[record.stages_done], record.steps)
            record.stages_done += 1

    def _on_image(self, msg: Image) -> None:
        if msg.encoding == "rgb8" and len(msg.data) == msg.height * msg.width * 3:
            frame = np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.width, 3)
            self._on_view(self._pairing.add_frame((msg.header.stamp.sec, msg.header.stamp.nanosec), frame))

    def _on_view(self, pair: tuple[np.ndarray, SimState] | None) -> None:
        """A sim document with its frame: kept, with a caption, for the picture of this task."""
        if pair is None:
            return
        frame, state = pair
        if state.has_frame:
            self._last_pair = pair
        record = self.record
        if not record.of_task(state):
            return
        assert record.plan is not None and state.task is not None and record.task_start is not None
        steps = state.episode_step - record.task_start.episode_step
        done = " + ".join(f"{record.plan.subtasks[k].verb} {record.plan.subtasks[k].object}"
                          for k in state.task.completed)
        what = done or (ACTION_NAMES[state.outcome["action"]] if state.outcome else state.event)
        record.steps_seen.append((frame, state.ground_truth["pose"], f"{steps}: {what}", bool(done)))

    def subscribers(self, topic: str) -> set[str]:
        """Names of the nodes subscribed to ``topic``."""
        return {info.node_name for info in self.node.get_subscriptions_info_by_topic(topic)}



def _parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="icl demo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--instruction", default=PAPER_INSTRUCTION, help="the instruction (default: the paper's)")
    parser.add_argument("--checkpoint", type=Path,
                        help="policy checkpoint (default: the shipped icl_paper_kitchen.pt in the paper's kitchen, "
                             "the shipped icl_generalist.pt in any other layout)")
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="folder of run.mcap, the picture, logs")
    parser.add_argument("--seed", type=int, default=0, help="the sim's seed (start pose)")
    parser.add_argument("--layout", help="the sim's layout: kitchen, galley, island, tiny or gen:SEED "
                                         "(default: the checkpoint's)")
    parser.add_argument("--loop-guard", action=argparse.BooleanOptionalAction, default=None,
                        help="the policy node acts through its loop guard (default: as the checkpoint was "
                             "checked in training, its config's check_loop_guard)")
    parser.add_argument("--max-steps", type=int, default=200, help="the policy's step limit")
    parser.add_argument("--timeout", type=float, default=240.0, help="seconds for the whole run")
    parser.add_argument("--domain-id", type=int, default=120 + os.getpid() % 100,
                        help="ROS domain of the demo (default: 120..219, away from the tests' 1..100)")
    args = parser.parse_args(argv)
    if args.layout is not None:
        try:
            get_layout(args.layout)
        except ValueError as error:
            parser.error(f"--layout: {error}")
    if args.checkpoint is None:
        args.checkpoint = default_checkpoint(args.layout)
    if not args.checkpoint.is_file():
        parser.error(f"checkpoint {str(args.checkpoint)!r} does not exist")
    if args.max_steps <= 0 or args.timeout <= 0 or not 0 <= args.domain_id <= 232:
        parser.error(f"need --max-steps > 0, --timeout > 0 and --domain-id in 0..232, got "
                     f"{args.max_steps}, {args.timeout}, {args.domain_id}")
    return args


def default_checkpoint(layout: str | None) -> Path:
    """The shipped model for ``layout``: the paper's reproduction in its kitchen (or with no layout
    given), the generalist anywhere else."""
    from icl_policy_node.ros.shipped_checkpoint import (GENERALIST_CHECKPOINT, SHIPPED_CHECKPOINT,
                                                        shipped_checkpoint_path)

    return shipped_checkpoint_path(SHIPPED_CHECKPOINT if layout in (None, KITCHEN.name) else GENERALIST_CHECKPOINT)


def _pictures(record: RunRecord, out: Path, instruction: str) -> tuple[Path, Path, int | None]:
    """Save the run's picture (``record.steps_seen``) and the oracle's from the same start; returns
    both and the oracle's length."""
    from icl_sim_node.core.oracle import shortest_actions
    from icl_sim_node.core.pictures import Frame, episode_picture
    from icl_sim_node.core.world import KitchenWorld, Pose, WorldConfig

    assert record.task_start is not None and record.plan is not None and record.steps_seen
    shown = [Frame(frame, Pose(pose["x"], pose["y"], pose["heading"]), caption, key)
             for frame, pose, caption, key in record.steps_seen]
    config = WorldConfig(layout=record.task_start.ground_truth["layout"], image_size=shown[0].image.shape[0])
    with KitchenWorld(config) as world:
        run_picture = episode_picture(world, shown, f"policy, {record.steps} steps: {instruction}", out / "run.png")
        world.set_state(world.state_from_key(record.task_start.state_key))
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
    layout = args.layout or trained.task.layout
    loop_guard = trained.checks.loop_guard if args.loop_guard is None else args.loop_guard
    print(f"ROS domain {args.domain_id}; node logs in {out / 'logs'}")
    print(f"checkpoint {args.checkpoint}; layout {layout}; loop guard {'on' if loop_guard else 'off'}")
    with NodeProcesses(args.domain_id, out / "logs") as processes:
        processes.start("record", ["-o", str(recording)])
        processes.start("sim_node", ["--ros-args", "-p", f"seed:={args.seed}", "-p", f"layout:={layout}",
                                     "-p", f"image_size:={trained.task.image_size}"])
        processes.start("instruction_node")
        processes.start("policy_node", ["--ros-args", "-p", f"checkpoint:={args.checkpoint}",
                                        "-p", f"max_steps:={args.max_steps}",
                                        "-p", f"loop_guard:={str(loop_guard).lower()}"])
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
    observer.spin_until(lambda: "icl_instruction" in observer.subscribers(topics.INSTRUCTION_TOPIC), left(),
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
    success = record.task is not None and record.task.success
    run_picture, oracle_picture, oracle_steps = _pictures(record, args.out, args.instruction)
    reason = (record.task and record.task.reason) or (record.policy_status or {}).get("reason") or "stopped"
    print(f"result: {'success' if success else f'no success ({reason})'}; "
          f"{record.steps} steps, oracle shortest path {oracle_steps if oracle_steps is not None else 'n/a'}")
    print(f"recording: {recording}")
    print(f"pictures: {run_picture} (the run), {oracle_picture} (the oracle from the same start)")
    return 0 if success else EXIT_FAILED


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
