"""Every callback of every node is total: hostile input of any type, size and nesting never ends a
node or leaves it in a wrong state.

Each node is built in this process on an rclpy context of its own (a domain of its own, discovery
on localhost, nothing else on it), its publishers write into lists instead of DDS, and hypothesis
calls its callbacks directly with message objects: arbitrary JSON (NaN, +-inf, huge numbers, deep
nesting), plan- and state-shaped documents with hostile fields, and text of any size. After every
input the node must still answer and its state must be consistent.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from geometry_msgs.msg import Twist
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from icl_common.core import topics
from icl_instruction_node.core.catalogue import ALL_OBJECTS
from icl_instruction_node.core.parser import MAX_LENGTH, PAPER_INSTRUCTION, PAPER_PLAN
from icl_instruction_node.core.plan import MAX_SUBTASKS, SUBTASK_TYPES, Plan
from icl_sim_node.core.sim_session import SERVICE_ACTIONS, takes_bool
from icl_sim_node.core.sim_state import SimState, TaskStatus
from icl_sim_node.core.twist_motion import MAX_ANGULAR_SPEED, MAX_LINEAR_SPEED
from ros_harness import capture_publishers, node_in_process, resolved

#: Inputs that broke nodes before (OverflowError, RecursionError, a 1 MB plan, int()'s digit limit).
HOSTILE_TEXTS = (
    '{"step": Infinity, "event": "action", "episode": 1}',
    '{"step": 1, "event": "action", "episode": 1, "task": {"plan": {}, "completed": [Infinity]}}',
    '{"step": 1, "event": "action", "episode": 1, "episode_step": 0, "reward": 1' + "0" * 400 + "}",
    "[" * 100_000,
    "{" * 5_000 + "}" * 5_000,
    "1" * 5_000,
    '{"text": "x", "subtasks": [' + ",".join(['{"verb": "find", "object": "bread"}'] * 50_000) + "]}",
    json.dumps({"text": "find the bread " * 70_000, "subtasks": [{"verb": "find", "object": "bread"}]}),
    json.dumps({"text": "x", "subtasks": [{"verb": "find", "object": "bread"}], "reward": {"step_penalty": 10**400}}),
    '{"text": "x", "subtasks": [{"verb": "find", "object": "bread"}], "reward": {"stage_rewards": [1e308, 1e308]}}',
    "\x00\u202e\uffff\U0001f35e" * 1_000,
    "",
)
NUMBERS = st.one_of(st.integers(), st.integers(min_value=-(10**400), max_value=10**400), st.floats(),
                    st.sampled_from([float("nan"), float("inf"), float("-inf"), 1e308, -1e308, 2**63, 2**64]))
JSON_VALUES = st.recursive(st.none() | st.booleans() | NUMBERS | st.text(max_size=40),
                           lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=10), inner,
                                                                                       max_size=5),
                           max_leaves=25)
SUBTASKS = st.fixed_dictionaries(
    {"verb": st.sampled_from(sorted(SUBTASK_TYPES)) | JSON_VALUES,
     "object": st.sampled_from(ALL_OBJECTS) | JSON_VALUES},
    optional={"receptacle": st.sampled_from(ALL_OBJECTS) | JSON_VALUES,
              "relation": st.sampled_from(["in", "on"]) | JSON_VALUES})
REWARDS = st.fixed_dictionaries({}, optional={"step_penalty": NUMBERS, "stage_rewards": st.lists(NUMBERS, max_size=5),
                                              "scaling": st.sampled_from(["norm", "div10"]) | JSON_VALUES})
PLANS = st.fixed_dictionaries({"text": st.text(max_size=60) | JSON_VALUES,
                               "subtasks": st.lists(SUBTASKS, min_size=1, max_size=20) | JSON_VALUES},
                              optional={"stages": JSON_VALUES, "reward": REWARDS | JSON_VALUES})
TASKS = st.fixed_dictionaries({"plan": PLANS | JSON_VALUES},
                              optional={"stage": NUMBERS, "subtask_index": NUMBERS,
                                        "completed": st.lists(NUMBERS) | JSON_VALUES,
                                        "success": JSON_VALUES, "failed": JSON_VALUES, "reason": JSON_VALUES})
STATES = st.fixed_dictionaries(
    {"step": NUMBERS | JSON_VALUES, "event": st.sampled_from(["reset", "action", "plan", "plan_error"]) | JSON_VALUES,
     "episode": NUMBERS | JSON_VALUES},
    optional={"episode_step": NUMBERS, "stamp": st.lists(NUMBERS, max_size=3) | JSON_VALUES, "reward": NUMBERS,
              "ground_truth": JSON_VALUES, "state_key": JSON_VALUES, "outcome": JSON_VALUES,
              "task": TASKS | JSON_VALUES, "error": JSON_VALUES})


def json_texts(documents: st.SearchStrategy) -> st.SearchStrategy[str]:
    """JSON text of ``documents`` or of any value (NaN and infinities as Python writes them), or
    a hostile text, or any text at all."""
    return st.one_of(st.builds(json.dumps, documents), st.builds(json.dumps, JSON_VALUES),
                     st.sampled_from(HOSTILE_TEXTS), st.text())


#: Longest refusal a node may publish: it names the reason and quotes only a little of the input.
MAX_ERROR_LENGTH = 1_000
#: Several thousand inputs per node in all, a few seconds each; no deadline (the machine is shared).
SETTINGS = settings(max_examples=1500, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                              HealthCheck.data_too_large])


# --- sim node -------------------------------------------------------------------------------
def twists() -> st.SearchStrategy[Twist]:
    """Twists with any float in any component."""
    def build(components: list[float]) -> Twist:
        twist = Twist()
        twist.linear.x, twist.linear.y, twist.linear.z, twist.angular.x, twist.angular.y, twist.angular.z = components
        return twist
    return st.builds(build, st.lists(st.floats() | st.sampled_from([1e308, -1e308, 0.3, -2.0]), min_size=6, max_size=6))


#: The sim's live parameters, which anyone on the domain may set.
SIM_LIVE = ("seed", "task_stage", "start_set", "reward.step_penalty", "reward.stage_rewards", "reward.scaling",
            "reward.shaping", "max_linear_speed", "max_angular_speed")
PARAMETER_VALUES = st.one_of(NUMBERS, st.text(max_size=20), st.lists(st.floats(), max_size=5),
                             st.lists(st.integers(), max_size=5), st.booleans(),
                             st.sampled_from([0.5, 2.0, 6.0, 1e300, 3, 15, 16, 2**63 - 1, -1, "train", "div10"]))
SIM_INPUTS = st.one_of(
    st.tuples(st.just("plan"), json_texts(PLANS)),
    st.tuples(st.just("cmd_vel"), twists()),
    st.tuples(st.sampled_from(list(SERVICE_ACTIONS)), st.booleans()),
    st.tuples(st.just("reset"), st.none()),
    st.tuples(st.just("parameter"), st.tuples(st.sampled_from(SIM_LIVE), PARAMETER_VALUES)),
)


@pytest.mark.parametrize("motion_mode", ["discrete", "continuous"])
def test_sim_node_callbacks_are_total(ros_domain: int, motion_mode: str) -> None:
    from icl_sim_node.ros.sim_node import SimNode

    with node_in_process(ros_domain, SimNode, "-p", "image_size:=32", "-p", f"motion_mode:={motion_mode}") as node:
        published = capture_publishers(node)
        states, frames = published[resolved(topics.SIM_STATE_TOPIC)], published[resolved(topics.CAMERA_TOPIC)]
        node._on_reset(Trigger.Request(), Trigger.Response())
        last = [SimState.from_json(states[-1].data)]  # the newest document

        def feed(kind: str, value: Any) -> None:
            if kind == "plan":
                node._on_plan(String(data=value))
            elif kind == "cmd_vel":
                node._on_cmd_vel(value)
                if motion_mode == "continuous":
                    node._on_control_tick()
            elif kind in SERVICE_ACTIONS:
                service = SetBool if takes_bool(kind) else Trigger
                request = service.Request(**({"data": value} if service is SetBool else {}))
                response = node._on_interaction(kind, request, service.Response())
                assert isinstance(response.success, bool) and response.message
            elif kind == "parameter":
                name, raw = value
                try:
                    parameter = Parameter(name, value=raw)
                except (TypeError, ValueError, OverflowError):  # a value no SetParameters call can carry
                    return
                result = node.set_parameters_atomically([parameter])
                assert isinstance(result.successful, bool) and (result.successful or result.reason)
                config = node.config  # whatever was set, the config in force is within the bounds
                assert 0 < config.max_linear_speed <= MAX_LINEAR_SPEED and 0 < config.max_angular_speed <= MAX_ANGULAR_SPEED
                assert -1 <= config.task_stage < MAX_SUBTASKS and 0 <= config.seed < 2**32
            else:
                assert node._on_reset(Trigger.Request(), Trigger.Response()).success

        @SETTINGS
        @given(inputs=st.lists(SIM_INPUTS, min_size=1, max_size=4))
        def run(inputs: list[tuple[str, Any]]) -> None:
            for kind, value in inputs:
                n_states, n_frames = len(states), len(frames)
                feed(kind, value)
                new = [SimState.from_json(message.data) for message in states[n_states:]]  # each one parses
                previous, last[0] = last[0], (new[-1] if new else last[0])  # before any assertion can fail
                assert len(new) == (kind != "parameter") or kind == "cmd_vel", f"one document per {kind}"
                assert len(new) <= 1 or motion_mode == "continuous", "at most one primitive per Twist"
                assert [d.step for d in new] == list(range(previous.step + 1, previous.step + 1 + len(new)))
                assert all(before.episode <= after.episode for before, after in zip([previous, *new], new))
                stamps = [(f.header.stamp.sec, f.header.stamp.nanosec) for f in frames[n_frames:]]
                assert stamps == [d.stamp for d in new if d.has_frame], "one frame per frame document"
                if kind == "plan":
                    assert new[0].event in ("plan", "plan_error", "reset")
                    if new[0].event == "plan_error":
                        assert new[0].task is None
                        # a plan is kept for a later reset only when the task_stage in force is beyond it
                        assert node.session.request is None or node.session.stage_problem(node.session.stage)
                        assert 0 < len(new[0].error) < MAX_ERROR_LENGTH, "a refusal quotes little of the input"
                assert node.session.step == last[0].step

        run()


# --- instruction node -----------------------------------------------------------------------
CLAUSES = st.builds("{} the {}".format, st.sampled_from(["find", "take", "go to", "place", "pick", "bring it to"]),
                    st.sampled_from([*ALL_OBJECTS, "it", "unicorn"]))
INSTRUCTIONS = st.one_of(st.text(), st.builds(", ".join, st.lists(CLAUSES, min_size=1, max_size=30)),
                         st.sampled_from([*HOSTILE_TEXTS, PAPER_INSTRUCTION, "x" * (MAX_LENGTH + 1),
                                          "find the bread, " * 70_000]))


def test_instruction_node_answers_every_instruction_it_takes(ros_domain: int) -> None:
    from icl_instruction_node.ros.instruction_node import InstructionNode

    with node_in_process(ros_domain, InstructionNode) as node:
        published = capture_publishers(node)
        plans, errors = published[resolved(topics.STAGES_TOPIC)], published[resolved(topics.INSTRUCTION_ERROR_TOPIC)]

        @SETTINGS
        @given(text=INSTRUCTIONS)
        def run(text: str) -> None:
            n_plans, n_errors = len(plans), len(errors)
            node._on_instruction(String(data=text))
            assert len(plans) + len(errors) == n_plans + n_errors + 1 == node.answered, "one answer per instruction"
            if len(plans) > n_plans:
                plan = Plan.from_json(plans[-1].data)  # every plan published reads back
                assert plan.text == text.strip() and len(text) <= MAX_LENGTH
            else:
                error = json.loads(errors[-1].data)
                assert error["text"] == text[:MAX_LENGTH] and 0 < len(error["error"]) < MAX_ERROR_LENGTH

        run()


def test_instruction_node_reports_the_instructions_dds_lost(ros_domain: int) -> None:
    from icl_instruction_node.ros.instruction_node import InstructionNode

    with node_in_process(ros_domain, InstructionNode) as node:
        errors = capture_publishers(node)[resolved(topics.INSTRUCTION_ERROR_TOPIC)]
        node._on_lost(SimpleNamespace(total_count=37, total_count_change=37))
        node._on_lost(SimpleNamespace(total_count=40, total_count_change=3))
        reports = [json.loads(message.data) for message in errors]
        assert node.dropped == 40 and [report["dropped"] for report in reports] == [37, 40]
        assert reports[-1]["text"] is None and "3 instructions were lost" in reports[-1]["error"]


# --- recorder -------------------------------------------------------------------------------
TYPE_NAMES = st.one_of(st.text(max_size=60), st.builds("{}/msg/{}".format, st.text(max_size=20), st.text(max_size=20)),
                       st.sampled_from(["this/msg/X", "antigravity/msg/Fly", "os/msg/Path", "../../etc/msg/Passwd",
                                        "icl_common/msg/X", "ament_index/msg/X", "std_msgs/msg/Nope", "std_msgs/msg/String",
                                        "sensor_msgs/Image", "std_msgs/msg/__class__"]))


def test_recorder_callbacks_are_total_and_import_only_message_packages(ros_domain: int, tmp_path: Path,
                                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib
    import sys

    from icl_bringup.ros import mcap_io
    from icl_bringup.ros.recorder import RecorderNode

    imported: list[str] = []  # what mcap_io imports
    monkeypatch.setattr(mcap_io, "importlib", SimpleNamespace(
        import_module=lambda name: imported.append(name) or importlib.import_module(name)))
    writer = mcap_io.RecordingWriter(tmp_path / "run.mcap")
    writer.add_topic("/chatter", "std_msgs/msg/String")
    written = [0]
    with node_in_process(ros_domain, lambda context: RecorderNode(writer, ["/chatter"], False, 60.0, 60.0, context)) as node:

        @settings(max_examples=300, deadline=None)
        @given(type_name=TYPE_NAMES)
        def subscribe(type_name: str) -> None:
            node._subscribe(f"/topic_{len(node._recorded)}", type_name, [])

        @SETTINGS
        @given(cdr=st.binary(max_size=2_000) | st.just(bytes(4_000_000)),
               source_timestamp=st.none() | st.integers(min_value=-(2**70), max_value=2**70))
        def record(cdr: bytes, source_timestamp: int | None) -> None:
            node._on_message("/chatter", cdr, {"source_timestamp": source_timestamp})
            written[0] += 1

        subscribe()
        record()
    writer.close()
    assert "this" not in sys.modules and "antigravity" not in sys.modules
    packages = {name.removesuffix(".msg") for name in imported if name.endswith(".msg")}
    assert packages and all(mcap_io.message_package_share(package) is not None for package in packages), packages
    assert sum(1 for _ in mcap_io.iter_records(tmp_path / "run.mcap")) == written[0]


# --- policy node ----------------------------------------------------------------------------
def frame(encoding: str, height: int, width: int, step: int, data: bytes, stamp: int) -> Image:
    """A camera frame with these fields, stamped ``(stamp, 0)``."""
    message = Image(encoding=encoding, height=height, width=width, step=step, data=data)
    message.header.stamp.sec = stamp
    return message


def paper_state(step: int, event: str, episode: int, stamp: int) -> str:
    """A well-formed ``/sim/state`` document whose task is the paper's plan (so the policy acts)."""
    return SimState(step=step, event=event, episode=episode, stamp=(stamp, 0),
                    task=TaskStatus(PAPER_PLAN, -1, 0)).to_json()


