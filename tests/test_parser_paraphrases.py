"""A table of paraphrases and the plans they must give (synonyms, plurals, separators), and their canonical text."""
from __future__ import annotations

import pytest

from icl_instruction_node.core.parser import parse_instruction
from icl_instruction_node.core.plan import Fill, Find, Goto, Open, Pick, Place, Pour, Subtask, SwitchOn, TakeOut, Wash

F, P, G = Find, Pick, Goto
BREAD_TO_FRIDGE = (P("bread"), G("fridge"), Place("bread", "fridge", "in"))


PARAPHRASES: list[tuple[str, tuple[Subtask, ...]]] = [
    ("find the bread", (F("bread"),)),
    ("Search for the apple", (F("apple"),)),
    ("look for a mug", (F("mug"),)),
    ("locate the vase.", (F("vase"),)),
    ("Identify the kettle!", (F("kettle"),)),
    ("spot the ladle", (F("ladle"),)),
    ("please find the potato", (F("potato"),)),
    ("find the potatoes", (F("potato"),)),
    ("find the shelves", (F("shelf"),)),
    ("find the cupboard", (F("shelf"),)),
    ("find the refrigerator", (F("fridge"),)),
    ("go to the counter", (G("countertop"),)),
    ("move to the kitchen counter", (G("countertop"),)),
    ("head to the countertop", (G("countertop"),)),
    ("walk to the sink", (G("sink"),)),
    ("navigate to the stove", (G("stove"),)),
    ("go back to the dining table", (G("table"),)),
    ("approach the cooker", (G("stove"),)),
    ("get to the plate", (G("plate"),)),
    ("find the bowl and take it", (F("bowl"), P("bowl"))),
    ("find the bowl then grab it", (F("bowl"), P("bowl"))),
    ("find the bowl and then pick it up", (F("bowl"), P("bowl"))),
    ("find the bowl; pick up the bowl", (F("bowl"), P("bowl"))),
    ("Find the bowl. Get it.", (F("bowl"), P("bowl"))),
    ("locate the cups, take them", (F("cup"), P("cup"))),
    ("pick an apple", (P("apple"),)),
    ("pick the apple up", (P("apple"),)),
    ("grab the loaf of bread", (P("bread"),)),
    ("take the coffee mug", (P("mug"),)),
    ("take the bread, go to the fridge, put it inside", BREAD_TO_FRIDGE),
    ("take the bread, go to the fridge, put it in", BREAD_TO_FRIDGE),
    ("take the bread, go to the fridge and drop it", BREAD_TO_FRIDGE),
    ("take the bread and put it into the fridge", (P("bread"), Place("bread", "fridge", "in"))),
    ("take the bread and place it inside the refrigerator", (P("bread"), Place("bread", "fridge", "in"))),
    ("take the bread and put it inside of the fridge", (P("bread"), Place("bread", "fridge", "in"))),
    ("grab the apple, put the apple on the plate", (P("apple"), Place("apple", "plate", "on"))),
    ("grab the apple, put it onto the table", (P("apple"), Place("apple", "table", "on"))),
    ("grab the apple, set it down on top of the counter", (P("apple"), Place("apple", "countertop", "on"))),
    ("grab the apple, leave it on the shelf", (P("apple"), Place("apple", "shelf", "on"))),
    ("grab the apple, put down the apple on the stove", (P("apple"), Place("apple", "stove", "on"))),
    (
        "grab the apple, go to the sink, and put it down",
        (P("apple"), G("sink"), Place("apple", "sink", "on")),
    ),
    ("grab the cup, bring it to the sink", (P("cup"), G("sink"))),
    ("grab the cup, carry it to the table", (P("cup"), G("table"))),
    ("grab the cup, take it to the shelf", (P("cup"), G("shelf"))),
    ("grab the cup, bring the cup to the shelf", (P("cup"), G("shelf"))),
    ("find the fridge and go to it", (F("fridge"), G("fridge"))),
    (
        "first find the vase, next take it, then walk to the table, finally place it on the table please",
        (F("vase"), P("vase"), G("table"), Place("vase", "table", "on")),
    ),
    (
        "take the mug, put it in the sink, take the kettle, put it on the stove",
        (P("mug"), Place("mug", "sink", "in"), P("kettle"), Place("kettle", "stove", "on")),
    ),
    ("FIND THE BREAD, TAKE IT", (F("bread"), P("bread"))),
    ("  find   the  bread ,  take   it  ", (F("bread"), P("bread"))),
    # Table I verbs
    ("switch the stove on", (SwitchOn("stove"),)),
    ("turn on the kitchen sink", (SwitchOn("sink"),)),
    ("find the fridge and open it", (F("fridge"), Open("fridge"))),
    ("grab the teacup, fill it with water", (P("cup"), Fill("cup"))),
    ("pour milk into the bowl", (Pour("milk carton", "bowl"),)),
    ("rinse the apple", (Wash("apple"),)),
    ("wash the potatoes in the sink", (Wash("potato"),)),
    ("take out the milk carton from the fridge", (TakeOut("milk carton", "fridge"),)),
    ("open the fridge, then take the milk carton out", (Open("fridge"), TakeOut("milk carton", "fridge"))),
    ("grab the coffee mug, put it under the coffee maker", (P("mug"), Place("mug", "coffee machine", "under"))),
]


