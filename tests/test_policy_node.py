"""Policy node: its rclpy-free logic (frames, commands, episodes) and the node against a real sim node."""
from __future__ import annotations

import array
import json
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from icl_instruction_node.core.plan import Find, Pick, Plan
from icl_policy_node.core.policy_episode import EpisodeTracker
from icl_policy_node.core.commands import (
    FORWARD_SPEED,
    TURN_RATE,
    FrameError,
    command_for_action,
    image_fields,
    image_from_fields,
)
from icl_sim_node.core.sim_state import SimState, TaskStatus
from policy_fixtures import TINY_SIM_SEED, last_status, paper_plan_json, ros_args, start_graph, states_of

PLAN = Plan("find the bread, take it", (Find("bread"), Pick("bread")))


def test_image_round_trip_keeps_pixels() -> None:
    image = np.random.default_rng(0).integers(0, 256, (8, 6, 3), dtype=np.uint8)
    fields = image_fields(image)
    data = array.array("B", fields["data"])  # what rclpy gives for uint8[] fields
    back = image_from_fields(fields["encoding"], fields["height"], fields["width"], fields["step"], data, None)
    assert np.array_equal(back, image)


def test_padded_rows_are_cropped() -> None:
    image = np.arange(4 * 4 * 3, dtype=np.uint8).reshape(4, 4, 3)
    padded = np.concatenate([image.reshape(4, 12), np.full((4, 4), 255, np.uint8)], axis=1)
    back = image_from_fields("rgb8", 4, 4, 16, padded.tobytes(), 4)
    assert np.array_equal(back, image)


@pytest.mark.parametrize(
    ("encoding", "height", "width", "step", "size", "expected_size", "message"),
    [
        ("bgr8", 4, 4, 12, 48, 4, "encoding 'bgr8'"),
        ("mono8", 4, 4, 4, 16, 4, "encoding 'mono8'"),
        ("rgb8", 4, 5, 15, 60, 4, "5x4 does not match"),
        ("rgb8", 4, 4, 10, 40, 4, "step 10"),
        ("rgb8", 4, 4, 12, 47, 4, "47 bytes"),
        ("rgb8", 0, 4, 12, 0, None, "empty"),
    ],
)
def test_bad_frames_name_the_bad_field(encoding: str, height: int, width: int, step: int, size: int,
                                       expected_size: int | None, message: str) -> None:
    with pytest.raises(FrameError, match=message):
        image_from_fields(encoding, height, width, step, bytes(size), expected_size)


@settings(max_examples=200, deadline=None)
@given(encoding=st.sampled_from(["rgb8", "bgr8", "rgba8", "", "16UC1"]), height=st.integers(-2, 12),
       width=st.integers(-2, 12), step=st.integers(-2, 40), size=st.integers(0, 400))
def test_any_frame_is_either_a_valid_image_or_a_frame_error(encoding: str, height: int, width: int, step: int,
                                                              size: int) -> None:
    try:
        image = image_from_fields(encoding, height, width, step, bytes(size), 8)
    except FrameError:
        return
    assert image.shape == (8, 8, 3) and image.dtype == np.uint8


def test_commands_follow_the_design_mapping() -> None:
    assert (command_for_action(0).linear_x, command_for_action(0).angular_z) == (FORWARD_SPEED, 0.0)
    assert command_for_action(1).angular_z == pytest.approx(math.pi / 2) == TURN_RATE
    assert command_for_action(2).angular_z == pytest.approx(-math.pi / 2)
    assert [command_for_action(a).is_motion for a in range(10)] == [True] * 3 + [False] * 7
    calls = [(command_for_action(a).service, command_for_action(a).data) for a in (np.int64(3), *range(4, 10))]
    assert calls == [("gripper", True), ("gripper", False), ("open", True), ("toggle", True), ("fill", None),
                     ("pour", None), ("wash", None)]


def test_tracker_runs_the_last_stage_by_default_and_a_chosen_one_on_request() -> None:
    tracker = EpisodeTracker(max_steps=10)
    tracker.set_plan(PLAN)
    assert tracker.stage_plan == PLAN and tracker.stage_plan.model_text == "find the bread, take it"
    first = EpisodeTracker(max_steps=10, stage=0)
    first.set_plan(PLAN)
    assert first.stage_plan == PLAN.stage(0) and first.stage_index == 0
    assert first.stage_plan.model_text == "find the bread"
    with pytest.raises(ValueError, match="stage 2 out of range"):
        EpisodeTracker(max_steps=10, stage=2).set_plan(PLAN)


