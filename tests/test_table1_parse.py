"""The paper's Table I: all eight instructions parse into plans of the world's verbs, with Table II-style stages."""
from __future__ import annotations

import pytest

from icl_instruction_node.core.parser import TABLE_I, parse_instruction
from icl_instruction_node.core.plan import (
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
from icl_instruction_node.core.tokenizer import Vocabulary, build_vocabulary


def _cumulative(*clauses: str) -> tuple[str, ...]:
    """Table II's stages of ``clauses``: each a prefix of the next, ", and" before the last of the whole plan."""
    stages = [", ".join(clauses[: k + 1]) for k in range(len(clauses))]
    stages[-1] = f"{stages[-2]}, and {clauses[-1]}"
    return tuple(stages)


#: docs/instructions.md, "The paper's Table I": instruction -> (subtasks, stages).
EXPECTED: dict[str, tuple[tuple[Subtask, ...], tuple[str, ...]]] = {
    "Find the bread, take it, go to the fridge, and place the bread inside.": (
        (Find("bread"), Pick("bread"), Goto("fridge"), Place("bread", "fridge", "in")),
        _cumulative("find the bread", "take it", "go to the fridge", "place the bread inside"),
    ),
    "Search for the apple, grab it, move to the table, and put the apple on the plate.": (
        (Find("apple"), Pick("apple"), Goto("table"), Place("apple", "plate", "on")),
        _cumulative("find the apple", "take it", "go to the table", "place the apple on the plate"),
    ),
    "Identify the stove, turn it on, go to the pot, and pour water into it.": (
        (Find("stove"), SwitchOn("stove"), Goto("pot"), Pour("kettle", "pot", "in")),
        _cumulative("find the stove", "turn it on", "go to the pot", "pour water into it"),
    ),
    "Search for the cup, take it, go to the sink, and fill the cup with water.": (
        (Find("cup"), Pick("cup"), Goto("sink"), Fill("cup", "sink")),
        _cumulative("find the cup", "take it", "go to the sink", "fill the cup with water"),
    ),
    "Spot the refrigerator, open it, find the milk carton, and take it out.": (
        (Find("fridge"), Open("fridge"), Find("milk carton"), TakeOut("milk carton", "fridge")),
        _cumulative("find the fridge", "open it", "find the milk carton", "take it out"),
    ),
    "Locate the cereal box, pick it up, then find the bowl and pour cereal into it.": (
        (Find("cereal box"), Pick("cereal box"), Find("bowl"), Pour("cereal box", "bowl", "in")),
        _cumulative("find the cereal box", "take it", "find the bowl", "pour cereal into it"),
    ),
    "Identify the fruit bowl, pick an apple, wash it in the sink, and place it on the cutting board.": (
        (Find("fruit bowl"), Pick("apple"), Wash("apple", "sink"), Place("apple", "cutting board", "on")),
        _cumulative("find the fruit bowl", "take the apple", "wash it in the sink",
                    "place the apple on the cutting board"),
    ),
    "Spot the coffee machine, turn it on, find a mug, and place it under the coffee dispenser.": (
        (Find("coffee machine"), SwitchOn("coffee machine"), Find("mug"), Place("mug", "coffee machine", "under")),
        _cumulative("find the coffee machine", "turn it on", "find the mug", "place the mug under the coffee machine"),
    ),
}


def test_stage_helper_renders_table_ii() -> None:
    assert _cumulative("find the bread", "take it", "go to the fridge", "place the bread inside")[2:] == (
        "find the bread, take it, go to the fridge",
        "find the bread, take it, go to the fridge, and place the bread inside",
    )


def test_the_parser_s_table_i_is_the_paper_s() -> None:
    assert TABLE_I == tuple(EXPECTED)


@pytest.mark.parametrize("text", EXPECTED, ids=[f"#{k + 1}" for k in range(len(EXPECTED))])
def test_table_i_parses_into_its_subtasks_and_stages(text: str) -> None:
    subtasks, stages = EXPECTED[text]
    plan = parse_instruction(text)
    assert plan.subtasks == subtasks and plan.stages == stages and plan.text == text
    for k, stage_text in enumerate(stages):
        assert parse_instruction(stage_text) == plan.stage(k)
        assert plan.stage(k).model_text == stage_text
    back = Plan.from_json(plan.to_json())
    assert back == plan and (back.text, back.stages) == (text, stages)


def test_table_i_plans_know_what_they_pick_pour_open_and_wash() -> None:
    plans = [parse_instruction(text) for text in TABLE_I]
    assert [p.picks for p in plans] == [{"bread"}, {"apple"}, {"kettle"}, {"cup"}, {"milk carton"}, {"cereal box"},
                                        {"apple"}, {"mug"}]
    assert [p.pours for p in plans] == [set()] * 2 + [{("kettle", "pot")}] + [set()] * 2 + [{("cereal box", "bowl")}] \
        + [set()] * 2
    assert [bool(p.opens) for p in plans] == [False] * 4 + [True] + [False] * 3 and plans[4].opens == {"fridge"}
    assert plans[6].washes == {"apple"} and not any(p.washes for p in plans[:6])
    assert [p.n_actions for p in plans] == [5, 5, 9, 8, 6, 9, 10, 7]


def test_every_table_i_stage_encodes_without_unknown_words() -> None:
    vocabulary = build_vocabulary([])
    for text, (_, stages) in EXPECTED.items():
        for stage in (text, *stages):
            assert Vocabulary.UNK_ID not in vocabulary.encode(stage, 40), stage


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("find the bread, fill the bread", "cannot fill 'bread' in clause 'fill the bread'; fillable: cup, mug, pot"),
        ("open the table", "cannot open 'table' in clause 'open the table'; openable: fridge, cabinet"),
        ("find the bread, wash the bread", "cannot wash 'bread' in clause 'wash the bread'; washable: apple"),
        ("turn on the bread", "cannot switch on 'bread' in clause 'turn on the bread'; switchable: stove, sink"),
        ("pour water into the bread", "cannot pour into 'bread' in clause 'pour water into the bread'; containers:"),
        ("pour the bread into the pot", "cannot pour from 'bread' in clause 'pour the bread into the pot'; pourable:"),
        ("take the fridge out of the cabinet", "cannot take out 'fridge' in clause"),
        ("take the cup out of the sink", "cannot take anything out of 'sink' in clause 'take the cup out of the sink'"),
    ],
)
def test_impossible_verb_object_pairs_name_both(text: str, message: str) -> None:
    with pytest.raises(InstructionError, match=message):
        parse_instruction(text)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("turn left", "'turn' without 'on' in clause 'turn left'; a switch_on step reads 'turn on <object> "),
        ("turn off the stove", "'turn' without 'on' in clause 'turn off the stove'"),
        ("turn on the stove at once", "unexpected words 'at once' in clause 'turn on the stove at once'"),
        ("open the fridge door", "unsupported object 'fridge door'"),
        ("take the cup, fill it with milk", "cannot fill 'cup' with 'milk' in clause 'fill it with milk'; the sink"),
        ("take the cup, fill it at the stove", "fill happens at the sink in clause 'fill it at the stove', not at"),
        ("take the cup, fill it on the table", "unexpected words 'on the table' in clause 'fill it on the table'"),
        ("take the apple, wash it in the fridge", "wash happens at the sink in clause 'wash it in the fridge'"),
        ("take the mug, fill the cup", "cannot fill 'cup' in clause 'fill the cup' while holding 'mug'; place it"),
        ("take the cereal box, pour milk into the bowl",
         "cannot pour from 'milk carton' in clause 'pour milk into the bowl' while holding 'cereal box'"),
        ("pour cereal from the kettle into the bowl", "cannot pour cereal from 'kettle' in clause .*: it pours water"),
        ("pour water", "no container to pour into in clause 'pour water'; say 'into <container>'"),
        ("pour water onto the pot", "unexpected words 'onto the pot' in clause 'pour water onto the pot'"),
        ("take the cup, pour it into the cup", "cannot pour 'cup' into itself in clause"),
        ("take the apple, open the fridge, take out the milk carton",
         "cannot take out 'milk carton' in clause 'take out the milk carton' while holding 'apple'"),
        ("open the fridge, take the milk carton out the fridge", "unexpected words 'the fridge'"),
        ("take the cup, go to the coffee machine, place it on it",
         "unsupported relation 'on' for 'coffee machine' in clause 'place it on it'; supported: under"),
        ("pour water into it", "'it' in clause 'pour water into it' refers to nothing"),
    ],
)
def test_bad_table_i_clauses_are_clear_errors(text: str, message: str) -> None:
    with pytest.raises(InstructionError, match=message):
        parse_instruction(text)


