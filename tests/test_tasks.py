"""Task verifier and reward on the kitchen world: subtask checks, failure, scalings, shaping, plan helpers."""
from __future__ import annotations

from typing import Iterator

import pytest

from icl_instruction_node.core.parser import PAPER_PLAN, parse_instruction
from icl_instruction_node.core.plan import Find, Goto, InstructionError, Pick, Place, Plan
from icl_sim_node.core.tasks import RewardConfig, TaskVerifier, check_plan
from icl_sim_node.core.world import Action, KitchenWorld, Pose, WorldConfig, WorldState

BELOW_BREAD, ABOVE_APPLE, FACING_FRIDGE = Pose(8, 9, 1), Pose(8, 12, 3), Pose(15, 13, 1)
FRIDGE_FAR = Pose(13, 9, 1)  # fridge in view, but more than 1 m away


@pytest.fixture(scope="module")
def world() -> Iterator[KitchenWorld]:
    with KitchenWorld(WorldConfig(layout="kitchen", image_size=32)) as kitchen:
        yield kitchen


def verifier_at(world: KitchenWorld, plan: Plan, pose: Pose, reward: RewardConfig | None = None) -> TaskVerifier:
    world.reset(start_pose=pose)
    verifier = TaskVerifier(plan, reward)
    verifier.reset(world)
    return verifier


def test_action_count_grows_with_the_stage() -> None:
    assert [PAPER_PLAN.stage(k).n_actions for k in range(4)] == [3, 4, 4, 5]
    assert parse_instruction("go to the fridge").n_actions == 3


def test_paper_plan_is_the_parsers_plan_of_table_ii() -> None:
    assert [s.verb for s in PAPER_PLAN.subtasks] == ["find", "pick", "goto", "place"]
    assert PAPER_PLAN.stages[1] == "find the bread, take it"


def test_retarget_replaces_the_first_named_object_everywhere() -> None:
    vase = PAPER_PLAN.retarget("vase")
    assert vase.text == vase.model_text == "find the vase, take it, go to the fridge, and place the vase inside"
    assert vase.stages[0] == "find the vase"
    assert vase.subtasks == (Find("vase"), Pick("vase"), Goto("fridge"), Place("vase", "fridge", "in"))
    assert PAPER_PLAN.retarget("bread") is PAPER_PLAN
    with pytest.raises(InstructionError, match="unsupported object 'table' for 'pick'"):
        PAPER_PLAN.retarget("table")


def test_find_completes_when_the_object_comes_into_view(world: KitchenWorld) -> None:
    verifier = verifier_at(world, PAPER_PLAN.stage(0), Pose(8, 9, 3))
    event = verifier.update(world, world.step(Action.RIGHT))
    assert event.reward == pytest.approx(-0.05) and event.completed == () and not event.done
    event = verifier.update(world, world.step(Action.RIGHT))
    assert world.state.pose == BELOW_BREAD
    assert event.completed == (0,) and event.success and event.reward == pytest.approx(5 - 0.05)


def test_goto_needs_the_target_within_reach_not_only_in_view(world: KitchenWorld) -> None:
    goto = Goto("fridge")
    far, near = WorldState(FRIDGE_FAR), WorldState(FACING_FRIDGE)
    assert "fridge" in world.visible(far) and world.distance("fridge", far) > 1.0
    assert not goto.verify(world, far)
    assert goto.verify(world, near)
    assert Find("fridge").verify(world, far)


def test_subtask_checks_on_the_world(world: KitchenWorld) -> None:
    below_bread, holding = WorldState(BELOW_BREAD), WorldState(FACING_FRIDGE, "bread")
    assert "bread" in world.visible(below_bread) and "bread" not in world.visible(WorldState(FACING_FRIDGE))
    assert Find("bread").verify(world, below_bread) and Find("bread").verify(world, holding)
    assert not Pick("bread").verify(world, below_bread) and Pick("bread").verify(world, holding)
    assert Goto("bread").verify(world, holding)
    world.set_state(holding)
    placed = world.step(Action.PLACE)
    assert placed.event == "placed" and Place("bread", "fridge", "in").verify(world, world.state)
    assert not Place("bread", "table", "on").verify(world, world.state)


