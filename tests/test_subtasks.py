"""Subtasks as objects and plans built from them: verify, surface, actions, retarget, JSON, equality, caps."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import pytest

from icl_instruction_node.core.parser import PAPER_INSTRUCTION, PAPER_PLAN, parse_instruction
from icl_instruction_node.core.plan import (
    MAX_JSON_LENGTH,
    MAX_SUBTASKS,
    MAX_TEXT_LENGTH,
    SUBTASK_TYPES,
    Fill,
    Find,
    Goto,
    InstructionError,
    Open,
    Pick,
    Place,
    Plan,
    Pour,
    Subtask,
    SwitchOn,
    TakeOut,
    Wash,
)

TABLE_II = (
    "find the bread",
    "find the bread, take it",
    "find the bread, take it, go to the fridge",
    "find the bread, take it, go to the fridge, and place the bread inside",
)
PAPER_SUBTASKS = (Find("bread"), Pick("bread"), Goto("fridge"), Place("bread", "fridge", "in"))
#: One of each Table I verb.
TABLE_I_SUBTASKS = (Open("fridge"), SwitchOn("stove"), Fill("cup"), Pour("kettle", "pot"), Wash("apple"),
                    TakeOut("milk carton", "fridge"), Place("mug", "coffee machine", "under"))


@dataclass(frozen=True)
class FakeState:
    """A world state as the subtasks read it (the instruction package knows no sim)."""

    held: str | None = None
    placed: dict[str, str] = field(default_factory=dict)
    opened: frozenset[str] = frozenset()
    switched_on: frozenset[str] = frozenset()
    contents: dict[str, str] = field(default_factory=dict)
    dirty: frozenset[str] = frozenset()

    def receptacle_of(self, item: str) -> str | None:
        return self.placed.get(item)

    def is_open(self, name: str) -> bool:
        return name in self.opened

    def is_on(self, name: str) -> bool:
        return name in self.switched_on

    def contents_of(self, container: str) -> str | None:
        return self.contents.get(container)

    def is_dirty(self, name: str) -> bool:
        return name in self.dirty


@dataclass(frozen=True)
class FakeWorld:
    """A world that sees ``seen`` and reaches ``near`` whatever the state."""

    seen: frozenset[str] = frozenset()
    near: frozenset[str] = frozenset()

    def visible(self, state: Any) -> dict[str, Any]:
        return {name: object() for name in self.seen}

    def in_reach(self, name: str, state: Any) -> bool:
        return name in self.near


def test_find_needs_the_object_in_view_or_in_hand() -> None:
    find = Find("bread")
    assert not find.verify(FakeWorld(), FakeState())
    assert find.verify(FakeWorld(seen=frozenset({"bread"})), FakeState())
    assert find.verify(FakeWorld(), FakeState(held="bread"))


def test_goto_needs_the_object_in_view_and_in_reach_or_in_hand() -> None:
    goto = Goto("fridge")
    assert not goto.verify(FakeWorld(seen=frozenset({"fridge"})), FakeState())
    assert not goto.verify(FakeWorld(near=frozenset({"fridge"})), FakeState())
    assert goto.verify(FakeWorld(seen=frozenset({"fridge"}), near=frozenset({"fridge"})), FakeState())
    assert Goto("bread").verify(FakeWorld(), FakeState(held="bread"))


def test_pick_needs_the_object_in_hand_and_place_on_the_receptacle() -> None:
    everything = FakeWorld(seen=frozenset({"bread", "fridge"}), near=frozenset({"bread", "fridge"}))
    assert Pick("bread").verify(FakeWorld(), FakeState(held="bread"))
    assert not Pick("bread").verify(everything, FakeState(held="apple"))
    place = Place("bread", "fridge", "in")
    assert place.verify(FakeWorld(), FakeState(placed={"bread": "fridge"}))
    assert not place.verify(everything, FakeState(placed={"bread": "table"}))
    assert not place.verify(everything, FakeState(held="bread"))


def test_each_verb_needs_its_actions_beyond_motion() -> None:
    assert (Find("bread").actions, Goto("fridge").actions) == (frozenset(), frozenset())
    assert (Pick("bread").actions, Place("bread", "fridge", "in").actions) == ({3}, {3, 4})  # a place may pick
    assert [PAPER_PLAN.stage(k).n_actions for k in range(4)] == [3, 4, 4, 5]


def test_surfaces_follow_the_previous_subtask() -> None:
    assert Find("bread").surface(None) == "find the bread"
    assert Goto("fridge").surface(Find("bread")) == "go to the fridge"
    assert Pick("bread").surface(Find("bread")) == "take it"
    assert Pick("bread").surface(None) == Pick("bread").surface(Find("apple")) == "take the bread"
    assert Pick("bread").surface(Place("bread", "fridge", "in")) == "take the bread"  # "it" could be the fridge
    assert Place("bread", "fridge", "in").surface(Goto("fridge")) == "place the bread inside"
    assert Place("bread", "sink", "on").surface(Find("sink")) == "place the bread on it"
    assert Place("bread", "sink", "in").surface(Pick("bread")) == "place the bread in the sink"
    assert Place("bread", "plate", "on").surface(Goto("table")) == "place the bread on the plate"


def test_table_ii_is_rendered_from_structure() -> None:
    plan = Plan.of(PAPER_SUBTASKS)
    assert plan.stages == TABLE_II and plan.text == plan.model_text == PAPER_INSTRUCTION
    assert [plan.stage(k).model_text for k in range(4)] == list(TABLE_II)
    assert plan.stage(3) == plan and plan.stage(2).stages == TABLE_II[:3]


def test_and_closes_a_complete_plan_of_three_or_more_clauses_only() -> None:
    assert Plan.of(PAPER_SUBTASKS[:2]).model_text == "find the bread, take it"
    assert Plan.of(PAPER_SUBTASKS[:3]).model_text == "find the bread, take it, and go to the fridge"
    assert Plan.of(PAPER_SUBTASKS[:3], complete=False).model_text == TABLE_II[2]


def test_retarget_builds_the_plan_from_structure() -> None:
    vase = PAPER_PLAN.retarget("vase")
    assert vase.model_text == "find the vase, take it, go to the fridge, and place the vase inside"
    assert vase.stages == tuple(text.replace("bread", "vase") for text in TABLE_II)
    assert vase.subtasks == (Find("vase"), Pick("vase"), Goto("fridge"), Place("vase", "fridge", "in"))
    assert PAPER_PLAN.stage(2).retarget("bowl").model_text == "find the bowl, take it, go to the fridge"


def test_retargeting_a_receptacle_takes_its_relation() -> None:
    plan = parse_instruction("go to the fridge, take the cup, put it in the fridge")
    sink = plan.retarget("sink")
    assert sink.subtasks == (Goto("sink"), Pick("cup"), Place("cup", "sink", "on"))
    with pytest.raises(InstructionError, match="unsupported receptacle 'vase'"):
        Place("cup", "fridge", "in").retarget("fridge", "vase")
    assert Find("apple").retarget("bread", "vase") == Find("apple")


def test_plan_json_round_trip_derives_the_stages() -> None:
    plan = parse_instruction("Locate the bread. Grab it, walk to the refrigerator and put it inside!")
    data = json.loads(plan.to_json())
    assert set(data) == {"text", "subtasks", "stages"} and data["stages"] == list(TABLE_II)
    assert data["subtasks"][0] == {"verb": "find", "object": "bread", "receptacle": None, "relation": None}
    assert data["subtasks"][3] == {"verb": "place", "object": "bread", "receptacle": "fridge", "relation": "in"}
    back = Plan.from_json(plan.to_json())
    assert back == plan and back.text == plan.text and back.stages == plan.stages
    data["stages"] = ["ignored"]
    assert Plan.from_dict(data).stages == TABLE_II
    del data["stages"]
    assert Plan.from_dict(data) == plan


def test_plans_are_equal_by_structure() -> None:
    paraphrase = parse_instruction("Locate the bread, grab it, head to the fridge, then put it into the fridge.")
    assert paraphrase.text != PAPER_PLAN.text and paraphrase == PAPER_PLAN
    assert hash(paraphrase) == hash(PAPER_PLAN) and {paraphrase: 1}[PAPER_PLAN] == 1
    assert parse_instruction("find the bread, take it") == PAPER_PLAN.stage(1)
    assert PAPER_PLAN.stage(1) != PAPER_PLAN and Find("bread") != Goto("bread")


def test_plans_know_what_may_be_picked_and_placed() -> None:
    assert PAPER_PLAN.picks == {"bread"} and PAPER_PLAN.places == {("bread", "fridge")}
    assert PAPER_PLAN.stage(0).picks == frozenset() and PAPER_PLAN.stage(2).places == frozenset()


def test_from_dict_dispatches_on_the_verb() -> None:
    assert list(SUBTASK_TYPES) == ["find", "pick", "goto", "place", "open", "switch_on", "fill", "pour", "wash",
                                   "take_out"]
    for subtask in PAPER_SUBTASKS + TABLE_I_SUBTASKS:
        assert Subtask.from_dict(subtask.to_dict()) == subtask
        assert Subtask.from_dict(json.loads(json.dumps(subtask.to_dict()))) == subtask
    with pytest.raises(InstructionError, match="unsupported verb 'fly'; supported: find, pick, goto, place, open"):
        Subtask.from_dict({"verb": "fly", "object": "bread"})


@pytest.mark.parametrize(("data", "message"), [
    ({"verb": "find", "object": "bread", "receptacle": "fridge"}, "verb 'find' takes no receptacle or relation"),
    ({"verb": "pick", "object": "fridge"}, "unsupported object 'fridge' for 'pick'; supported: bowl, bread"),
    ({"verb": "place", "object": "bread", "receptacle": "mug", "relation": "in"}, "unsupported receptacle 'mug'"),
    ({"verb": "place", "object": "bread", "receptacle": "sink", "relation": "under"},
     "unsupported relation 'under' for 'place'; supported: in, on"),
    ({"verb": "place", "object": "mug", "receptacle": "coffee machine", "relation": "on"},
     "unsupported relation 'on' for 'place'; supported: under"),
    ({"verb": "open", "object": "table"}, "unsupported object 'table' for 'open'; supported: fridge, cabinet"),
    ({"verb": "open", "object": "fridge", "relation": "in"}, "verb 'open' takes no receptacle or relation"),
    ({"verb": "switch_on", "object": "bread"}, "unsupported object 'bread' for 'switch_on'; supported: stove, sink"),
    ({"verb": "fill", "object": "bread", "receptacle": "sink"}, "unsupported object 'bread' for 'fill'"),
    ({"verb": "fill", "object": "cup", "receptacle": "table"},
     "unsupported receptacle 'table' for 'fill'; supported: sink"),
    ({"verb": "fill", "object": "cup"}, "unsupported receptacle None for 'fill'"),
    ({"verb": "fill", "object": "cup", "receptacle": "sink", "relation": "in"}, "verb 'fill' takes no relation"),
    ({"verb": "pour", "object": "bread", "receptacle": "pot", "relation": "in"},
     "unsupported object 'bread' for 'pour'"),
    ({"verb": "pour", "object": "kettle", "receptacle": "bread", "relation": "in"},
     "unsupported receptacle 'bread' for 'pour'; supported: cup, mug, pot, bowl"),
    ({"verb": "pour", "object": "cup", "receptacle": "cup", "relation": "in"},
     "unsupported receptacle 'cup' for 'pour'; supported: mug, pot, bowl"),
    ({"verb": "pour", "object": "kettle", "receptacle": "pot", "relation": "on"},
     "unsupported relation 'on' for 'pour'; supported: in"),
    ({"verb": "pour", "object": "kettle", "receptacle": "pot"}, "unsupported relation None for 'pour'"),
    ({"verb": "wash", "object": "bread", "receptacle": "sink"}, "unsupported object 'bread' for 'wash'"),
    ({"verb": "wash", "object": "apple", "receptacle": "stove"}, "unsupported receptacle 'stove' for 'wash'"),
    ({"verb": "take_out", "object": "fridge", "receptacle": "fridge"}, "unsupported object 'fridge' for 'take_out'"),
    ({"verb": "take_out", "object": "milk carton", "receptacle": "sink"},
     "unsupported receptacle 'sink' for 'take_out'; supported: fridge, cabinet"),
    ({"verb": "take_out", "object": "milk carton", "receptacle": "fridge", "relation": "in"},
     "verb 'take_out' takes no relation"),
    ({"verb": "take_out", "object": "milk carton"}, "unsupported receptacle None for 'take_out'"),
    ({"verb": "find"}, "malformed subtask"),
    (["find", "bread"], "malformed subtask"),
])
def test_bad_subtasks_name_the_bad_part(data: Any, message: str) -> None:
    with pytest.raises(InstructionError, match=message):
        Subtask.from_dict(data)


def test_the_largest_plan_within_the_caps_fits_the_json_cap() -> None:
    longest = Place("milk carton", "cutting board", "on")  # the longest surface of any subtask (42 characters)
    widest = Plan("\u202e" * MAX_TEXT_LENGTH, (longest,) * MAX_SUBTASKS)
    assert len(widest.to_json()) < MAX_JSON_LENGTH and len(widest.model_text) < MAX_TEXT_LENGTH
    assert Plan.from_json(widest.to_json()) == widest


@pytest.mark.parametrize(("text", "message"), [
    (json.dumps({"text": "x", "subtasks": [Find("bread").to_dict()] * (MAX_SUBTASKS + 1)}),
     f"a plan has at most {MAX_SUBTASKS} subtasks; this one has {MAX_SUBTASKS + 1}"),
    (json.dumps({"text": "x" * (MAX_TEXT_LENGTH + 1), "subtasks": [Find("bread").to_dict()]}),
     f"plan text too long: {MAX_TEXT_LENGTH + 1} characters; the limit is {MAX_TEXT_LENGTH}"),
    (" " * (MAX_JSON_LENGTH + 1), f"plan JSON too long: {MAX_JSON_LENGTH + 1} characters; the limit is {MAX_JSON_LENGTH}"),
    ("[" * 100_000, "plan JSON too long"),
    ("[" * 10_000, "plan JSON is nested too deeply"),
    ("1" * 5_000, "plan is not valid JSON: Exceeds the limit"),
    (json.dumps({"text": "x", "subtasks": [{"verb": "x" * 10_000, "object": "bread"}]}), r"unsupported verb 'xxxxxx"),
])
def test_plans_over_the_caps_or_unreadable_are_refused_naming_why(text: str, message: str) -> None:
    with pytest.raises(InstructionError, match=message) as refused:
        Plan.from_json(text)
    assert len(str(refused.value)) < 1_000, "an error quotes at most a little of the input"


def test_the_parser_refuses_more_clauses_than_a_plan_holds() -> None:
    with pytest.raises(InstructionError, match=f"a plan has at most {MAX_SUBTASKS} subtasks; this one has 20"):
        parse_instruction(", ".join(["find the cup"] * 20))


def test_table_i_verbs_verify_the_state_they_name() -> None:
    world = FakeWorld()
    assert Open("fridge").verify(world, FakeState(opened=frozenset({"fridge"})))
    assert not Open("fridge").verify(world, FakeState(opened=frozenset({"cabinet"})))
    assert SwitchOn("stove").verify(world, FakeState(switched_on=frozenset({"stove"})))
    assert not SwitchOn("stove").verify(world, FakeState(switched_on=frozenset({"sink"})))
    assert Fill("cup").verify(world, FakeState(contents={"cup": "water"}))
    assert not Fill("cup").verify(world, FakeState(contents={"mug": "water"}))
    assert Pour("kettle", "pot").verify(world, FakeState(contents={"pot": "water"}))
    assert not Pour("cereal box", "bowl").verify(world, FakeState(contents={"bowl": "milk"}))
    assert Pour("cereal box", "bowl").verify(world, FakeState(contents={"bowl": "cereal"}))
    assert Wash("apple").verify(world, FakeState(dirty=frozenset({"potato"})))
    assert not Wash("apple").verify(world, FakeState(dirty=frozenset({"apple"})))
    assert TakeOut("milk carton", "fridge").verify(world, FakeState(held="milk carton"))
    assert not TakeOut("milk carton", "fridge").verify(world, FakeState(held="apple"))
    assert Place("mug", "coffee machine", "under").verify(world, FakeState(placed={"mug": "coffee machine"}))


def test_table_i_verbs_need_their_action_ids() -> None:
    assert [s.actions for s in TABLE_I_SUBTASKS] == [{5}, {6}, {3, 6, 7}, {3, 8}, {3, 6, 9}, {3}, {3, 4}]
    assert [Plan.of([s]).n_actions for s in TABLE_I_SUBTASKS] == [6, 7, 8, 9, 10, 4, 5]


def test_table_i_surfaces_say_it_after_a_clause_about_the_same_object() -> None:
    first = [s.surface(None) for s in TABLE_I_SUBTASKS]
    assert first == ["open the fridge", "turn on the stove", "fill the cup with water", "pour water into the pot",
                     "wash the apple in the sink", "take the milk carton out of the fridge",
                     "place the mug under the coffee machine"]
    after = [Open("fridge").surface(Find("fridge")), SwitchOn("stove").surface(Find("stove")),
             Fill("cup").surface(Pick("cup")), Pour("kettle", "pot").surface(Goto("pot")),
             Wash("apple").surface(Pick("apple")), TakeOut("milk carton", "fridge").surface(Find("milk carton")),
             Place("mug", "coffee machine", "under").surface(SwitchOn("coffee machine"))]
    assert after == ["open it", "turn it on", "fill it with water", "pour water into it", "wash it in the sink",
                     "take it out", "place the mug under it"]
    assert Fill("cup").surface(Goto("sink")) == "fill the cup with water"
    assert Pour("kettle", "pot").surface(Find("kettle")) == "pour water into the pot"  # "it" means the target
    assert Pour("cup", "pot").surface(None) == "pour water from the cup into the pot"  # not the default source
    assert Pour("cereal box", "bowl").surface(Find("bowl")) == "pour cereal into it"


def test_plans_aggregate_what_table_i_verbs_pick_pour_open_and_wash() -> None:
    plan = Plan.of(TABLE_I_SUBTASKS)
    assert plan.picks == {"cup", "kettle", "apple", "milk carton", "mug"}
    assert plan.pours == {("kettle", "pot")} and plan.opens == {"fridge"} and plan.washes == {"apple"}
    assert plan.places == {("mug", "coffee machine")}
    assert PAPER_PLAN.pours == PAPER_PLAN.opens == PAPER_PLAN.washes == frozenset()
    assert Plan.from_json(plan.to_json()) == plan and Plan.from_json(plan.to_json()).stages == plan.stages


def test_retarget_replaces_the_object_and_the_receptacle_of_table_i_verbs() -> None:
    assert Pour("kettle", "pot").retarget("pot", "bowl") == Pour("kettle", "bowl")
    assert Pour("kettle", "pot").retarget("kettle", "cereal box") == Pour("cereal box", "pot")
    assert TakeOut("milk carton", "fridge").retarget("fridge", "cabinet") == TakeOut("milk carton", "cabinet")
    assert Fill("cup").retarget("cup", "mug") == Fill("mug")
    assert Open("fridge").retarget("fridge", "cabinet") == Open("cabinet")
    assert Place("cup", "sink", "on").retarget("sink", "coffee machine") == Place("cup", "coffee machine", "under")
    assert Place("cup", "coffee machine", "under").retarget("coffee machine", "fridge") == Place("cup", "fridge", "in")
    with pytest.raises(InstructionError, match="unsupported receptacle 'table' for 'fill'; supported: sink"):
        Fill("cup").retarget("sink", "table")
    with pytest.raises(InstructionError, match="unsupported object 'bread' for 'wash'"):
        Wash("apple").retarget("apple", "bread")
