"""The sim node: its rclpy-free logic (Twist mapping, integrator, session) and the node on real ROS."""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest
import yaml

from icl_instruction_node.core.plan import Plan
from icl_sim_node.core.rewards import RewardConfig
from icl_sim_node.core.sim_config import SimNodeConfig
from icl_sim_node.core.sim_session import SimSession
from icl_sim_node.core.sim_state import SimState
from icl_sim_node.core.twist_motion import (MAX_ANGULAR_SPEED, MAX_LINEAR_SPEED, MAX_PRIMITIVES_PER_ADVANCE, TwistIntegrator,
                                            check_twist, discrete_primitive, planar_pose, yaw_quaternion)
from icl_sim_node.core.world import Action, KitchenWorld, WorldConfig

ROOT = Path(__file__).resolve().parents[1]
SIM_YAML = ROOT / "src" / "icl_bringup" / "config" / "sim.yaml"
CONFIG = SimNodeConfig()


# --- Twist checks and mapping --------------------------------------------------------------
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("where", range(6))
def test_twist_with_any_non_finite_component_is_rejected(bad: float, where: int) -> None:
    components = [0.1, 0.0, 0.0, 0.0, 0.0, 0.5]
    components[where] = bad
    check = check_twist(components[:3], components[3:], CONFIG)
    assert check.rejected is not None and "non-finite" in check.rejected


def test_huge_finite_twist_is_clamped_to_the_limits_and_keeps_its_sign() -> None:
    check = check_twist((1e300, 0, 0), (0, 0, -1e12), CONFIG)
    assert check.rejected is None and check.clamped
    assert (check.linear_x, check.angular_z) == (CONFIG.max_linear_speed, -CONFIG.max_angular_speed)
    assert not check_twist((0.25, 0, 0), (0, 0, 0), CONFIG).clamped


@pytest.mark.parametrize(("linear_x", "angular_z", "expected"), [
    (0.25, 0.0, Action.FORWARD), (0.25, 1.0, Action.FORWARD), (0.0, 1.0, Action.LEFT), (0.0, -1.0, Action.RIGHT),
    (0.0, 0.0, None), (-0.25, 0.0, None),
])
def test_discrete_mapping_of_design_md(linear_x: float, angular_z: float, expected: int | None) -> None:
    assert discrete_primitive(linear_x, angular_z) == expected


def test_integrator_emits_one_primitive_per_cell_and_quarter_turn() -> None:
    integrator = TwistIntegrator(cell_size=0.25, command_timeout_s=10.0)
    integrator.command(0.25, 0.0, now_s=0.0)
    emitted = [a for t in range(1, 41) for a in integrator.advance(0.05, now_s=t * 0.05)]  # 2 s at 0.25 m/s
    assert emitted == [Action.FORWARD, Action.FORWARD]
    integrator.command(0.0, -math.pi / 2, now_s=2.0)
    emitted = [a for t in range(1, 21) for a in integrator.advance(0.05, now_s=2.0 + t * 0.05)]  # 1 s at -90°/s
    assert emitted == [Action.RIGHT]


def test_integrator_stops_on_a_stale_or_zero_command() -> None:
    integrator = TwistIntegrator(cell_size=0.25, command_timeout_s=0.5)
    integrator.command(1.0, 0.0, now_s=0.0)
    assert integrator.advance(0.2, now_s=0.2) == []  # 0.2 m so far
    assert integrator.advance(0.2, now_s=0.7) == []  # command is stale: remainder dropped
    assert integrator.distance == 0.0
    integrator.command(0.0, 0.0, now_s=1.0)
    assert integrator.advance(1.0, now_s=1.0) == []


@pytest.mark.timeout(20)
@pytest.mark.parametrize(("linear_x", "angular_z", "dt_s"), [
    (1e300, 1e300, 0.05), (1e6, 0.0, 0.05), (0.0, -1e300, 1e300), (1.0, 1.0, math.inf), (1.0, 0.0, math.nan),
    (math.nan, math.inf, 0.05),
])
def test_the_integrator_does_bounded_work_per_tick_whatever_it_is_sent(linear_x: float, angular_z: float,
                                                                       dt_s: float) -> None:
    integrator = TwistIntegrator(cell_size=0.25, command_timeout_s=0.5)
    integrator.command(linear_x, angular_z, now_s=0.0)
    for tick in range(1, 101):
        emitted = integrator.advance(dt_s, now_s=tick * 0.004)
        assert len(emitted) <= MAX_PRIMITIVES_PER_ADVANCE
        assert 0.0 <= integrator.distance < 0.25 and abs(integrator.angle) < math.pi / 2