STAMPS = st.integers(min_value=0, max_value=3)
GOOD_FRAME = st.builds(frame, st.just("rgb8"), st.just(128), st.just(128), st.just(384), st.just(bytes(128 * 384)), STAMPS)
FRAMES = st.one_of(
    GOOD_FRAME,
    st.builds(frame, st.sampled_from(["rgb8", "bgr8", "mono8", "", "\u202e" * 100]),
              st.integers(min_value=0, max_value=2**32 - 1) | st.sampled_from([0, 1, 128]),
              st.integers(min_value=0, max_value=2**32 - 1) | st.sampled_from([0, 1, 128]),
              st.integers(min_value=0, max_value=2**32 - 1) | st.sampled_from([0, 384, 385]),
              st.binary(max_size=1_000) | st.sampled_from([bytes(128 * 384), bytes(3 * 1024 * 1024 + 1)]), STAMPS),
)
POLICY_INPUTS = st.one_of(
    st.tuples(st.just("state"), json_texts(STATES)),
    st.tuples(st.just("state"), st.builds(paper_state, st.integers(min_value=1, max_value=30),
                                          st.sampled_from(["reset", "action", "plan"]), st.integers(0, 2), STAMPS)),
    st.tuples(st.just("plan"), json_texts(PLANS) | st.just(PAPER_PLAN.to_json())),
    st.tuples(st.just("image"), FRAMES),
    st.tuples(st.just("timer"), st.none()),
)


