"""The sim's typed messages without ROS: ``SimState`` (``/sim/state``), ``TaskRequest`` and ``FramePairing``."""
from __future__ import annotations

import json
from typing import Any

import pytest

from icl_instruction_node.core.parser import PAPER_PLAN
from icl_instruction_node.core.plan import Find, InstructionError, Pick, Plan
from icl_sim_node.core.rewards import RewardConfig
from icl_sim_node.core.sim_session import SimSession
from icl_sim_node.core.sim_state import FramePairing, SimState, SimStateError, TaskRequest, TaskStatus
from icl_sim_node.core.world import KitchenWorld, WorldConfig

PLAN = Plan("find the bread, take it", (Find("bread"), Pick("bread")))
STATE = SimState(step=7, event="action", episode=2, episode_step=3, stamp=(12, 345), reward=4.95,
                 ground_truth={"layout": "kitchen", "pose": {"x": 1, "y": 2, "heading": 3}},
                 state_key=("kitchen", 1, 2, 3, None, (("bread", "fridge"),)),
                 outcome={"action": 0, "event": "moved"},
                 task=TaskStatus(PLAN, -1, 1, (0,), reason=None))


def _document(**changes: Any) -> str:
    """STATE's JSON with some fields replaced."""
    return json.dumps({**STATE.to_dict(), **changes})


# --- SimState -------------------------------------------------------------------------------
def test_sim_state_round_trips_through_json() -> None:
    back = SimState.from_json(STATE.to_json())
    assert back == STATE and back.task.plan == PLAN and back.task.plan.subtasks == PLAN.subtasks
    assert back.has_frame and not SimState(8, "plan", 2).has_frame
    assert json.loads(STATE.to_json())["task"]["done"] is False


def test_documents_of_a_session_round_trip_and_name_their_frame() -> None:
    with KitchenWorld(WorldConfig(layout="kitchen", image_size=32)) as world:
        session = SimSession(world)
        documents = [session.reset(seed=1, stamp=(1, 0)), session.act(0, stamp=(2, 5))[1],
                     session.set_plan(PLAN.to_json(), stamp=(3, 0)), session.act(1, stamp=(4, 0))[1],
                     session.set_plan("{not json")]
    assert [SimState.from_json(d.to_json()) for d in documents] == documents
    assert [d.event for d in documents] == ["reset", "action", "plan", "action", "plan_error"]
    assert [d.stamp for d in documents] == [(1, 0), (2, 5), (2, 5), (4, 0), (4, 0)], "a plan names the frame shown"
    assert documents[3].task is not None and documents[3].task.plan == PLAN and documents[4].task is None


@pytest.mark.parametrize(("text", "named"), [
    ("[1, 2]", "must be a JSON object"),
    ('"reset"', "must be a JSON object"),
    (_document(event="teleport"), "'event'"),
    (_document(step="Infinity").replace('"Infinity"', "Infinity"), "'step'"),
    (_document(step="1e400").replace('"1e400"', "1e400"), "'step'"),
    (_document(step=10**30), "'step'"),
    (_document(step=0), "'step'"),
    (_document(step=True), "'step'"),
    (_document(episode=-1), "'episode'"),
    (_document(reward="NaN").replace('"NaN"', "NaN"), "'reward'"),
    (_document(task={**STATE.task.to_dict(), "completed": ["Infinity"]}).replace('"Infinity"', "Infinity"),
     "'task.completed'"),
    (_document(task={**STATE.task.to_dict(), "completed": [2]}), "'task.completed'"),
    (_document(task={**STATE.task.to_dict(), "plan": "find the bread"}), "'task.plan'"),
    (_document(task={**STATE.task.to_dict(), "plan": {"text": "x", "subtasks": [{"verb": "slice"}]}}), "'task.plan'"),
    (_document(task={**STATE.task.to_dict(), "success": "yes"}), "'task.success'"),
    (_document(task=[]), "'task'"),
    (_document(stamp=[1]), "'stamp'"),
    (_document(stamp=[-1, 0]), "'stamp'"),
    (_document(stamp=[1.5, 0]), "'stamp'"),
    (_document(stamp="12:345"), "'stamp'"),
    (_document(state_key={"x": 1}), "'state_key'"),
    (_document(ground_truth=[1]), "'ground_truth'"),
])
def test_a_bad_document_is_a_sim_state_error_naming_the_field(text: str, named: str) -> None:
    with pytest.raises(SimStateError, match=named):
        SimState.from_json(text)


@pytest.mark.parametrize(("text", "named"), [
    ("[" * 100_000, "nested too deeply"),
    ('{"step": ' * 100_000, "nested too deeply"),
    (_document(state_key=[]).replace('"state_key": []', '"state_key": ' + "[" * 50_000 + "]" * 50_000),
     "nested too deeply"),
    ('{"step": ' + "9" * 5000 + "}", "not valid JSON"),  # more digits than int() converts
    ("{not json", "not valid JSON"),
    (None, "must be JSON text"),
])
def test_unparseable_documents_are_sim_state_errors(text: Any, named: str) -> None:
    with pytest.raises(SimStateError, match=named):
        SimState.from_json(text)


