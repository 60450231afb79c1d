"""Node parameters: every one described (ranges, read-only), bad sets refused with the reason, good
ones in effect when their reason says (docs/ros.md, "Parameters")."""
from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import pytest

from icl_common.core.parameters import check_bounds, config_parameters, parameter, replaced
from icl_policy_node.core.policy_config import PolicyNodeConfig
from icl_policy_node.core.train_config import ConfigError, TrainConfig
from icl_sim_node.core.rewards import RewardConfig
from icl_sim_node.core.sim_config import SimNodeConfig

SRC = Path(__file__).resolve().parents[1] / "src"
#: What each node's live parameters are; every other parameter is read-only.
LIVE = {
    "SimNodeConfig": {"seed", "task_stage", "start_set", "reward.step_penalty", "reward.stage_rewards",
                      "reward.scaling", "reward.shaping", "max_linear_speed", "max_angular_speed"},
    "PolicyNodeConfig": {"stage", "max_steps", "answer_timeout"},
    "InstructionNodeConfig": set(),
    "TrainerNodeConfig": set(),
    "TrainConfig": set(),
}


def node_config_classes() -> dict[str, type]:
    """Every config class a node declares (found in the source, so a new node is checked too)."""
    from icl_instruction_node.ros.instruction_node import InstructionNodeConfig
    from icl_policy_node.ros.trainer_node import TrainerNodeConfig

    known = {cls.__name__: cls for cls in (SimNodeConfig, PolicyNodeConfig, InstructionNodeConfig,
                                           TrainerNodeConfig, TrainConfig)}
    declared = {name for path in SRC.rglob("*.py")
                for name in re.findall(r"declare_config\(self, (\w+)", path.read_text())}
    assert declared == set(known), "a node declares a config this test does not know"
    return known


def test_every_parameter_of_every_node_config_has_a_description_and_says_if_it_is_live() -> None:
    for name, config_class in node_config_classes().items():
        parameters = config_parameters(config_class())
        assert parameters and all(len(p.info.description) > 10 for p in parameters), name
        assert {p.name for p in parameters if not p.info.read_only} == LIVE[name], name
        assert all(p.info.live.startswith(("at ", "with ")) for p in parameters if p.info.live), name


def test_a_config_field_without_a_description_is_refused() -> None:
    @dataclasses.dataclass(frozen=True)
    class Undocumented:
        documented: int = parameter(1, "has one")
        bare: int = 2

    with pytest.raises(TypeError, match="Undocumented.bare is not declared with parameter"):
        config_parameters(Undocumented())
    with pytest.raises(ValueError, match="needs a description"):
        parameter(1, " ")


def test_bounds_are_checked_once_from_the_metadata_by_each_config() -> None:
    @dataclasses.dataclass(frozen=True)
    class Bounded:
        share: float = parameter(0.5, "a share", low=0.0, high=1.0)
        rate: float = parameter(1.0, "a rate", above=0.0)
        count: int = parameter(1, "a count", low=1)

    for changes, message in [({"share": 1.5}, r"share must be in \[0, 1\], got 1.5"),
                             ({"rate": 0.0}, "rate must be > 0, got 0.0"),
                             ({"rate": math.nan}, "rate must be > 0, got nan"),
                             ({"count": 0}, "count must be >= 1, got 0")]:
        with pytest.raises(ValueError, match=message):
            check_bounds(Bounded(**changes))
    check_bounds(Bounded())
    with pytest.raises(ValueError, match=r"max_steps must be in \[1, 1e\+06\], got 0"):
        PolicyNodeConfig(max_steps=0)
    with pytest.raises(ValueError, match=re.escape("task_stage must be in [-1, 15], got -9")):
        SimNodeConfig(task_stage=-9)
    with pytest.raises(ConfigError, match="learning_rate must be > 0, got 0.0"):
        TrainConfig().replace(**{"optimisation.learning_rate": 0.0})


@pytest.mark.parametrize("field", ["scaling", "shaping"])
def test_a_huge_bad_reward_choice_is_named_and_quoted_short(field: str) -> None:
    """A plan may bring its own reward: a megabyte-sized value in a choice field is refused by
    name, and the message quotes only its start (hypothesis found a dict there quoted whole)."""
    huge = {"k" * 50: 10**400, "more": list(range(10_000))}
    with pytest.raises(ValueError, match=f"unknown reward {field} ") as refused:
        RewardConfig.from_dict({field: huge})
    assert len(str(refused.value)) < 200