def test_the_integrator_clips_to_the_largest_speeds_and_a_late_tick_does_not_catch_up() -> None:
    integrator = TwistIntegrator(cell_size=0.25, command_timeout_s=10.0)
    integrator.command(1e300, 0.0, now_s=0.0)
    assert integrator.advance(0.125, now_s=0.125) == [Action.FORWARD]  # 2 m/s for 1/8 s: one cell
    assert integrator.advance(100.0, now_s=5.0) == [Action.FORWARD] * 4  # 0.5 s of the 100 s gap: four
    integrator.command(0.0, -1e300, now_s=5.0)
    assert integrator.advance(0.25, now_s=5.25) == [Action.RIGHT]  # 2π rad/s for 1/4 s: a quarter turn
    assert MAX_PRIMITIVES_PER_ADVANCE == 6 and (MAX_LINEAR_SPEED, MAX_ANGULAR_SPEED) == (2.0, 2 * math.pi)


@pytest.mark.parametrize(("changes", "named"), [
    ({"max_angular_speed": 1e300}, "max_angular_speed must be <= 6.28319, got 1e+300"),
    ({"max_angular_speed": math.inf}, "max_angular_speed must be <= 6.28319"),
    ({"max_angular_speed": math.nan}, "max_angular_speed must be > 0"),
    ({"max_linear_speed": 1e6}, "max_linear_speed must be <= 2, got 1000000.0"),
    ({"max_linear_speed": -1.0}, "max_linear_speed must be > 0"),
    ({"control_rate_hz": 1e9}, "control_rate_hz must be <= 1000"),
    ({"command_timeout_s": 1e300}, "command_timeout_s must be <= 60"),
    ({"task_stage": 16}, "task_stage must be in [-1, 15], got 16"),
    ({"task_stage": 2**63 - 1}, "task_stage must be in [-1, 15]"),
    ({"seed": 2**63 - 1}, "seed must be in [0, 4.29497e+09]"),
    ({"service_queue_depth": 0}, "service_queue_depth must be in [1, 10000], got 0"),
])
def test_every_sim_number_is_bounded_to_what_the_sim_can_do(changes: dict, named: str) -> None:
    with pytest.raises(ValueError, match=re.escape(named)):
        SimNodeConfig(**changes)
    assert SimNodeConfig(max_linear_speed=MAX_LINEAR_SPEED, max_angular_speed=MAX_ANGULAR_SPEED, task_stage=15)


def test_every_live_sim_number_has_an_upper_bound() -> None:
    from icl_common.core.parameters import config_parameters

    live_numbers = [p for p in config_parameters(SimNodeConfig()) if not p.info.read_only
                    and isinstance(p.value, (int, float)) and not isinstance(p.value, bool)]
    assert {p.name for p in live_numbers} == {"seed", "task_stage", "reward.step_penalty", "max_linear_speed",
                                              "max_angular_speed"}
    assert all(p.info.high is not None and (p.info.low is not None or p.info.above is not None) for p in live_numbers)


def test_planar_pose_and_quaternion() -> None:
    x, y, yaw = planar_pose(2, 3, 1)
    assert (x, y) == pytest.approx((0.625, 0.875)) and yaw == pytest.approx(math.pi / 2)
    qx, qy, qz, qw = yaw_quaternion(yaw)
    assert (qx, qy) == (0.0, 0.0) and qz**2 + qw**2 == pytest.approx(1.0) and qz == pytest.approx(math.sqrt(0.5))


def test_bad_config_values_are_named() -> None:
    with pytest.raises(ValueError, match="motion_mode 'teleport'"):
        SimNodeConfig(motion_mode="teleport")
    with pytest.raises(ValueError, match="control_rate_hz"):
        SimNodeConfig(control_rate_hz=0.0)
    with pytest.raises(ValueError, match="'cubic'"):
        SimNodeConfig(reward=RewardConfig(scaling="cubic"))


# --- the session (no ROS) ------------------------------------------------------------------
@pytest.fixture
def session() -> SimSession:
    world = KitchenWorld(WorldConfig(layout="kitchen", image_size=32, seed=3))
    yield SimSession(world)
    world.close()


def _find_plan(name: str) -> str:
    return json.dumps({"text": f"find the {name}", "stages": [f"find the {name}"],
                       "subtasks": [{"verb": "find", "object": name, "receptacle": None, "relation": None}]})