def _doc(step: int, event: str = "action", episode: int = 1, plan: Plan | None = PLAN, completed: tuple[int, ...] = (),
         success: bool = False, failed: bool = False) -> SimState:
    """A sim document of the sim verifying ``plan`` (None: no task)."""
    task = None if plan is None else TaskStatus(plan, -1, max(completed, default=-1) + 1, completed, success, failed)
    return SimState(step, event, episode, task=task)


def test_tracker_keeps_one_action_in_flight_and_stops_at_max_steps() -> None:
    tracker = EpisodeTracker(max_steps=3)
    tracker.on_sim_state(_doc(1, "reset"))
    assert not tracker.ready_to_act()  # no plan yet
    tracker.set_plan(PLAN)
    documents = iter(range(2, 100))  # the sim's step counter
    for _ in range(3):
        assert tracker.ready_to_act()
        tracker.count_action()
        assert not tracker.ready_to_act()  # waits for the sim's answer
        tracker.on_sim_state(_doc(next(documents), "plan"))
        assert tracker.in_flight == 1, "a plan document is no answer"
        answer = _doc(next(documents))
        tracker.on_sim_state(answer)
        assert tracker.on_sim_state(answer) == "duplicate" and tracker.in_flight == 0, "one answer counts once"
    assert tracker.done and tracker.reason == "max_steps" and not tracker.ready_to_act()
    assert tracker.on_sim_state(_doc(20, "reset", 2)) == "reset"
    assert tracker.ready_to_act() and tracker.step == 0 and tracker.episodes == 2


def test_tracker_acts_only_once_the_sim_verifies_its_stage() -> None:
    tracker = EpisodeTracker(max_steps=10)
    tracker.on_sim_state(_doc(1, "reset", plan=None))
    tracker.set_plan(PLAN)
    assert not tracker.ready_to_act(), "the view from before the sim took the plan is not the plan's"
    tracker.on_sim_state(_doc(2, "plan", plan=Plan(PLAN.text, (Find("mug"), Pick("mug")))))
    assert not tracker.ready_to_act(), "the same text with other subtasks is another plan"
    tracker.on_sim_state(_doc(3, "reset", 2, plan=Plan("get the bread", PLAN.subtasks)))
    assert tracker.ready_to_act(), "the same subtasks in other words are this plan"


def test_tracker_waits_out_an_action_sent_before_a_reset() -> None:
    tracker = EpisodeTracker(max_steps=50)
    tracker.on_sim_state(_doc(1, "reset"))
    tracker.set_plan(PLAN)
    tracker.count_action()
    assert tracker.on_sim_state(_doc(2, "reset", 2)) == "reset"
    assert not tracker.ready_to_act(), "the old action is still to be answered, in the new episode"
    tracker.on_sim_state(_doc(3, "action", 2))
    assert tracker.ready_to_act() and tracker.step == 0


def test_tracker_forgets_actions_in_flight_when_the_sim_restarts() -> None:
    tracker = EpisodeTracker(max_steps=50)
    tracker.on_sim_state(_doc(40, "action", 3))
    tracker.set_plan(PLAN)
    tracker.count_action()
    assert tracker.on_sim_state(_doc(1, "reset", 1)) == "restart"  # a new sim counts from 1
    assert tracker.ready_to_act() and tracker.in_flight == 0


def test_tracker_success_only_from_the_task_of_its_own_plan_by_structure() -> None:
    full = EpisodeTracker(max_steps=50)
    full.set_plan(PLAN)
    full.on_sim_state(_doc(4, completed=(0,)))
    assert not full.done  # subtask 0 of 2 only
    full.on_sim_state(_doc(5, plan=Plan("find the mug, take it", (Find("mug"), Pick("mug"))), completed=(1,),
                           success=True))
    assert not full.done, "events of another plan are not this episode's"
    full.on_sim_state(_doc(6, plan=Plan(PLAN.text, (Find("mug"), Pick("mug"))), completed=(1,), success=True))
    assert not full.done, "the same text with other subtasks is another plan"
    full.on_sim_state(_doc(7, plan=Plan("get the bread", PLAN.subtasks), completed=(1,), success=True))
    assert full.reason == "success", "the same subtasks in other words are this plan"
    first = EpisodeTracker(max_steps=50, stage=0)
    first.set_plan(PLAN)
    first.on_sim_state(_doc(4, completed=(0,)))
    assert first.reason == "success", "stage 0's last subtask done in the whole plan the sim verifies"
    stage = EpisodeTracker(max_steps=50, stage=0)
    stage.set_plan(PLAN)
    stage.on_sim_state(_doc(4, plan=PLAN.stage(0), completed=(0,), success=True))
    assert stage.reason == "success", "the sim verifies the running stage itself"
    failing = EpisodeTracker(max_steps=50)
    failing.set_plan(PLAN)
    failing.on_sim_state(_doc(4, failed=True))
    assert failing.reason == "failed"


