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
    Find,
    Goto,
    InstructionError,
    Pick,
    Place,
    Plan,
    Subtask,
)

TABLE_II = (
    "find the bread",
    "find the bread, take it",
    "find the bread, take it, go to the fridge",
    "find the bread, take it, go to the fridge, and place the bread inside",
)
PAPER_SUBTASKS = (Find("bread"), Pick("bread"), Goto("fridge"), Place("bread", "fridge", "in"))


@dataclass(frozen=True)
class FakeState:
    """A world state as the subtasks read it (the instruction package knows no sim)."""

    held: str | None = None
    placed: dict[str, str] = field(default_factory=dict)

    def receptacle_of(self, item: str) -> str | None:
        return self.placed.get(item)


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
    assert (Pick("bread").actions, Place("bread", "fridge", "in").actions) == ({3}, {4})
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
    assert list(SUBTASK_TYPES) == ["find", "pick", "goto", "place"]
    for subtask in PAPER_SUBTASKS:
        assert Subtask.from_dict(subtask.to_dict()) == subtask
    with pytest.raises(InstructionError, match="unsupported verb 'fly'; supported: find, pick, goto, place"):
        Subtask.from_dict({"verb": "fly", "object": "bread"})


@pytest.mark.parametrize(("data", "message"), [
    ({"verb": "find", "object": "bread", "receptacle": "fridge"}, "verb 'find' takes no receptacle or relation"),
    ({"verb": "pick", "object": "fridge"}, "unsupported object 'fridge' for 'pick'; supported: bowl, bread"),
    ({"verb": "place", "object": "bread", "receptacle": "mug", "relation": "in"}, "unsupported receptacle 'mug'"),
    ({"verb": "place", "object": "bread", "receptacle": "sink", "relation": "under"}, "unsupported relation 'under'"),
    ({"verb": "find"}, "malformed subtask"),
    (["find", "bread"], "malformed subtask"),
])
def test_bad_subtasks_name_the_bad_part(data: Any, message: str) -> None:
    with pytest.raises(InstructionError, match=message):
        Subtask.from_dict(data)


def test_the_largest_plan_within_the_caps_fits_the_json_cap() -> None:
    widest = Plan("\u202e" * MAX_TEXT_LENGTH, (Place("potato", "countertop", "on"),) * MAX_SUBTASKS)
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