def test_table_has_at_least_40_paraphrases() -> None:
    assert len({text for text, _ in PARAPHRASES}) >= 40


@pytest.mark.parametrize(("text", "expected"), PARAPHRASES, ids=[text for text, _ in PARAPHRASES])
def test_paraphrase(text: str, expected: tuple[Subtask, ...]) -> None:
    plan = parse_instruction(text)
    assert plan.subtasks == expected
    assert plan.text == text.strip()
    assert len(plan.stages) == len(expected)
    assert parse_instruction(plan.model_text) == plan  # the canonical text means the same


#: Paraphrases and the canonical text the parser renders for them (what the model reads).
CANONICAL: list[tuple[str, str]] = [
    ("Search for the apple, grab it, move to the table, and put the apple on the plate.",
     "find the apple, take it, go to the table, and place the apple on the plate"),
    ("find the bowl then grab it", "find the bowl, take it"),
    ("  FIND THE POTATOES  ", "find the potato"),
    ("grab the cup, bring it to the sink", "take the cup, go to the sink"),
    ("find the fridge and go to it", "find the fridge, go to the fridge"),
    ("take the bread, go to the fridge and drop it", "take the bread, go to the fridge, and place the bread inside"),
    ("grab the apple, go to the sink, and put it down", "take the apple, go to the sink, and place the apple on it"),
    ("take the mug, put it in the sink, take the kettle, put it on the stove",
     "take the mug, place the mug in the sink, take the kettle, and place the kettle on the stove"),
    ("switch the stove on", "turn on the stove"),
    ("rinse the apple", "wash the apple in the sink"),
    ("take out the milk carton from the fridge", "take the milk carton out of the fridge"),
    ("open the fridge, then remove the milk", "open the fridge, take the milk carton out of the fridge"),
    ("grab the cup, fill it up", "take the cup, fill it with water"),
    ("take the cup, fill it, pour it into the pot", "take the cup, fill it with water, and pour water from the cup "
                                                    "into the pot"),
    ("find a mug, place it beneath the coffee dispenser", "find the mug, place the mug under the coffee machine"),
]


@pytest.mark.parametrize(("text", "canonical"), CANONICAL, ids=[text for text, _ in CANONICAL])
def test_paraphrases_render_canonically(text: str, canonical: str) -> None:
    plan = parse_instruction(text)
    assert plan.model_text == canonical
    assert all(later.startswith(earlier) for earlier, later in zip(plan.stages, plan.stages[1:]))