@pytest.mark.slow  # tiny_checkpoint trains
def test_checkpoint_watcher_reports_each_bad_version_once_and_keeps_the_last_good_policy(tmp_path, tiny_checkpoint):
    import os
    import shutil

    from icl_policy_node.core.policy_loader import CheckpointWatcher, PollOutcome

    path = tmp_path / "model.pt"
    watcher = CheckpointWatcher(path)
    assert "does not exist" in watcher.poll().message and watcher.poll().message == ""  # said once
    shutil.copyfile(tiny_checkpoint, path)
    assert watcher.poll().loaded and watcher.policy is not None
    assert watcher.poll() == PollOutcome(False), "an unchanged file is not loaded again"
    good = watcher.policy
    path.write_bytes(b"\x80\x02garbage")
    os.utime(path, ns=(path.stat().st_mtime_ns + 10**9,) * 2)
    outcome = watcher.poll()
    assert not outcome.loaded and "corrupt" in outcome.message and watcher.policy is good



def test_the_policys_short_path_gives_the_full_networks_q_values() -> None:
    """Policy.act (text features cached per text, channels-last encoder on one image) against the
    whole MDQN run the training way (FrozenEncoder.encode, then network(features, tokens))."""
    import torch

    from icl_instruction_node.core.parser import PAPER_PLAN
    from icl_policy_node.core.encoders import build_encoder
    from icl_policy_node.core.policy import Policy
    from icl_policy_node.ros.shipped_checkpoint import shipped_checkpoint_path

    policy = Policy.from_checkpoint(shipped_checkpoint_path(), device="cpu")
    encoder = build_encoder(policy.checkpoint.encoder_name, policy.checkpoint.encoder_state)
    frames = np.random.default_rng(1).integers(0, 256, (6, 128, 128, 3), dtype=np.uint8)
    for plan in (PAPER_PLAN, PAPER_PLAN.stage(0), PAPER_PLAN.stage(1)):
        tokens = torch.from_numpy(np.asarray(policy.vocabulary.encode(plan.model_text, policy.config.model.max_tokens))[None])
        for frame in frames:
            action, q_values = policy.act(frame, plan)
            with torch.no_grad():
                full = policy.network(torch.from_numpy(encoder.encode(frame[None])), tokens)[0, :plan.n_actions]
            assert action == int(full.argmax()) and np.allclose(q_values, full.numpy(), atol=1e-5)


def test_the_policy_keeps_the_text_features_of_the_newest_texts_only(monkeypatch: pytest.MonkeyPatch) -> None:
    from icl_instruction_node.core.catalogue import ALL_OBJECTS, PICKABLE
    from icl_policy_node.core.policy import TEXT_CACHE_SIZE, Policy
    from icl_policy_node.ros.shipped_checkpoint import shipped_checkpoint_path

    policy = Policy.from_checkpoint(shipped_checkpoint_path(), device="cpu")
    encoded: list[int] = []
    honest = policy.network.encode_text
    monkeypatch.setattr(policy.network, "encode_text", lambda ids: encoded.append(len(ids)) or honest(ids))
    plans = [Plan("x", (Find(a), Pick(b))) for a in ALL_OBJECTS for b in PICKABLE][:TEXT_CACHE_SIZE + 10]
    first = policy.text_features(plans[0])
    torch.testing.assert_close(policy.text_features(plans[0]), first)
    assert encoded == [1], "encoded once per text"
    for plan in plans[1:]:
        policy.text_features(plan)
    assert len(policy.text_encodings) == TEXT_CACHE_SIZE
    assert policy.tokens(plans[0])[0] not in policy.text_encodings and policy.tokens(plans[-1])[0] in policy.text_encodings
    torch.testing.assert_close(policy.text_features(plans[0]), first)  # encoded again, the same


