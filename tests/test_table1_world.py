"""Table I's interactions in the world: open / close, switch on / off, fill, pour, wash, take out,
their failures (nothing changes), what a shut door hides, the start rule and the oracle on all
eight Table I instructions."""
from __future__ import annotations

import json
from dataclasses import replace
from typing import Iterator

import numpy as np
import pytest

from icl_instruction_node.core.parser import PAPER_PLAN, TABLE_I, parse_instruction
from icl_instruction_node.core.plan import Open, Plan
from icl_sim_node.core.episode import TaskEpisode
from icl_sim_node.core.oracle import shortest_actions
from icl_sim_node.core.tasks import TaskVerifier, failure, start_state
from icl_sim_node.core.world import Action, KitchenWorld, Pose, WorldConfig, WorldState, looks

# Landmarks of the "kitchen" layout (grid cells): along the north wall the sink (x 4..5), the
# cabinet (6..7), the stove with the kettle and the pot (8..10), the coffee machine on the counter
# (13), the fridge (15..16, with the milk carton inside); on the table bread, potato, cup, the
# fruit bowl (with the apple), mug and plate.
AT_SINK = Pose(4, 15, 1)  # sink, countertop and cutting board within reach
AT_STOVE = Pose(9, 15, 1)  # stove, pot and kettle within reach
AT_CABINET = Pose(6, 15, 1)  # cabinet (nearest) and sink within reach
BESIDE_FRIDGE = Pose(14, 15, 0)  # only the fridge within reach
FACING_FRIDGE = Pose(15, 13, 1)  # fridge, the milk carton inside it, the coffee machine
SOUTH_OF_TABLE = Pose(10, 9, 1)  # cup, potato, plate: no sink, nothing that opens or switches
BETWEEN_MUG_AND_CUP = Pose(9, 12, 3)  # mug (0.35 m) and cup (0.56 m) within reach

PLANS: dict[int, Plan] = {number: parse_instruction(text) for number, text in enumerate(TABLE_I, 1)}


@pytest.fixture(scope="module")
def world() -> Iterator[KitchenWorld]:
    with KitchenWorld(WorldConfig(layout="kitchen", image_size=32)) as kitchen:
        yield kitchen


def failed(world: KitchenWorld, state: WorldState, action: int) -> str:
    """The reason ``action`` fails in ``state``; the test fails if it succeeds or changes the state."""
    after, outcome = world.transition(state, action)
    assert outcome.event == "failed" and after == state, outcome
    return outcome.reason


# --- open / close, switch on / off -----------------------------------------------------------
def test_open_and_close_act_on_the_nearest_openable_in_the_other_state(world: KitchenWorld) -> None:
    shut = WorldState(AT_CABINET, closed=("cabinet", "fridge"))
    opened, outcome = world.transition(shut, Action.OPEN)
    assert (outcome.event, outcome.object) == ("opened", "cabinet") and opened == replace(shut, closed=("fridge",))
    assert failed(world, opened, Action.OPEN) == "the cabinet is already open"
    closed, outcome = world.transition(opened, Action.CLOSE)
    assert (outcome.event, outcome.object, closed) == ("closed", "cabinet", shut)
    assert failed(world, shut, Action.CLOSE) == "the cabinet is already closed"


def test_switch_on_and_off_act_on_the_nearest_toggleable(world: KitchenWorld) -> None:
    off = WorldState(AT_STOVE)
    on, outcome = world.transition(off, Action.SWITCH_ON)
    assert (outcome.event, outcome.object, on.switched_on) == ("switched_on", "stove", ("stove",))
    assert failed(world, on, Action.SWITCH_ON) == "the stove is already on"
    back, outcome = world.transition(on, Action.SWITCH_OFF)
    assert (outcome.event, back) == ("switched_off", off)
    assert failed(world, off, Action.SWITCH_OFF) == "the stove is already off"


@pytest.mark.parametrize("action, kind", [(Action.OPEN, "opens (fridge, cabinet)"), (Action.CLOSE, "closes (fridge, cabinet)"),
                                          (Action.SWITCH_ON, "switches on (stove, sink, coffee machine)"),
                                          (Action.SWITCH_OFF, "switches off (stove, sink, coffee machine)")])