def test_replaced_changes_nested_fields_by_their_flat_name_and_validates() -> None:
    config = replaced(SimNodeConfig(), {"seed": 5, "reward.scaling": "div10", "reward.stage_rewards": [1.0, 2.0]})
    assert (config.seed, config.reward.scaling, config.reward.stage_rewards) == (5, "div10", (1.0, 2.0))
    with pytest.raises(ValueError, match="unknown reward scaling 'nope'"):
        replaced(config, {"reward.scaling": "nope"})
    with pytest.raises(ValueError, match=r"unknown config keys \['colour', 'seed.x'\]"):
        replaced(config, {"colour": 1, "seed.x": 2})
    with pytest.raises(ConfigError, match=r"unknown config keys \['reward.bonus'\]"):
        TrainConfig().replace(**{"reward.bonus": 1.0})


# --- on ROS, in this process ---------------------------------------------------------------------
@pytest.fixture
def sim(ros_domain: int):
    from icl_sim_node.ros.sim_node import SimNode
    from ros_harness import capture_publishers, node_in_process

    with node_in_process(ros_domain, SimNode, "-p", "image_size:=32") as node:
        node.published = capture_publishers(node)
        yield node


def set_parameter(node, name: str, value: object):
    """What a ``SetParameters`` service call does: one atomic set per parameter."""
    from rclpy.parameter import Parameter

    return node.set_parameters_atomically([Parameter(name, value=value)])


@pytest.mark.ros
def test_each_sim_parameter_is_described_with_its_range_and_whether_it_is_read_only(sim) -> None:
    names = [p.name for p in config_parameters(SimNodeConfig())]
    descriptors = {d.name: d for d in sim.describe_parameters(names)}
    assert all(descriptors[name].description for name in names)
    assert {name for name in names if not descriptors[name].read_only} == LIVE["SimNodeConfig"]
    size = descriptors["image_size"].integer_range[0]
    assert (size.from_value, size.to_value, descriptors["image_size"].read_only) == (16, 1024, True)
    assert descriptors["task_stage"].integer_range[0].from_value == -1
    assert descriptors["max_linear_speed"].floating_point_range[0].from_value == 0.0
    assert "kitchen, galley, island, tiny or gen:SEED" in descriptors["layout"].description
    assert "takes effect at the next /sim/reset" in descriptors["seed"].additional_constraints


@pytest.mark.ros
@pytest.mark.parametrize(("name", "value", "reason"), [
    ("image_size", -5, "Trying to set a read-only parameter: image_size."),
    ("layout", "bogus", "Trying to set a read-only parameter: layout."),
    ("motion_mode", "continuous", "Trying to set a read-only parameter: motion_mode."),
    ("task_stage", -9, "Parameter task_stage out of range. Min: -1"),
    ("seed", -1, "Parameter seed out of range. Min: 0"),
    ("seed", "abc", "Wrong parameter type, expected 'Type.INTEGER' got 'Type.STRING'"),
    ("reward.scaling", "nope", "unknown reward scaling 'nope'; supported: incremental, norm, div10"),
    ("reward.stage_rewards", [0.0], "must hold a reward of at least"),
    ("start_set", "test", "unknown start set 'test'; supported: train, heldout, all"),
    ("max_linear_speed", 0.0, "max_linear_speed must be > 0, got 0.0"),
    ("max_linear_speed", 1e6, "Parameter max_linear_speed out of range Min: 0.0, Max: 2.0"),
    ("max_angular_speed", 1.0e300, "Parameter max_angular_speed out of range Min: 0.0, Max: 6.28"),
    ("task_stage", 17, "Parameter task_stage out of range. Min: -1, Max: 15, value: 17"),
    ("task_stage", 2**63 - 1, "Parameter task_stage out of range. Min: -1, Max: 15"),
    ("seed", 2**63 - 1, "Parameter seed out of range. Min: 0, Max: 4294967295"),
    ("service_queue_depth", 5, "Trying to set a read-only parameter: service_queue_depth."),
])
def test_a_bad_sim_parameter_is_refused_with_the_reason_and_changes_nothing(sim, name: str, value: object,
                                                                             reason: str) -> None:
    before = sim.config
    result = set_parameter(sim, name, value)
    assert not result.successful and reason in result.reason
    assert sim.config is before
    unchanged = {p.name: p.value for p in config_parameters(before)}[name]
    current = sim.get_parameter(name).value
    assert (list(current) if isinstance(unchanged, tuple) else current) == (
        list(unchanged) if isinstance(unchanged, tuple) else unchanged)


