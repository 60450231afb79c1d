"""Table I's interactions on the ROS side: the sim's services ``open``, ``toggle``, ``fill``,
``pour`` and ``wash`` (their logic in :class:`SimSession`, the node in-process and as a process)
and the policy's commands of actions 5..9."""
from __future__ import annotations

from typing import Callable, Iterator

import pytest

from icl_common.core import topics
from icl_instruction_node.core.catalogue import POUR_TARGETS
from icl_policy_node.core.commands import command_for_action
from icl_sim_node.core.sim_session import SERVICE_ACTIONS, SimSession, service_action, service_call
from icl_sim_node.core.world import REACH_DISTANCE, Action, KitchenWorld, Pose, WorldConfig, WorldState

INTERACTIONS = (topics.OPEN_SERVICE, topics.TOGGLE_SERVICE, topics.FILL_SERVICE, topics.POUR_SERVICE,
                topics.WASH_SERVICE)


@pytest.fixture(scope="module")
def world() -> Iterator[KitchenWorld]:
    with KitchenWorld(WorldConfig(layout="kitchen", image_size=32)) as kitchen:
        yield kitchen


@pytest.fixture
def session(world: KitchenWorld) -> SimSession:
    session = SimSession(world, seed=0)
    session.reset()
    return session


def reaching(world: KitchenWorld, names: tuple[str, ...], look: Callable[[Pose], WorldState]) -> WorldState:
    """``look(pose)`` at the first pose (sorted) from which one of ``names`` is visible within reach."""
    for cell in sorted(world.free_cells()):
        for heading in range(4):
            state = look(Pose(*cell, heading))
            seen = world.visible(state)
            if any(name in seen and seen[name].distance <= REACH_DISTANCE for name in names):
                return state
    raise AssertionError(f"no pose of the kitchen reaches any of {names}")


def start_at(session: SimSession, state: WorldState) -> WorldState:
    """Put the session's episode in ``state`` (what a run of earlier actions would have done)."""
    session.episode.state = state
    return state


# --- success: one step that does what the message says ---------------------------------------
def test_open_and_close_the_fridge(session: SimSession, world: KitchenWorld) -> None:
    start_at(session, reaching(world, ("fridge",), lambda pose: WorldState(pose, closed=("fridge",))))
    success, message, document = session.interact(topics.OPEN_SERVICE, True)
    assert (success, message) == (True, "opened fridge") and session.episode.state.is_open("fridge")
    assert document.event == "action" and document.outcome["action"] == Action.OPEN
    success, message, _ = session.interact(topics.OPEN_SERVICE, False)
    assert (success, message) == (True, "closed fridge") and not session.episode.state.is_open("fridge")


def test_toggle_switches_the_nearest_on_and_off(session: SimSession, world: KitchenWorld) -> None:
    start_at(session, reaching(world, ("sink",), WorldState))
    success, message, document = session.interact(topics.TOGGLE_SERVICE, True)
    switched = document.outcome["object"]
    assert success and message == f"switched on {switched}" and session.episode.state.switched_on == (switched,)
    success, message, document = session.interact(topics.TOGGLE_SERVICE, False)
    assert (success, message) == (True, f"switched off {switched}") and session.episode.state.switched_on == ()
    assert document.outcome["action"] == Action.SWITCH_OFF


def test_fill_a_held_cup_at_the_running_sink(session: SimSession, world: KitchenWorld) -> None:
    start_at(session, reaching(world, ("sink",), lambda pose: WorldState(pose, "cup", switched_on=("sink",))))
    success, message, document = session.interact(topics.FILL_SERVICE)
    assert (success, message) == (True, "filled cup at sink") and session.episode.state.contents_of("cup") == "water"
    assert document.outcome["action"] == Action.FILL