def test_paper_plan_rewards_only_the_last_subtask_when_neutral(world: KitchenWorld) -> None:
    verifier = verifier_at(world, PAPER_PLAN, BELOW_BREAD)
    world.set_state(WorldState(Pose(8, 9, 2)))
    rewards = [verifier.update(world, world.step(a)).reward for a in (Action.RIGHT, Action.PICK)]
    assert rewards == pytest.approx([-0.05, -0.05]) and verifier.subtask_index == 2
    world.set_state(WorldState(Pose(15, 12, 1), "bread"))
    event = verifier.update(world, world.step(Action.FORWARD))
    assert event.completed == (2,) and event.reward == pytest.approx(-0.05)
    event = verifier.update(world, world.step(Action.PLACE))
    assert event.completed == (3,) and event.success and event.reward == pytest.approx(20 - 0.05)


@pytest.mark.parametrize("scaling, shaping, expected", [
    ("incremental", "neutral", [-0.05, 10 - 0.05]),
    ("incremental", "positive", [5 - 0.05, 10 - 0.05]),
    ("norm", "neutral", [-0.05 / 20, (10 - 0.05) / 20]),
    ("norm", "positive", [(5 - 0.05) / 20, (10 - 0.05) / 20]),
    ("div10", "positive", [(5 - 0.05) / 10, (10 - 0.05) / 10]),
])
def test_reward_scaling_and_shaping(world: KitchenWorld, scaling: str, shaping: str, expected: list[float]) -> None:
    verifier = verifier_at(world, PAPER_PLAN.stage(1), Pose(8, 9, 2), RewardConfig(scaling=scaling, shaping=shaping))
    rewards = [verifier.update(world, world.step(a)).reward for a in (Action.RIGHT, Action.PICK)]
    assert rewards == pytest.approx(expected)
    assert verifier.done


def test_picking_the_wrong_object_fails_the_episode(world: KitchenWorld) -> None:
    verifier = verifier_at(world, PAPER_PLAN.stage(1), ABOVE_APPLE)
    event = verifier.update(world, world.step(Action.PICK))
    assert event.failed and not event.success and event.reward == pytest.approx(-0.05)
    assert "picked up 'apple'; the plan picks bread" in event.reason
    with pytest.raises(RuntimeError, match="episode is over"):
        verifier.update(world, world.step(Action.LEFT))


def test_placing_on_the_wrong_receptacle_fails_the_episode(world: KitchenWorld) -> None:
    verifier = verifier_at(world, PAPER_PLAN, Pose(6, 7, 1))  # the bread and the table's top in reach
    verifier.update(world, world.step(Action.PICK))
    event = verifier.update(world, world.step(Action.PLACE))
    assert event.failed and "placed 'bread' on 'table'; the plan places bread on fridge" in event.reason


def test_holding_the_target_counts_as_having_found_it(world: KitchenWorld) -> None:
    verifier = verifier_at(world, PAPER_PLAN.stage(1), BELOW_BREAD)
    event = verifier.update(world, world.step(Action.PICK))
    assert event.completed == (0, 1) and event.success


def test_plan_errors_name_the_bad_part(world: KitchenWorld) -> None:
    with pytest.raises(InstructionError, match="unsupported verb 'slice'"):
        Plan.from_dict({"text": "slice the bread", "stages": ["slice the bread"],
                        "subtasks": [{"verb": "slice", "object": "bread"}]})
    with KitchenWorld(WorldConfig(layout="tiny", image_size=32)) as tiny:
        with pytest.raises(ValueError, match="unknown object 'kettle' in layout 'tiny'"):
            check_plan(tiny, parse_instruction("find the kettle"))
    too_long = Plan("x", PAPER_PLAN.subtasks + (Find("vase"),))
    with pytest.raises(InstructionError, match="5 subtasks but the reward config has 4 stage rewards"):
        TaskVerifier(too_long)


@pytest.mark.parametrize("field, value, allowed", [("scaling", "log", "incremental, norm, div10"),
                                                    ("shaping", "dense", "neutral, positive")])
def test_bad_reward_config_is_an_error(field: str, value: str, allowed: str) -> None:
    with pytest.raises(ValueError, match=f"unknown reward {field} '{value}'; supported: {allowed}"):
        RewardConfig(**{field: value})
