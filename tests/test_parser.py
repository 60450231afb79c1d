"""The parser on the paper's tables, its semantics and its error cases."""
from __future__ import annotations

import pytest

from icl_instruction_node.core.catalogue import ALL_OBJECTS, PICKABLE
from icl_instruction_node.core.parser import MAX_LENGTH, PAPER_INSTRUCTION, PAPER_PLAN, parse_instruction
from icl_instruction_node.core.plan import Find, Goto, InstructionError, Pick, Place, Plan

PAPER_EXAMPLE = "Find the bread, take it, go to the fridge, and place the bread inside."
#: The paper's Table II as the parser renders it: canonical text, lower case whatever the input's case.
TABLE_II = (
    "find the bread",
    "find the bread, take it",
    "find the bread, take it, go to the fridge",
    "find the bread, take it, go to the fridge, and place the bread inside",
)


def test_table_ii_stages_exactly() -> None:
    plan = parse_instruction(PAPER_EXAMPLE)
    assert plan.stages == TABLE_II
    assert plan.text == PAPER_EXAMPLE
    assert plan.model_text == TABLE_II[-1] == PAPER_INSTRUCTION
    assert plan == PAPER_PLAN and PAPER_PLAN.text == PAPER_INSTRUCTION
    assert plan.subtasks == (
        Find("bread"),
        Pick("bread"),
        Goto("fridge"),
        Place("bread", "fridge", "in"),
    )


def test_table_ii_without_final_period_and_in_any_case() -> None:
    assert parse_instruction(TABLE_II[-1]).stages == TABLE_II
    assert parse_instruction(PAPER_EXAMPLE.lower()).stages == TABLE_II
    assert parse_instruction(PAPER_EXAMPLE.upper()).stages == TABLE_II


def test_each_stage_text_parses_to_the_stage_plan() -> None:
    plan = parse_instruction(PAPER_EXAMPLE)
    for k, stage_text in enumerate(plan.stages):
        assert parse_instruction(stage_text) == plan.stage(k)
        assert plan.stage(k).model_text == stage_text


def test_plan_survives_json() -> None:
    plan = parse_instruction(PAPER_EXAMPLE)
    back = Plan.from_json(plan.to_json())
    assert back == plan and (back.text, back.stages) == (PAPER_EXAMPLE, TABLE_II)


# Table I: #1 and #2 are the paper's pick-and-place tasks (all eight: test_table1_parse.py).
TABLE_I_PLANS = {
    PAPER_EXAMPLE: (
        Find("bread"),
        Pick("bread"),
        Goto("fridge"),
        Place("bread", "fridge", "in"),
    ),
    "Search for the apple, grab it, move to the table, and put the apple on the plate.": (
        Find("apple"),
        Pick("apple"),
        Goto("table"),
        Place("apple", "plate", "on"),
    ),
}


@pytest.mark.parametrize("text", TABLE_I_PLANS)
def test_table_i_runnable(text: str) -> None:
    assert parse_instruction(text).subtasks == TABLE_I_PLANS[text]


@pytest.mark.parametrize(
    ("clause", "named"),
    [
        ("slice it", "unsupported verb 'slice'"),
        ("turn it on", "cannot switch on 'apple' in clause 'turn it on'; switchable: stove, sink, coffee machine"),
        ("pour water into it", "cannot pour into 'apple' in clause 'pour water into it'; containers: cup, mug"),
        ("take it out", "no container named in clause 'take it out' and none was found or opened before"),
        ("place it under the sink", "unsupported relation 'under' for 'sink' in clause 'place it under the sink'; "
                                    "supported: in, on"),
        ("place it in front of the sink", "unsupported relation 'in front of'"),
        ("place it below the sink", "unsupported relation 'below'"),
    ],
)
def test_table_i_parts_after_a_valid_start(clause: str, named: str) -> None:
    with pytest.raises(InstructionError, match=named):
        parse_instruction(f"find the apple, pick it up, {clause}")


@pytest.mark.parametrize(("phrase", "name"), [("water", "water"), ("the waters", "water"), ("the banana", "banana"),
                                              ("the red apple", "red apple")])
def test_objects_the_world_lacks(phrase: str, name: str) -> None:
    with pytest.raises(InstructionError) as raised:
        parse_instruction(f"go to {phrase}")
    message = str(raised.value)
    assert f"unsupported object {name!r}" in message
    assert all(obj in message for obj in ALL_OBJECTS)