# --- the node, in its own process, against a real sim node ----------------------------------


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(120)
def test_policy_acts_once_per_frame_on_a_real_sim_and_stops_at_max_steps(ros_domain, ros_client, tiny_checkpoint):
    from std_msgs.msg import String

    from ros_harness import NodeProcess, wait_for_subscribers

    with NodeProcess("sim_node", ros_domain, ros_args(seed=TINY_SIM_SEED)), \
            NodeProcess("policy_node", ros_domain, ros_args(checkpoint=tiny_checkpoint, max_steps=12)) as policy:
        received, plan_pub = start_graph(ros_client)
        ros_client.spin_until(lambda: last_status(received).get("checkpoint_loads") == 1, 60, "the checkpoint to load")
        wait_for_subscribers(ros_client, plan_pub, count=2)  # the sim and the policy
        plan_pub.publish(String(data=paper_plan_json()))
        ros_client.spin_until(lambda: last_status(received).get("done"), 60, "the policy to stop")
        ros_client.spin_until(lambda: len([s for s in states_of(received["states"]) if s.event == "action"]) >= 12,
                              10, "the sim's answer to the last action")
        ros_client.spin_for(1.0)  # nothing more may come: the policy stopped
        status = last_status(received)
        actions = [s for s in states_of(received["states"]) if s.event == "action"]
        assert status["reason"] == "max_steps" and status["step"] == 12, status
        assert status["stage"] == 3 and status["stage_text"].startswith("find the bread, take it")
        assert len(actions) == 12, "exactly one primitive per decision: none lost, none doubled"
        motions = [(t.linear.x, t.angular.z) for t in received["twists"]]
        allowed = {(FORWARD_SPEED, 0.0), (0.0, TURN_RATE), (0.0, -TURN_RATE)}
        assert all(m in allowed for m in motions[:-1]) and motions[-1] == (0.0, 0.0), motions
        assert policy.alive()


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(120)
def test_chosen_stage_runs_and_shutdown_leaves_a_zero_twist(ros_domain, ros_client, tiny_checkpoint):
    import signal

    from std_msgs.msg import String

    from ros_harness import NodeProcess, wait_for_subscribers

    with NodeProcess("sim_node", ros_domain), \
            NodeProcess("policy_node", ros_domain, ros_args(checkpoint=tiny_checkpoint, stage=0)) as policy:
        received, plan_pub = start_graph(ros_client)
        wait_for_subscribers(ros_client, plan_pub, count=2)
        plan_pub.publish(String(data=paper_plan_json()))
        ros_client.spin_until(lambda: last_status(received).get("step", 0) >= 3, 60, "three decisions")
        status = last_status(received)
        assert (status["stage"], status["stage_text"]) == (0, "find the bread")
        assert len(status["q_values"]) == 3, "stage 1 only moves: forward, left, right"
        count = len(received["twists"])
        assert policy.stop(signal.SIGINT) == 0
        ros_client.spin_until(lambda: len(received["twists"]) > count and received["twists"][-1].linear.x == 0.0
                              and received["twists"][-1].angular.z == 0.0, 10, "the zero Twist of the shutdown")


@pytest.mark.ros
def test_a_frame_before_its_document_is_decided_early_once_and_the_document_only_sends(ros_domain: int) -> None:
    """Sim mode: the sim sends a frame before its document, so the node decides on the frame while
    the document is on its way and only sends the command when it comes (docs/ros.md, "Latency")."""
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    from icl_instruction_node.core.parser import PAPER_PLAN
    from icl_policy_node.core.policy import Policy
    from icl_policy_node.ros.policy_node import PolicyNode
    from ros_harness import capture_publishers, node_in_process

    stage = PAPER_PLAN.stage(0)

    def frame(sec: int, value: int) -> Image:
        message = Image(**image_fields(np.full((128, 128, 3), value, np.uint8)))
        message.header.stamp.sec = sec
        return message

    def document(step: int, sec: int, plan: Plan = stage) -> String:
        task = TaskStatus(plan, -1, 0)
        return String(data=SimState(step, "action" if step > 1 else "reset", 1, stamp=(sec, 0), task=task).to_json())

    with node_in_process(ros_domain, PolicyNode) as node:
        published = capture_publishers(node)
        acts: list[int] = []
        policy = node.watcher.policy
        policy.act = lambda image, plan, history=None: (acts.append(int(image[0, 0, 0])),
                                                        Policy.act(policy, image, plan, history=history))[1]
        node._on_plan(String(data=stage.to_json()))
        node._on_image(frame(1, 30))
        assert acts == [30] and not published["/cmd_vel"], "decided on arrival, sent with the document"
        node._on_state(document(1, 1))
        assert acts == [30] and len(published["/cmd_vel"]) == 1
        for value in (60, 90, 120):  # a flood of frames before the answer: one early decision
            node._on_image(frame(10 + value, value))
        node._on_state(document(2, 70))
        assert acts == [30, 60] and len(published["/cmd_vel"]) == 2
        expected, _ = Policy.act(policy, np.full((128, 128, 3), 60, np.uint8), stage)
        assert json.loads(published["/policy/status"][-1].data)["action"] == expected
        node._on_image(frame(300, 7))  # decided early for the stage plan in force ...
        node._on_plan(String(data=PAPER_PLAN.to_json()))  # ... which then changes
        node._on_state(document(3, 300, PAPER_PLAN))
        assert acts == [30, 60, 7, 7], "a decision for another stage plan is not used"
        node._on_state(document(4, 400, PAPER_PLAN))
        node._on_image(frame(400, 9))  # a frame after its document: decided and sent at once
        assert acts == [30, 60, 7, 7, 9] and len(published["/cmd_vel"]) == 4
