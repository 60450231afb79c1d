"""The policy's live ``stage`` parameter: a set is checked against its bound, the plan in force
and the loaded model (the shipped one, 5 actions), and refused with the reason."""
from __future__ import annotations

import os
import subprocess

import pytest

from icl_instruction_node.core.parser import PAPER_PLAN, parse_instruction
from icl_policy_node.core.policy_episode import EpisodeTracker, stage_index

pytestmark = pytest.mark.ros


def set_stage(node, value: object):
    """What a ``SetParameters`` service call does: one atomic set."""
    from rclpy.parameter import Parameter

    return node.set_parameters_atomically([Parameter("stage", value=value)])


def send_plan(node, plan) -> None:
    from std_msgs.msg import String

    node._on_plan(String(data=plan.to_json()))


def test_stage_index_counts_from_either_end_and_names_the_allowed_range() -> None:
    assert [stage_index(k, PAPER_PLAN) for k in (0, 3, -1, -4)] == [0, 3, 3, 0]
    for bad in (4, 99, -5):
        with pytest.raises(ValueError, match=rf"stage {bad} out of range for a plan of 4 stages \(allowed -4..3\)"):
            stage_index(bad, PAPER_PLAN)
    tracker = EpisodeTracker(max_steps=5, stage=-2)
    tracker.set_plan(PAPER_PLAN)
    assert tracker.stage_index == 2


def test_a_stage_outside_the_bound_or_the_plan_in_force_is_refused_with_the_reason(ros_domain: int) -> None:
    from icl_policy_node.ros.policy_node import PolicyNode
    from ros_harness import node_in_process

    with node_in_process(ros_domain, PolicyNode) as policy:
        assert policy.watcher.policy is not None and policy.watcher.policy.n_actions == 5
        refused = set_stage(policy, 99)
        assert not refused.successful and "out of range" in refused.reason and "15" in refused.reason
        assert policy.config.stage == -1
        assert set_stage(policy, 5).successful, "no plan yet: only the bound (16 stages) applies"
        assert set_stage(policy, -1).successful

        send_plan(policy, PAPER_PLAN.stage(1))  # a plan of two stages is in force
        refused = set_stage(policy, 3)
        assert not refused.successful
        assert refused.reason == ("stage 3 out of range for a plan of 2 stages (allowed -2..1): the plan in force "
                                  "is 'find the bread, take it'")
        assert set_stage(policy, -3).reason.startswith("stage -3 out of range for a plan of 2 stages")
        assert policy.config.stage == -1 and policy.tracker.stage_index == 1, "a refused set changes nothing"
        accepted = set_stage(policy, 0)
        assert accepted.successful and accepted.reason == "stage takes effect with the next plan on stages_topic"
        assert set_stage(policy, "two").successful is False, "a string is not an integer stage"


def test_a_stage_that_needs_more_actions_than_the_loaded_model_is_refused(ros_domain: int) -> None:
    from icl_policy_node.ros.policy_node import PolicyNode
    from ros_harness import node_in_process

    plan = parse_instruction("find the fridge, open it")  # stage 0 moves (3 actions), stage 1 opens (6)
    with node_in_process(ros_domain, PolicyNode) as policy:
        set_stage(policy, 0)
        send_plan(policy, plan)
        assert policy.tracker.stage_index == 0
        refused = set_stage(policy, 1)
        assert not refused.successful
        assert refused.reason == ("stage 1 of the plan in force needs 6 actions, but the loaded model has 5; it can "
                                  "run stages of up to 5 actions")
        assert set_stage(policy, -2).successful, "stage -2 is stage 0 here"


def test_ros2_param_set_of_a_stage_out_of_range_says_why(ros_domain: int) -> None:
    from icl_common.core.processes import ros_environment
    from ros_harness import VENV_BIN, NodeProcess

    ros2 = VENV_BIN / "ros2"
    if not ros2.exists():
        pytest.skip(f"{ros2} is absent (make installs it from ../shared/ros2-tools)")
    env = {**ros_environment(ros_domain), "PATH": f"{VENV_BIN}{os.pathsep}{os.environ.get('PATH', '')}"}

    def ros2_param_set(value: str) -> subprocess.CompletedProcess:
        return subprocess.run([str(ros2), "param", "set", "--no-daemon", "--timeout", "20", "/icl_policy", "stage",
                               value], env=env, capture_output=True, text=True, timeout=90)

    with NodeProcess("policy_node", ros_domain) as policy:
        refused = ros2_param_set("99")
        expected = "Setting parameter failed: Parameter stage out of range. Min: -16, Max: 15, value: 99"
        assert expected in refused.stderr, refused.stdout + refused.stderr
        accepted = ros2_param_set("0")
        assert accepted.stdout == "Set parameter successful: stage takes effect with the next plan on stages_topic\n", (
            accepted.stderr)
        assert policy.alive(), policy.log()