def test_pour_from_the_kettle_into_the_nearest_empty_container(session: SimSession, world: KitchenWorld) -> None:
    start_at(session, reaching(world, POUR_TARGETS, lambda pose: WorldState(pose, "kettle")))
    success, message, document = session.interact(topics.POUR_SERVICE)
    target = document.outcome["receptacle"]
    assert target in POUR_TARGETS and (success, message) == (True, f"poured kettle in {target}")
    assert session.episode.state.contents_of(target) == "water"


def test_wash_a_dirty_apple_at_the_running_sink(session: SimSession, world: KitchenWorld) -> None:
    start_at(session, reaching(world, ("sink",),
                               lambda pose: WorldState(pose, "apple", switched_on=("sink",), dirty=("apple",))))
    success, message, _ = session.interact(topics.WASH_SERVICE)
    assert (success, message) == (True, "washed apple at sink") and not session.episode.state.is_dirty("apple")


# --- failure: a reason, and the world as it was --------------------------------------------
@pytest.mark.parametrize(("service", "data", "held", "reason"), [
    (topics.POUR_SERVICE, True, None, "hand empty"),
    (topics.FILL_SERVICE, True, None, "hand empty"),
    (topics.POUR_SERVICE, True, "cup", "the cup is empty"),
    (topics.FILL_SERVICE, True, "bread", "the bread cannot be filled"),
    (topics.WASH_SERVICE, True, "apple", "the sink is off"),
    (topics.TOGGLE_SERVICE, False, None, "is already off"),  # nothing is on
])
def test_a_failed_interaction_says_why_and_changes_nothing(session: SimSession, world: KitchenWorld, service: str,
                                                           data: bool, held: str | None, reason: str) -> None:
    before = start_at(session, reaching(world, ("sink",), lambda pose: WorldState(pose, held)))
    success, message, document = session.interact(service, data)
    assert not success and reason in message
    assert session.episode.state == before and document.state_key == world.state_key(before)
    assert document.outcome["event"] == "failed" and document.episode_step == 1, "still one step of the episode"


def test_open_with_no_openable_in_reach_fails(session: SimSession, world: KitchenWorld) -> None:
    far = next(Pose(*cell, 0) for cell in sorted(world.free_cells())
               if world.distance("fridge", WorldState(Pose(*cell, 0))) > 2 * REACH_DISTANCE)
    before = start_at(session, WorldState(far, closed=("fridge",)))
    success, message, _ = session.interact(topics.OPEN_SERVICE, True)
    assert not success and "within" in message and session.episode.state == before


# --- bad input -------------------------------------------------------------------------------
@pytest.mark.parametrize("action", [10, 11, -1, 2.5, "open", True])
def test_a_command_for_an_unknown_action_names_the_allowed_ones(action: object) -> None:
    with pytest.raises(ValueError, match=r"is not allowed; allowed: 0 forward, .*, 5 open, 6 switch_on, 7 fill, "
                                         r"8 pour, 9 wash$"):
        command_for_action(action)  # type: ignore[arg-type]


def test_an_unknown_service_is_named_with_the_known_ones(session: SimSession) -> None:
    with pytest.raises(ValueError, match="unknown interaction service 'teleport'; known: gripper, open, toggle"):
        session.interact("teleport")
    with pytest.raises(ValueError, match="action 0 is not carried out by a service; services carry out 3 pick, 4 place"):
        service_call(Action.FORWARD)


def test_every_service_action_is_a_command_that_calls_that_service() -> None:
    for action in range(Action.PICK, Action.WASH + 1):
        command = command_for_action(action)
        assert not command.is_motion and service_action(command.service, command.data is not False) == action
    assert {command_for_action(a).service for a in range(Action.OPEN, Action.WASH + 1)} == set(INTERACTIONS)