def test_step_counter_grows_with_every_document_and_across_resets(session: SimSession) -> None:
    steps = [session.reset(seed=1).step, session.act(Action.LEFT)[1].step, session.reset().step,
             session.set_plan("not json").step, session.act(Action.RIGHT)[1].step]
    assert steps == sorted(steps) and len(set(steps)) == len(steps)
    assert session.episode_id == 2


def test_a_find_plan_completes_when_its_object_comes_into_view(session: SimSession) -> None:
    for seed in range(50):  # a pose from which one left turn brings something into view, after a first
        session.reset(seed=seed)  # move: the plan then comes mid-episode and is verified from there
        session.act(Action.RIGHT)
        after, _ = session.world.transition(session.world.state, Action.LEFT)
        newly_seen = set(session.world.visible_objects(after)) - set(session.world.visible_objects())
        if newly_seen:
            break
    else:
        pytest.fail("no start pose among 50 seeds sees a new object after one left turn")
    target = sorted(newly_seen)[0]
    assert session.set_plan(_find_plan(target)).event == "plan"
    _, document = session.act(Action.LEFT)
    task = document.task
    assert task.plan == Plan.from_json(_find_plan(target)) and task.completed == (0,) and task.success and task.done
    assert document.reward == pytest.approx(-0.05 + 5.0)
    _, after_done = session.act(Action.LEFT)
    assert after_done.reward == 0.0 and after_done.task.completed == () and after_done.task.done


def test_plans_that_cannot_run_here_are_error_documents_not_crashes() -> None:
    with KitchenWorld(WorldConfig(layout="tiny", image_size=32)) as world:
        session = SimSession(world)
        missing = session.set_plan(_find_plan("kettle"))
        assert missing.event == "plan_error" and "kettle" in missing.error and missing.task is None
        garbage = session.set_plan("{not json")
        assert garbage.event == "plan_error" and "JSON" in garbage.error
        bad_stage = session.set_plan(_find_plan("bowl"))
        assert bad_stage.event == "reset" and bad_stage.task is not None, "a plan before any move restarts the episode"
        assert "task_stage 3 is beyond the plan in force" in session.reset(stage=3).error
        kept = session.reset(stage=0).task
        assert kept is not None and kept.plan == Plan.from_json(_find_plan("bowl")), "the plan is kept for a later reset"


def test_a_task_stage_beyond_the_plan_in_force_is_named_not_silently_dropped(session: SimSession) -> None:
    from icl_instruction_node.core.parser import PAPER_PLAN

    assert session.stage_problem(7) is None, "no plan yet: any stage in the range may come"
    session.set_plan(PAPER_PLAN.to_json())
    assert session.stage_problem(3) is None and session.stage_problem(-1) is None
    problem = session.stage_problem(4)
    assert problem is not None and problem.startswith("task_stage 4 is beyond the plan in force (")
    assert "has 4 subtasks: task_stage -1..3" in problem
    document = session.reset(stage=4)
    assert document.task is None and document.error.startswith(problem)
    assert "no task is verified until task_stage or the plan changes" in document.error
    assert session.set_plan(_find_plan("bread")).event == "plan_error", "a shorter plan than the stage in force"


def test_gripper_answers_why_nothing_happened(session: SimSession) -> None:
    session.reset(seed=0)
    success, message, document = session.interact("gripper", data=False)
    assert (success, message) == (False, "hand empty")
    assert document.outcome["event"] == "failed"