PARAPHRASES: list[tuple[str, tuple[Subtask, ...]]] = [
    ("switch the stove on", (SwitchOn("stove"),)),
    ("switch on the sink", (SwitchOn("sink"),)),
    ("turn the coffee maker on", (SwitchOn("coffee machine"),)),
    ("find the stove, turn it on, go to it", (Find("stove"), SwitchOn("stove"), Goto("stove"))),
    ("rinse the apple", (Wash("apple"),)),
    ("clean the potato in the sink", (Wash("potato"),)),
    ("find the cup, wash it at the kitchen sink", (Find("cup"), Wash("cup"))),
    ("open the cabinet", (Open("cabinet"),)),
    ("open the fridge, take out the milk carton", (Open("fridge"), TakeOut("milk carton", "fridge"))),
    ("take out the milk carton from the fridge", (TakeOut("milk carton", "fridge"),)),
    ("remove the carton of milk from the refrigerator", (TakeOut("milk carton", "fridge"),)),
    ("take the milk out of the fridge", (TakeOut("milk carton", "fridge"),)),
    ("open the cabinet, find the cup, take it out", (Open("cabinet"), Find("cup"), TakeOut("cup", "cabinet"))),
    ("fill the mug", (Fill("mug"),)),
    ("take the pot, fill it up with water at the sink", (Pick("pot"), Fill("pot"))),
    ("go to the sink, take the cup and fill it", (Goto("sink"), Pick("cup"), Fill("cup"))),
    ("pour water into the cup", (Pour("kettle", "cup"),)),
    ("pour some milk into the bowl", (Pour("milk carton", "bowl"),)),
    ("grab the milk, pour it into the bowl", (Pick("milk carton"), Pour("milk carton", "bowl"))),
    ("take the cup, fill it, pour water into the pot", (Pick("cup"), Fill("cup"), Pour("cup", "pot"))),
    ("pour water from the mug into the pot", (Pour("mug", "pot"),)),
    ("take the kettle, pour water in the mug, put it on the stove",
     (Pick("kettle"), Pour("kettle", "mug"), Place("kettle", "stove", "on"))),
    ("find a mug, put it beneath the coffee machine", (Find("mug"), Place("mug", "coffee machine", "under"))),
    ("take the cup, place it underneath the coffee dispenser", (Pick("cup"), Place("cup", "coffee machine", "under"))),
    ("take the cup, go to the coffee machine, put it down", (Pick("cup"), Goto("coffee machine"),
                                                            Place("cup", "coffee machine", "under"))),
    ("pick an apple, go to it", (Pick("apple"), Goto("apple"))),
]