# --- the node on ROS -------------------------------------------------------------------------
@pytest.mark.ros
def test_the_sim_node_serves_each_interaction_and_publishes_its_step(ros_domain: int) -> None:
    from std_srvs.srv import SetBool, Trigger

    from icl_sim_node.ros.sim_node import SimNode
    from ros_harness import capture_publishers, node_in_process

    with node_in_process(ros_domain, SimNode, "-p", "image_size:=32") as node:
        served = {service.service_name: service.srv_type for service in node.services}
        assert {name: served[f"/{name}"] for name in INTERACTIONS} == {
            "open": SetBool, "toggle": SetBool, "fill": Trigger, "pour": Trigger, "wash": Trigger}
        published = capture_publishers(node)
        session = node.session
        start_at(session, reaching(session.world, ("sink",),
                                   lambda pose: WorldState(pose, "cup", closed=("fridge",), switched_on=("sink",))))
        answers = [node._on_interaction(topics.FILL_SERVICE, Trigger.Request(), Trigger.Response()),
                   node._on_interaction(topics.TOGGLE_SERVICE, SetBool.Request(data=False), SetBool.Response()),
                   node._on_interaction(topics.FILL_SERVICE, Trigger.Request(), Trigger.Response())]
        assert [(a.success, a.message) for a in answers] == [(True, "filled cup at sink"), (True, "switched off sink"),
                                                             (False, "the cup is already full")]
        assert len(published["/camera/image_raw"]) == len(published["/sim/state"]) == 3, "a frame and a document each"


@pytest.mark.ros
def test_interactions_over_dds_answer_and_a_failure_leaves_the_state(ros_domain: int, ros_client) -> None:
    from std_srvs.srv import SetBool, Trigger

    from ros_harness import NodeProcess, connect_sim

    calls = [(topics.FILL_SERVICE, Trigger, Action.FILL), (topics.POUR_SERVICE, Trigger, Action.POUR),
             (topics.WASH_SERVICE, Trigger, Action.WASH), (topics.TOGGLE_SERVICE, SetBool, Action.SWITCH_OFF)]
    with NodeProcess("sim_node", ros_domain, ["--ros-args", "-p", "image_size:=32"]):
        sim = connect_sim(ros_client)
        start = sim.latest()
        for service, service_type, action in calls:  # the start: hand empty, everything off
            client = ros_client.node.create_client(service_type, service)
            request = SetBool.Request(data=False) if service_type is SetBool else Trigger.Request()
            step = sim.latest().step
            answer = ros_client.call(client, request)
            assert not answer.success and answer.message, f"{service} says why it failed"
            ros_client.spin_until(lambda: sim.latest().step > step, 10, f"the state after {service}")
            assert sim.latest().outcome["action"] == action and sim.latest().state_key == start.state_key


@pytest.mark.ros
def test_the_policy_node_sends_each_interaction_as_a_call_of_its_service(ros_domain: int) -> None:
    from unittest import mock

    from std_srvs.srv import SetBool, Trigger

    from icl_policy_node.ros.policy_node import PolicyNode
    from ros_harness import node_in_process

    with node_in_process(ros_domain, PolicyNode) as node:
        clients = {client.srv_name: client.srv_type for client in node.clients}
        assert {name: clients[name] for name in SERVICE_ACTIONS} == {
            "gripper": SetBool, "open": SetBool, "toggle": SetBool, "fill": Trigger, "pour": Trigger, "wash": Trigger}
        node.service_clients = {service: mock.Mock(srv_name=service) for service in SERVICE_ACTIONS}  # ready, recording
        for action in range(Action.PICK, Action.WASH + 1):
            node._send(command_for_action(action))
        sent = {service: [(type(call.args[0]), getattr(call.args[0], "data", None))
                          for call in client.call_async.call_args_list]
                for service, client in node.service_clients.items()}
        bool_request, trigger = SetBool.Request, (Trigger.Request, None)
        assert sent == {"gripper": [(bool_request, True), (bool_request, False)], "open": [(bool_request, True)],
                        "toggle": [(bool_request, True)], "fill": [trigger], "pour": [trigger], "wash": [trigger]}