@pytest.mark.ros
def test_a_task_stage_beyond_the_plan_in_force_is_refused_and_a_later_shorter_plan_is_logged(sim) -> None:
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    from icl_common.core import topics
    from icl_instruction_node.core.parser import PAPER_PLAN
    from icl_sim_node.core.sim_state import SimState
    from ros_harness import resolved

    errors: list[str] = []
    logger = sim.get_logger()
    sim.get_logger = lambda: type("Logger", (), {"error": lambda _, text, **kw: errors.append(text),
                                                 "info": logger.info, "warning": logger.warning})()
    states = sim.published[resolved(topics.SIM_STATE_TOPIC)]
    sim._on_plan(String(data=PAPER_PLAN.to_json()))  # 4 subtasks: task_stage -1..3
    result = set_parameter(sim, "task_stage", 4)
    assert not result.successful and sim.config.task_stage == -1
    assert result.reason.startswith("task_stage 4 is beyond the plan in force (") and "task_stage -1..3" in result.reason
    assert set_parameter(sim, "task_stage", 3).successful and sim.config.task_stage == 3
    assert sim._on_reset(Trigger.Request(), Trigger.Response()).success and not errors
    sim._on_plan(String(data=PAPER_PLAN.stage(0).to_json()))  # a shorter plan comes later
    assert SimState.from_json(states[-1].data).event == "plan_error"
    assert errors and "task_stage 3 is beyond the plan in force" in errors[-1]
    answer = sim._on_reset(Trigger.Request(), Trigger.Response())
    assert "task error: task_stage 3 is beyond the plan in force" in answer.message
    assert "/sim/reset: episode" in errors[-1] and "has no task: task_stage 3 is beyond" in errors[-1]


@pytest.mark.ros
def test_one_huge_twist_in_continuous_mode_moves_a_bounded_number_of_steps(ros_domain: int) -> None:
    from geometry_msgs.msg import Twist
    from std_srvs.srv import Trigger

    from icl_sim_node.core.twist_motion import MAX_PRIMITIVES_PER_ADVANCE
    from icl_sim_node.ros.sim_node import SimNode
    from ros_harness import capture_publishers, node_in_process

    with node_in_process(ros_domain, SimNode, "-p", "image_size:=32", "-p", "motion_mode:=continuous") as node:
        published = capture_publishers(node)
        assert not set_parameter(node, "max_angular_speed", 1.0e300).successful
        twist = Twist()
        twist.angular.z = twist.linear.x = 1e300
        node._on_cmd_vel(twist)
        node._last_tick -= 1e6  # a tick long overdue
        node._on_control_tick()
        states = published[node.resolve_topic_name("sim/state")]
        assert 1 <= len(states) - 1 <= MAX_PRIMITIVES_PER_ADVANCE
        assert node._on_reset(Trigger.Request(), Trigger.Response()).success


@pytest.mark.ros
def test_a_new_seed_takes_effect_at_the_next_reset_and_then_continues_its_sequence(sim) -> None:
    from std_srvs.srv import Trigger

    from icl_common.core import topics
    from icl_sim_node.core.sim_session import SimSession
    from icl_sim_node.core.sim_state import SimState
    from icl_sim_node.core.world import KitchenWorld, WorldConfig
    from ros_harness import resolved

    states = sim.published[resolved(topics.SIM_STATE_TOPIC)]
    result = set_parameter(sim, "seed", 5)
    assert result.successful and result.reason == "seed takes effect at the next /sim/reset"
    assert sim.config.seed == 5 and states == [], "nothing happens before the reset"
    poses = []
    for _ in range(2):
        assert sim._on_reset(Trigger.Request(), Trigger.Response()).success
        poses.append(SimState.from_json(states[-1].data).ground_truth["pose"])
    with KitchenWorld(WorldConfig(image_size=32)) as world:  # what a sim started with seed 0 does
        def session_poses(seed: int | None) -> list[dict]:
            session = SimSession(world, start_set=SimNodeConfig().start_set, seed=0)
            session.reset()
            return [session.reset(seed=seed).ground_truth["pose"], session.reset().ground_truth["pose"]]

        assert poses == session_poses(5) != session_poses(None), "reseeded with 5, not seed 0's sequence"