def test_opening_or_switching_with_nothing_of_the_kind_in_reach_fails(world: KitchenWorld, action: int, kind: str) -> None:
    state = WorldState(SOUTH_OF_TABLE, closed=("fridge",), switched_on=("stove",))
    assert failed(world, state, action) == f"nothing that {kind} visible within 1.0 m"


# --- fill, pour, wash ------------------------------------------------------------------------
def test_fill_the_held_cup_at_the_running_sink(world: KitchenWorld) -> None:
    state = WorldState(AT_SINK, "cup", switched_on=("sink",))
    filled, outcome = world.transition(state, Action.FILL)
    assert (outcome.event, outcome.object, outcome.receptacle) == ("filled", "cup", "sink")
    assert filled == replace(state, contents=(("cup", "water"),)) and filled.contents_of("cup") == "water"


@pytest.mark.parametrize("state, reason", [
    (WorldState(AT_SINK, None, switched_on=("sink",)), "hand empty"),
    (WorldState(AT_SINK, "bread", switched_on=("sink",)), "the bread cannot be filled"),
    (WorldState(AT_SINK, "cup", switched_on=("sink",), contents=(("cup", "milk"),)), "the cup is already full"),
    (WorldState(AT_SINK, "cup"), "the sink is off"),
    (WorldState(SOUTH_OF_TABLE, "cup", switched_on=("sink",)), "no sink within reach"),
])
def test_fill_failures_change_nothing(world: KitchenWorld, state: WorldState, reason: str) -> None:
    assert failed(world, state, Action.FILL) == reason


def test_pour_goes_into_the_nearest_empty_container_and_a_source_never_runs_out(world: KitchenWorld) -> None:
    state = WorldState(BETWEEN_MUG_AND_CUP, "kettle")
    state, outcome = world.transition(state, Action.POUR)
    assert (outcome.event, outcome.object, outcome.receptacle) == ("poured", "kettle", "mug")
    state, outcome = world.transition(state, Action.POUR)
    assert outcome.receptacle == "cup" and state.contents == (("cup", "water"), ("mug", "water"))
    assert failed(world, state, Action.POUR) == "the mug is full"


def test_a_filled_container_pours_what_it_holds_and_is_empty_after(world: KitchenWorld) -> None:
    state = WorldState(AT_STOVE, "cup", contents=(("cup", "milk"),))
    poured, outcome = world.transition(state, Action.POUR)
    assert (outcome.event, outcome.receptacle) == ("poured", "pot") and poured.contents == (("pot", "milk"),)
    assert failed(world, poured, Action.POUR) == "the cup is empty"


@pytest.mark.parametrize("state, reason", [
    (WorldState(AT_STOVE), "hand empty"),
    (WorldState(AT_STOVE, "bread"), "the bread does not pour"),
    (WorldState(AT_STOVE, "cup"), "the cup is empty"),
    (WorldState(BESIDE_FRIDGE, "kettle"), "no container within reach"),
    (WorldState(AT_STOVE, "kettle", contents=(("pot", "water"),)), "the pot is full"),
])
def test_pour_failures_change_nothing(world: KitchenWorld, state: WorldState, reason: str) -> None:
    assert failed(world, state, Action.POUR) == reason


def test_wash_cleans_the_held_object_at_the_running_sink(world: KitchenWorld) -> None:
    state = WorldState(AT_SINK, "apple", switched_on=("sink",), dirty=("apple", "potato"))
    washed, outcome = world.transition(state, Action.WASH)
    assert (outcome.event, outcome.object, outcome.receptacle) == ("washed", "apple", "sink")
    assert washed == replace(state, dirty=("potato",))
    again, outcome = world.transition(washed, Action.WASH)  # washing a clean object changes nothing
    assert outcome.event == "washed" and again == washed


@pytest.mark.parametrize("state, reason", [
    (WorldState(AT_SINK, None, switched_on=("sink",), dirty=("apple",)), "hand empty"),
    (WorldState(AT_SINK, "bread", switched_on=("sink",)), "the bread cannot be washed"),
    (WorldState(AT_SINK, "apple", dirty=("apple",)), "the sink is off"),
    (WorldState(SOUTH_OF_TABLE, "apple", switched_on=("sink",), dirty=("apple",)), "no sink within reach"),
])
def test_wash_failures_change_nothing(world: KitchenWorld, state: WorldState, reason: str) -> None:
    assert failed(world, state, Action.WASH) == reason