@pytest.mark.parametrize(("text", "expected"), PARAPHRASES, ids=[text for text, _ in PARAPHRASES])
def test_table_i_paraphrase(text: str, expected: tuple[Subtask, ...]) -> None:
    plan = parse_instruction(text)
    assert plan.subtasks == expected
    assert parse_instruction(plan.model_text) == plan  # the canonical text means the same
    assert Vocabulary.UNK_ID not in build_vocabulary([]).encode(text, 40)


def test_a_place_right_after_naming_the_object_picks_it_up_but_only_then() -> None:
    assert parse_instruction("find the apple, put it on the plate").picks == {"apple"}
    for text in ("put the apple on the plate", "find the apple, go to the table, put the apple on the plate"):
        with pytest.raises(InstructionError, match="cannot place 'apple' .*: it is not in hand"):
            parse_instruction(text)


@pytest.mark.parametrize(("text", "message"), [
    ("take the bread, place it under the coffee machine", "the coffee machine cannot hold the bread; it holds cup, mug"),
    ("take the vase, put it in the fruit bowl", "the fruit bowl cannot hold the vase; it holds apple, potato"),
])
def test_a_place_into_a_receptacle_too_small_for_the_object_is_an_error(text: str, message: str) -> None:
    with pytest.raises(InstructionError, match=message):
        parse_instruction(text)