@pytest.mark.parametrize("mode", ["sim", "camera"])
def test_policy_node_callbacks_are_total(ros_domain: int, mode: str) -> None:
    from icl_policy_node.ros.policy_node import PolicyNode

    with node_in_process(ros_domain, PolicyNode, "-p", "max_steps:=25", "-p", "answer_timeout:=0.001",
                         "-p", f"mode:={mode}", "-p", "min_action_period:=0.001") as node:
        published = capture_publishers(node)
        assert node.watcher.policy is not None, "the shipped checkpoint loads"

        @SETTINGS
        @given(inputs=st.lists(POLICY_INPUTS, min_size=1, max_size=6))
        def run(inputs: list[tuple[str, Any]]) -> None:
            for kind, value in inputs:
                skipped = node.skipped_frames
                if kind == "state":
                    node._on_state(String(data=value))
                elif kind == "plan":
                    node._on_plan(String(data=value))
                elif kind == "image":
                    node._on_image(value)
                else:
                    node._on_timer()
                tracker = node.tracker
                assert tracker.in_flight >= 0 and 0 <= tracker.step <= tracker.max_steps
                assert tracker.done == bool(tracker.reason) and tracker.reason in ("", "success", "failed", "max_steps")
                assert node.skipped_frames - skipped in ((0, 1) if kind == "image" else (0,)), "a bad frame counts once"
                assert node.watcher.policy is not None
            for status in published[resolved(topics.POLICY_STATUS_TOPIC)]:
                assert set(json.loads(status.data)) >= {"stage", "action", "step", "episode", "done", "reason"}
            for twist in published[resolved(topics.CMD_VEL_TOPIC)]:
                assert all(math.isfinite(v) for v in (twist.linear.x, twist.angular.z))

        run()
        assert published[resolved(topics.CMD_VEL_TOPIC)], "the well-formed inputs made the policy act"