@pytest.mark.ros
def test_reward_and_speed_limits_are_applied_to_the_running_node(sim) -> None:
    from rclpy.parameter import Parameter

    result = sim.set_parameters_atomically([Parameter("reward.scaling", value="div10"),
                                            Parameter("max_linear_speed", value=0.5)])
    assert result.successful
    assert "reward.scaling takes effect at the next /sim/reset or plan" in result.reason
    assert "max_linear_speed takes effect with the next Twist" in result.reason
    assert sim.session.reward == RewardConfig(scaling="div10") and sim.config.max_linear_speed == 0.5


@pytest.mark.ros
@pytest.mark.parametrize(("argument", "named"), [
    ("image_size:=-5", "Parameter image_size out of range. Min: 16, Max: 1024, value: -5"),
    ("task_stage:=-9", "Parameter task_stage out of range. Min: -1"),
    ("seed:=abc", "'seed' to 'abc' of type 'STRING', expecting type 'INTEGER'"),
])
def test_a_bad_parameter_at_start_is_refused_with_the_same_range(ros_domain: int, argument: str, named: str) -> None:
    from rclpy.exceptions import ParameterException

    from icl_common.ros.nodes import BAD_CONFIG_ERRORS
    from icl_sim_node.ros.sim_node import SimNode
    from ros_harness import node_in_process

    assert ParameterException in BAD_CONFIG_ERRORS  # so run_node exits with status 2 and this message
    with pytest.raises(ParameterException, match=re.escape(named)):
        with node_in_process(ros_domain, SimNode, "-p", argument):
            pass


@pytest.mark.ros
def test_the_policy_stage_and_max_steps_change_with_the_next_plan_and_at_once(ros_domain: int) -> None:
    from std_msgs.msg import String

    from icl_instruction_node.core.parser import PAPER_PLAN
    from icl_policy_node.ros.policy_node import PolicyNode
    from ros_harness import node_in_process

    with node_in_process(ros_domain, PolicyNode) as policy:
        names = [p.name for p in config_parameters(PolicyNodeConfig())]
        assert all(d.description for d in policy.describe_parameters(names))
        assert not set_parameter(policy, "max_steps", 0).successful
        assert set_parameter(policy, "answer_timeout", 0.0).reason == "answer_timeout must be > 0, got 0.0"
        assert not set_parameter(policy, "max_steps", 10**9).successful  # bounded: 1 to 1 000 000
        assert not set_parameter(policy, "answer_timeout", float("inf")).successful  # at most an hour
        assert not set_parameter(policy, "answer_timeout", 1e300).successful
        assert set_parameter(policy, "checkpoint", "/tmp/x.pt").reason == (
            "Trying to set a read-only parameter: checkpoint.")
        policy._on_plan(String(data=PAPER_PLAN.to_json()))
        assert policy.tracker.stage_index == PAPER_PLAN.n_stages - 1, "stage -1: the full plan"
        result = set_parameter(policy, "stage", 0)
        assert result.successful and result.reason == "stage takes effect with the next plan on stages_topic"
        assert policy.tracker.stage_index == PAPER_PLAN.n_stages - 1, "the running plan keeps its stage"
        policy._on_plan(String(data=PAPER_PLAN.to_json()))
        assert (policy.config.stage, policy.tracker.stage_index) == (0, 0)
        assert set_parameter(policy, "max_steps", 7).successful and policy.tracker.max_steps == 7


@pytest.mark.ros
def test_a_config_with_live_parameters_needs_a_node_that_applies_them(ros_domain: int) -> None:
    from rclpy.node import Node

    from icl_common.ros.nodes import declare_config
    from ros_harness import node_in_process

    @dataclasses.dataclass(frozen=True)
    class Live:
        rate: float = parameter(1.0, "a rate", above=0.0, live="at once")

    with node_in_process(ros_domain, lambda context: Node("live_test", context=context)) as node:
        with pytest.raises(TypeError, match=r"Live has live parameters \(rate\); pass on_change"):
            declare_config(node, Live)