# --- TaskRequest ----------------------------------------------------------------------------
def test_task_request_round_trips_with_and_without_reward() -> None:
    plain = TaskRequest.from_json(PAPER_PLAN.to_json())
    assert plain == TaskRequest(PAPER_PLAN) and plain.reward is None
    reward = RewardConfig(step_penalty=-0.1, shaping="positive", scaling="div10")
    request = TaskRequest(PAPER_PLAN, reward)
    assert TaskRequest.from_json(request.to_json()) == request
    assert Plan.from_json(request.to_json()) == PAPER_PLAN, "a plan reader still reads the plan"


@pytest.mark.parametrize("reward", [{"scaling": "cubic"}, {"step_penalty": "a lot"}, {"bonus": 1.0}, [1, 2]])
def test_a_bad_reward_in_a_task_request_is_a_sim_state_error(reward: Any) -> None:
    with pytest.raises(SimStateError, match="'reward'"):
        TaskRequest.from_json(json.dumps({**PLAN.to_dict(), "reward": reward}))


@pytest.mark.parametrize(("text", "named"), [
    (" " * 40_000 + PAPER_PLAN.to_json(), "plan JSON too long: 40"),  # the plan's bounds hold for a request
    ("[" * 100_000, "plan JSON too long"),
    ("[" * 20_000, "plan JSON is nested too deeply"),
    ('{"text": "x", "subtasks": [], "reward": ' + "9" * 5000 + "}", "plan is not valid JSON"),
    (None, "a plan must be JSON text, got NoneType"),
])
def test_a_task_request_is_refused_as_a_plan_would_be(text: Any, named: str) -> None:
    with pytest.raises(InstructionError, match=named):
        TaskRequest.from_json(text)
    with pytest.raises(InstructionError, match=named):
        Plan.from_json(text)


def test_the_sim_pays_with_the_reward_config_of_the_request() -> None:
    """What the ROS trainer relies on: its config comes with the plan, so the sim's rewards are its own."""
    trainer_reward = RewardConfig(step_penalty=-0.2, shaping="positive", scaling="div10")
    with KitchenWorld(WorldConfig(layout="kitchen", image_size=32)) as world:
        session = SimSession(world, reward=RewardConfig())  # the sim's own config differs
        session.set_plan(TaskRequest(PLAN, trainer_reward).to_json())
        session.reset(seed=0)
        actions = session.episode.oracle_actions()
        assert actions
        rewards = [session.act(action)[1].reward for action in actions]
    step = trainer_reward.scaled_step_penalty
    assert rewards[-1] == pytest.approx(step + 10.0 / 10), "the last subtask pays on the last step"
    assert sum(rewards) == pytest.approx(len(actions) * step + (5.0 + 10.0) / 10), "positive shaping: both pay"


# --- FramePairing ---------------------------------------------------------------------------
def _view(step: int, event: str = "action", stamp: tuple[int, int] | None = None) -> SimState:
    return SimState(step, event, 1, stamp=stamp if stamp is not None else (step, 0))


def test_frame_then_state_and_state_then_frame_each_pair_once() -> None:
    pairing: FramePairing[str] = FramePairing()
    assert pairing.add_frame((1, 0), "frame 1") is None
    assert pairing.add_state(_view(1, "reset")) == ("frame 1", _view(1, "reset"))
    assert pairing.add_state(_view(2)) is None
    assert pairing.add_frame((2, 0), "frame 2") == ("frame 2", _view(2))
    assert pairing.add_frame((2, 0), "frame 2") is None and pairing.add_state(_view(2)) is None, "paired once"


def test_a_duplicate_document_and_a_plan_document_never_pair() -> None:
    pairing: FramePairing[str] = FramePairing()
    pairing.add_frame((1, 0), "frame 1")
    assert pairing.add_state(_view(1)) is not None
    assert pairing.add_state(_view(1)) is None, "a latched document delivered again"
    assert pairing.add_state(_view(2, "plan", stamp=(1, 0))) is None, "a plan moves nothing: no frame of its own"
    pairing.add_frame((1, 0), "frame 1 again")
    assert pairing.add_state(_view(3, "plan_error", stamp=(1, 0))) is None


def test_pairing_keeps_at_most_capacity_unpaired_frames_and_documents() -> None:
    pairing: FramePairing[int] = FramePairing(capacity=4)
    for step in range(1, 101):
        pairing.add_frame((1000 + step, 0), step)  # frames no document names
        pairing.add_state(_view(step, stamp=(2000 + step, 0)))  # documents whose frame never came
    assert len(pairing._frames) == 4 and len(pairing._states) == 4
    assert pairing.add_frame((2100, 0), 100) == (100, _view(100, stamp=(2100, 0))), "the newest are kept"


def test_after_a_sim_restart_forget_lets_its_first_view_pair() -> None:
    pairing: FramePairing[str] = FramePairing()
    pairing.add_frame((5, 0), "old frame")
    pairing.add_state(_view(500, stamp=(5, 0)))
    pairing.add_frame((9, 0), "first frame of the new sim")  # the sim publishes the frame first ...
    restarted = _view(1, "reset", stamp=(9, 0))
    assert pairing.add_state(restarted) is None, "step 1 after 500: ignored until the listener forgets"
    pairing.forget()  # ... the listener sees the step counter go back and forgets
    assert pairing.add_state(restarted) == ("first frame of the new sim", restarted)
    pairing.add_state(_view(2, stamp=(10, 0)))
    assert pairing.add_frame((10, 0), "second") == ("second", _view(2, stamp=(10, 0)))