@pytest.mark.parametrize(
    ("phrase", "name"),
    [
        ("the pot", "pot"), ("the pots", "pot"), ("the cooking pot", "pot"),
        ("the milk carton", "milk carton"), ("a carton of milk", "milk carton"), ("the milk", "milk carton"),
        ("the cereal box", "cereal box"), ("a box of cereal", "cereal box"), ("the cereal", "cereal box"),
        ("the fruit bowl", "fruit bowl"), ("a bowl of fruit", "fruit bowl"),
        ("the cutting board", "cutting board"), ("the chopping board", "cutting board"),
        ("the coffee machine", "coffee machine"), ("the coffee maker", "coffee machine"),
        ("the coffee dispenser", "coffee machine"), ("the cabinet", "cabinet"),
    ],
)
def test_table_i_objects_are_world_objects(phrase: str, name: str) -> None:
    assert parse_instruction(f"go to {phrase}").subtasks == (Goto(name),)


def test_it_is_the_last_named_object_for_pick() -> None:
    assert parse_instruction("find the mug, go to the sink, find the cup, take it").subtasks[-1] == Pick("cup")


def test_pick_of_a_receptacle_names_it() -> None:
    with pytest.raises(InstructionError, match="cannot pick up 'fridge'") as raised:
        parse_instruction("find the fridge, take it")
    assert all(obj in str(raised.value) for obj in PICKABLE)


def test_place_it_means_the_object_in_hand() -> None:
    plan = parse_instruction("find the bread, take it, go to the fridge, and place it inside")
    assert plan.subtasks[-1] == Place("bread", "fridge", "in")


def test_place_without_relation_word_uses_the_catalogue() -> None:
    assert parse_instruction("take the cup, go to the sink, put it").subtasks[-1] == Place("cup", "sink", "on")
    assert parse_instruction("take the cup, find the fridge, put it").subtasks[-1] == Place(
        "cup", "fridge", "in"
    )


def test_place_uses_last_receptacle_target_not_last_target() -> None:
    plan = parse_instruction("go to the table, find the apple, take it, place it on")
    assert plan.subtasks[-1] == Place("apple", "table", "on")


def test_relation_comes_from_the_word() -> None:
    assert parse_instruction("take the cup, put it in the sink").subtasks[-1].relation == "in"
    assert parse_instruction("take the cup, put it onto the shelf").subtasks[-1].relation == "on"


def test_bring_it_to_is_goto() -> None:
    plan = parse_instruction("grab the kettle, bring it to the sink")
    assert plan.subtasks == (Pick("kettle"), Goto("sink"))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "empty instruction"),
        ("   \t\n ", "empty instruction"),
        ("find the bread " * 100, f"instruction too long: 1500 characters; the limit is {MAX_LENGTH}"),
        ("the bread", "clause 'the bread' has no verb"),
        ("bread, fridge", "clause 'bread' has no verb"),
        ("and then, .", "has no steps"),
        ("take it", "'it' in clause 'take it' refers to nothing"),
        ("go to them", "'them' in clause 'go to them' refers to nothing"),
        ("find the br\u00e9ad", "unsupported character '\\xe9' (U+00E9) at position 11"),
        ("find the bread \U0001f35e", "unsupported character '\\U0001f35e' (U+1F35E)"),
        ('{"text": "find the bread"}', "looks like JSON (starts with '{')"),
        ('["find the bread"]', "looks like JSON (starts with '[')"),
        ("find the bread: now", "unsupported character ':' at position 14"),
        ("put the apple on the plate", "cannot place 'apple' in clause 'put the apple on the plate': it is not in hand"),
        ("take the apple, take the bread", "cannot pick up 'bread' in clause 'take the bread' while holding 'apple'"),
        ("take the apple, place it", "no receptacle named in clause 'place it'"),
        ("take the apple, put it on the mug", "cannot place anything in or on 'mug'"),
        ("find the apple in the fridge", "unexpected words 'in the fridge'"),
        ("find", "no object named in clause 'find'"),
        ("find the apple, bring it to the sink", "cannot bring 'apple' in clause 'bring it to the sink': it is not"),
        ("grab the cup, bring it", "no destination in clause 'bring it'"),
        ("search the fridge", "unsupported verb 'search'"),
    ],
)
def test_bad_input_is_a_clear_error(text: str, message: str) -> None:
    with pytest.raises(InstructionError) as raised:
        parse_instruction(text)
    assert message in str(raised.value)


@pytest.mark.parametrize("value", [None, 42, b"find the bread", ["find the bread"]])
def test_non_text_is_an_instruction_error(value: object) -> None:
    with pytest.raises(InstructionError, match="an instruction must be text"):
        parse_instruction(value)  # type: ignore[arg-type]


def test_longest_allowed_instruction_parses() -> None:
    text = "find the bread".ljust(MAX_LENGTH, " ")
    assert parse_instruction(text).subtasks == (Find("bread"),)


def test_error_messages_are_ascii_even_for_non_ascii_input() -> None:
    with pytest.raises(InstructionError) as raised:
        parse_instruction("find the \ud800 apple")
    assert str(raised.value).isascii()