# --- the node on ROS -----------------------------------------------------------------------
@pytest.mark.ros
@pytest.mark.parametrize(("parameter", "named"), [
    ("motion_mode:=teleport", "'teleport'"),
    ("layout:=moon_base", "'moon_base'"),
    ("control_rate_hz:=fast", "control_rate_hz"),
    ("camera_topic:=/not a topic", "not a topic"),
    ("image_size:=1.5", "'image_size' to '1.5' of type 'DOUBLE', expecting type 'INTEGER'"),
    ("reward.stage_rewards:=[5,10,15,20]", "'reward.stage_rewards' to '[5, 10, 15, 20]' of type 'INTEGER_ARRAY', expecting type 'DOUBLE_ARRAY'"),
    ("reward.scaling:=cubic", "unknown reward scaling 'cubic'"),
    ("start_set:=test", "unknown start set 'test'"),
    ("image_size:=8", "Parameter image_size out of range. Min: 16, Max: 1024, value: 8"),
])
def test_a_bad_parameter_stops_the_node_with_a_message_naming_it(ros_domain: int, parameter: str, named: str) -> None:
    import subprocess

    from icl_common.core.processes import ros_environment
    from ros_harness import VENV_BIN

    result = subprocess.run([str(VENV_BIN / "sim_node"), "--ros-args", "-p", parameter], env=ros_environment(ros_domain),
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2, result.stderr[-2000:]
    assert named in result.stderr and "Traceback" not in result.stderr


@pytest.mark.ros
@pytest.mark.parametrize(("content", "named"), [
    (None, "Error opening YAML file"),
    ("icl_sim:\n  ros__parameters:\n    layout: [unclosed\n", "Error parsing"),
])
def test_a_params_file_that_cannot_be_read_stops_the_node_with_a_message(ros_domain: int, tmp_path: Path,
                                                                         content: str | None, named: str) -> None:
    import subprocess

    from icl_common.core.processes import ros_environment
    from ros_harness import VENV_BIN

    params_file = tmp_path / "sim.yaml"
    if content is not None:
        params_file.write_text(content)
    result = subprocess.run([str(VENV_BIN / "sim_node"), "--ros-args", "--params-file", str(params_file)],
                            env=ros_environment(ros_domain), capture_output=True, text=True, timeout=60)
    assert result.returncode == 2, result.stderr[-2000:]
    assert "sim_node: bad ROS arguments: " in result.stderr and str(params_file) in result.stderr
    assert named in result.stderr and "Traceback" not in result.stderr


@pytest.mark.ros
def test_sim_node_publishes_moves_grips_and_resets(ros_domain: int, ros_client, tmp_path: Path) -> None:
    from geometry_msgs.msg import Twist
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    from std_msgs.msg import String
    from std_srvs.srv import SetBool, Trigger

    from icl_instruction_node.core.parser import PAPER_PLAN
    from ros_harness import NodeProcess, connect_sim

    params = yaml.safe_load(SIM_YAML.read_text())
    params["/**"]["ros__parameters"].update(layout="tiny", image_size=48, seed=5)
    params_file = tmp_path / "sim.yaml"
    params_file.write_text(yaml.safe_dump(params))
    with NodeProcess("sim_node", ros_domain, ["--ros-args", "--params-file", str(params_file)]) as sim:
        set_parameters = ros_client.node.create_client(SetParameters, "/icl_sim/set_parameters")
        endpoints = connect_sim(ros_client)
        images, odoms, states, latest = endpoints.images, endpoints.odoms, endpoints.states, endpoints.latest
        cmd_vel, plans, gripper, reset = endpoints.cmd_vel, endpoints.plans, endpoints.gripper, endpoints.reset

        frame = images[0]
        assert (frame.height, frame.width, frame.encoding, frame.step, len(frame.data)) == (48, 48, "rgb8", 144, 48 * 48 * 3)
        assert frame.header.frame_id == "camera_optical_frame"
        assert (odoms[0].header.frame_id, odoms[0].child_frame_id) == ("odom", "base_link")
        first = SimState.from_json(states[0].data)
        assert first.event == "reset" and first.ground_truth["layout"] == "tiny"
        assert first.stamp == (frame.header.stamp.sec, frame.header.stamp.nanosec), "the document names its frame"
        assert len(images) == 1, "a plan document comes without a new frame"

        turn_left = Twist()
        turn_left.angular.z = 1.0
        cmd_vel.publish(turn_left)
        ros_client.spin_until(lambda: latest().event == "action" and len(odoms) == 2, 10, "the state after a left turn")
        turned = latest()
        assert turned.outcome["event"] == "turned" and turned.step > first.step and turned.stamp > first.stamp
        assert turned.ground_truth["pose"]["heading"] == (first.ground_truth["pose"]["heading"] + 1) % 4
        yaw = turned.ground_truth["pose"]["heading"] * math.pi / 2
        assert odoms[1].pose.pose.orientation.z == pytest.approx(math.sin(yaw / 2))

        cmd_vel.publish(Twist())  # a zero Twist does nothing ...
        place = ros_client.call(gripper, SetBool.Request(data=False))
        assert (place.success, place.message) == (False, "hand empty")
        ros_client.spin_until(lambda: latest().step == turned.step + 1, 10, "the state after the gripper call")
        assert latest().outcome["action"] == 4  # ... so the next state is the gripper's

        plans.publish(String(data=_find_plan("kettle")))
        ros_client.spin_until(lambda: latest().event == "plan_error", 10, "the plan error")
        assert "kettle" in latest().error
        plans.publish(String(data=PAPER_PLAN.to_json()))
        ros_client.spin_until(lambda: latest().event == "plan", 10, "the paper plan")
        shown = images[-1].header.stamp
        assert latest().stamp == (shown.sec, shown.nanosec), "a plan document names the frame already shown"
        new_values = [Parameter("seed", Parameter.Type.INTEGER, 11).to_parameter_msg(),
                      Parameter("task_stage", Parameter.Type.INTEGER, 1).to_parameter_msg()]
        results = ros_client.call(set_parameters, SetParameters.Request(parameters=new_values)).results
        assert all(result.successful for result in results)

        frames_before = len(images)
        answer = ros_client.call(reset, Trigger.Request())
        assert answer.success and "episode 2" in answer.message
        ros_client.spin_until(lambda: len(images) > frames_before, 10, "a frame after the reset")
        ros_client.spin_until(lambda: latest().event == "reset", 10, "the reset state")
        assert (latest().task.stage, latest().task.plan) == (1, PAPER_PLAN.stage(1))
        with KitchenWorld(WorldConfig(layout="tiny", image_size=48)) as world:  # the start rule, seeded 11
            expected = SimSession(world, start_set=SimNodeConfig().start_set)
            expected.set_plan(PAPER_PLAN.to_json())
            assert latest().ground_truth["pose"] == expected.reset(seed=11, stage=1).ground_truth["pose"]
        assert sim.alive()


@pytest.mark.ros
@pytest.mark.slow
def test_oracle_actions_over_ros_complete_the_paper_task(ros_domain: int, ros_client) -> None:
    from geometry_msgs.msg import Twist
    from std_msgs.msg import String
    from std_srvs.srv import SetBool

    from icl_sim_node.core.oracle import shortest_actions
    from icl_instruction_node.core.parser import PAPER_PLAN
    from ros_harness import NodeProcess, connect_sim

    args = ["--ros-args", "-p", "image_size:=32", "-p", "seed:=7", "-p", "reward.scaling:=div10"]
    with NodeProcess("sim_node", ros_domain, args):
        endpoints = connect_sim(ros_client)
        states, latest, cmd_vel, gripper = endpoints.states, endpoints.latest, endpoints.cmd_vel, endpoints.gripper
        endpoints.plans.publish(String(data=PAPER_PLAN.to_json()))

        ros_client.spin_until(lambda: states and latest().task is not None, 20, "the sim to take the plan")
        with KitchenWorld(WorldConfig(image_size=32)) as planner:
            planner.set_state(planner.state_from_key(latest().state_key))
            actions = shortest_actions(planner, PAPER_PLAN)
        assert actions, "the oracle finds a path from the start pose"
        for action in actions:
            step = latest().step
            if action in (3, 4):
                assert ros_client.call(gripper, SetBool.Request(data=action == 3)).success
            else:
                twist = Twist()
                twist.linear.x, twist.angular.z = {0: (0.25, 0.0), 1: (0.0, 1.0), 2: (0.0, -1.0)}[action]
                cmd_vel.publish(twist)
            ros_client.spin_until(lambda: latest().step > step, 10, f"the state after action {action}")
        task = latest().task
        assert task.plan == PAPER_PLAN and task.success and task.done and task.completed == (3,)
        assert latest().reward == pytest.approx((-0.05 + 20.0) / 10)  # div10 scaling from the parameter
        assert latest().ground_truth["placed"] == [{"object": "bread", "receptacle": "fridge", "relation": "in"}]


@pytest.mark.ros
@pytest.mark.slow
def test_continuous_mode_turns_after_integrating_a_quarter_turn(ros_domain: int, ros_client) -> None:
    from geometry_msgs.msg import Twist
    from std_msgs.msg import String

    from icl_common.ros.nodes import COMMAND_QOS
    from ros_harness import NodeProcess, collect, wait_for_subscribers

    args = ["--ros-args", "-p", "motion_mode:=continuous", "-p", "image_size:=32", "-p", "control_rate_hz:=50.0"]
    with NodeProcess("sim_node", ros_domain, args):
        states = collect(ros_client, String, "/sim/state")
        cmd_vel = ros_client.node.create_publisher(Twist, "/cmd_vel", COMMAND_QOS)
        wait_for_subscribers(ros_client, cmd_vel)
        ros_client.spin_until(lambda: states, 30, "the first state")
        spin = Twist()
        spin.angular.z = math.pi  # 90° in 0.5 s
        ros_client.node.create_timer(0.05, lambda: cmd_vel.publish(spin))  # a teleop stream at 20 Hz
        ros_client.spin_until(lambda: len(states) >= 3, 10, "two turns")
        assert {SimState.from_json(m.data).outcome["action"] for m in states[1:]} == {Action.LEFT}