# --- doors: what is inside, taking out, placing in -------------------------------------------
def test_a_shut_fridge_hides_what_is_inside_so_it_cannot_be_taken_out(world: KitchenWorld) -> None:
    opened, shut = WorldState(FACING_FRIDGE), WorldState(FACING_FRIDGE, closed=("fridge",))
    assert "milk carton" in world.visible(opened) and world.in_reach("milk carton", opened)
    assert "milk carton" not in world.visible(shut) and "fridge" in world.visible(shut)
    assert "no pickable object" in failed(world, shut, Action.PICK)
    taken, outcome = world.transition(opened, Action.PICK)
    assert (outcome.event, outcome.object, taken.held) == ("picked", "milk carton", "milk carton")
    assert not np.array_equal(world.render_state(opened), world.render_state(shut))  # the door is drawn


def test_placing_into_a_shut_fridge_fails_and_into_an_open_one_works(world: KitchenWorld) -> None:
    assert failed(world, WorldState(BESIDE_FRIDGE, "bread", closed=("fridge",)), Action.PLACE) == "the fridge is closed"
    placed, outcome = world.transition(WorldState(BESIDE_FRIDGE, "bread"), Action.PLACE)
    assert (outcome.receptacle, outcome.relation, placed.placed) == ("fridge", "in", (("bread", "fridge"),))


def test_items_start_in_their_containers_and_keep_their_slot(world: KitchenWorld) -> None:
    homes = world.item_positions(WorldState(FACING_FRIDGE))
    (x0, y0, x1, y1), = world.layout.furniture["fridge"]
    x, y, _ = homes["milk carton"]
    assert x0 * 0.25 <= x <= (x1 + 1) * 0.25 and y0 * 0.25 <= y <= (y1 + 1) * 0.25
    with_bread = world.item_positions(WorldState(FACING_FRIDGE, placed=(("bread", "fridge"),)))
    assert with_bread["milk carton"] == homes["milk carton"] != with_bread["bread"]


# --- looks, keys, ground truth, checks --------------------------------------------------------
FULL = WorldState(AT_SINK, "cup", (("bread", "fridge"),), closed=("cabinet",), switched_on=("sink", "stove"),
                  contents=(("bowl", "cereal"),), dirty=("apple", "cup"))


def test_looks_tag_each_object_state() -> None:
    assert looks(FULL) == {"cabinet": {"closed"}, "sink": {"on"}, "stove": {"on"}, "bowl": {"cereal"},
                           "apple": {"dirty"}, "cup": {"dirty"}}
    assert looks(WorldState(AT_SINK)) == {}


def test_state_keys_carry_the_object_states_and_old_keys_still_read(world: KitchenWorld) -> None:
    key = world.state_key(FULL)
    assert key[6:] == (("cabinet",), ("sink", "stove"), (("bowl", "cereal"),), ("apple", "cup"))
    assert world.state_from_key(json.loads(json.dumps(key))) == FULL
    assert world.state_from_key(["kitchen", 8, 9, 2, "bread", []]) == WorldState(Pose(8, 9, 2), "bread")
    with pytest.raises(ValueError, match=r"malformed state key .*7 fields; expected \(layout, .*, dirty\) or its first 6"):
        world.state_from_key(key[:7])
    with pytest.raises(ValueError, match="'fridge' is not a list of names"):
        world.state_from_key((*key[:6], "fridge", (), (), ()))
    with pytest.raises(ValueError, match="closed names 'table'"):
        world.state_from_key((*key[:6], ("table",), (), (), ()))


def test_ground_truth_reports_the_object_states(world: KitchenWorld) -> None:
    truth = json.loads(json.dumps(world.ground_truth(FULL)))
    assert (truth["closed"], truth["switched_on"], truth["dirty"]) == (["cabinet"], ["sink", "stove"], ["apple", "cup"])
    assert truth["contents"] == [{"container": "bowl", "substance": "cereal"}]


@pytest.mark.parametrize("fields, message", [
    ({"closed": ("table",)}, "closed names 'table', which it cannot hold; allowed: fridge, cabinet"),
    ({"closed": ("fridge", "cabinet")}, r"closed \('fridge', 'cabinet'\) must be sorted, each name once"),
    ({"switched_on": ("fridge",)}, "switched_on names 'fridge'"),
    ({"contents": (("bread", "water"),)}, "contents names 'bread'"),
    ({"contents": (("cup", "juice"),)}, "contents name unknown substance\\(s\\) 'juice'; supported: water, cereal, milk"),
    ({"contents": (("cup", "milk"), ("cup", "water"))}, "must be sorted, each name once"),
    ({"dirty": ("bread",)}, "dirty names 'bread'"),
])
def test_bad_object_states_are_errors_naming_them(world: KitchenWorld, fields: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        world.set_state(WorldState(AT_SINK, **fields))


def test_an_object_state_of_something_the_layout_lacks_is_an_error() -> None:
    with KitchenWorld(WorldConfig(layout="tiny", image_size=32)) as tiny:
        with pytest.raises(ValueError, match="unknown object 'cabinet' in layout 'tiny'"):
            tiny.set_state(WorldState(tiny.free_poses()[0], closed=("cabinet",)))


# --- plans: start rule, failure rule, the oracle ----------------------------------------------
def test_a_plan_starts_with_what_it_opens_shut_and_what_it_washes_dirty() -> None:
    assert start_state(PLANS[5], AT_SINK) == WorldState(AT_SINK, closed=("fridge",))
    assert start_state(PLANS[7], AT_SINK) == WorldState(AT_SINK, dirty=("apple",))
    assert start_state(PAPER_PLAN, AT_SINK) == start_state(None, AT_SINK) == WorldState(AT_SINK)


def test_pouring_into_a_target_the_plan_does_not_pour_into_fails_it(world: KitchenWorld) -> None:
    _, wrong = world.transition(WorldState(BETWEEN_MUG_AND_CUP, "kettle"), Action.POUR)
    assert failure(PLANS[3], wrong) == "poured into 'mug'; the plan pours into pot"
    _, right = world.transition(WorldState(AT_STOVE, "kettle"), Action.POUR)
    assert right.receptacle == "pot" and failure(PLANS[3], right) is None
    for state, action in ((WorldState(BESIDE_FRIDGE), Action.CLOSE), (WorldState(AT_STOVE), Action.SWITCH_ON)):
        assert failure(PAPER_PLAN, world.transition(state, action)[1]) is None  # open, switch never fail a plan


@pytest.mark.parametrize("number", sorted(PLANS))
def test_the_oracle_solves_each_table_i_instruction_in_the_kitchen(world: KitchenWorld, number: int) -> None:
    plan = PLANS[number]
    start = start_state(plan, world.free_poses()[len(world.free_poses()) // 2])
    world.set_state(start)
    actions = shortest_actions(world, plan)
    assert actions is not None and 0 < len(actions) < 40, f"#{number} {plan.text!r}: {actions}"
    assert all(0 <= action < plan.n_actions for action in actions)
    world.set_state(start)
    verifier = TaskVerifier(plan)
    verifier.reset(world)
    events = [verifier.update(world, world.step(action)) for action in actions]
    assert not any(event.done for event in events[:-1]) and events[-1].success


def test_an_episode_of_a_plan_starts_in_its_start_state(world: KitchenWorld) -> None:
    """(After the oracle tests: its oracle reuses their visibility measurements.)"""
    episode = TaskEpisode(world)
    episode.reset(Plan.of([Open("fridge")]), start=BESIDE_FRIDGE)
    assert episode.state == world.state == WorldState(BESIDE_FRIDGE, closed=("fridge",))
    assert episode.shortest == 1 and episode.step(Action.OPEN).event.success


def test_placing_into_a_receptacle_that_cannot_hold_the_object_fails(world: KitchenWorld) -> None:
    beside_fruit_bowl = Pose(5, 9, 0)  # the fruit bowl is the nearest receptacle in reach
    assert failed(world, WorldState(beside_fruit_bowl, "bread"), Action.PLACE) == "the fruit bowl cannot hold the bread"
    placed, outcome = world.transition(WorldState(beside_fruit_bowl, "potato"), Action.PLACE)
    assert (outcome.event, placed.receptacle_of("potato")) == ("placed", "fruit bowl")
