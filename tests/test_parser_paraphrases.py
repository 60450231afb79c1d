"""A table of paraphrases and the plans they must give (synonyms, plurals, separators)."""
from __future__ import annotations

import pytest

from icl_instruction_node.parser import parse_instruction
from icl_instruction_node.plan import Subtask

F, P, G = "find", "pick", "goto"
BREAD_TO_FRIDGE = (Subtask(P, "bread"), Subtask(G, "fridge"), Subtask("place", "bread", "fridge", "in"))


def place(obj: str, receptacle: str, relation: str) -> Subtask:
    return Subtask("place", obj, receptacle, relation)


PARAPHRASES: list[tuple[str, tuple[Subtask, ...]]] = [
    ("find the bread", (Subtask(F, "bread"),)),
    ("Search for the apple", (Subtask(F, "apple"),)),
    ("look for a mug", (Subtask(F, "mug"),)),
    ("locate the vase.", (Subtask(F, "vase"),)),
    ("Identify the kettle!", (Subtask(F, "kettle"),)),
    ("spot the ladle", (Subtask(F, "ladle"),)),
    ("please find the potato", (Subtask(F, "potato"),)),
    ("find the potatoes", (Subtask(F, "potato"),)),
    ("find the shelves", (Subtask(F, "shelf"),)),
    ("find the cupboard", (Subtask(F, "shelf"),)),
    ("find the refrigerator", (Subtask(F, "fridge"),)),
    ("go to the counter", (Subtask(G, "countertop"),)),
    ("move to the kitchen counter", (Subtask(G, "countertop"),)),
    ("head to the countertop", (Subtask(G, "countertop"),)),
    ("walk to the sink", (Subtask(G, "sink"),)),
    ("navigate to the stove", (Subtask(G, "stove"),)),
    ("go back to the dining table", (Subtask(G, "table"),)),
    ("approach the cooker", (Subtask(G, "stove"),)),
    ("get to the plate", (Subtask(G, "plate"),)),
    ("find the bowl and take it", (Subtask(F, "bowl"), Subtask(P, "bowl"))),
    ("find the bowl then grab it", (Subtask(F, "bowl"), Subtask(P, "bowl"))),
    ("find the bowl and then pick it up", (Subtask(F, "bowl"), Subtask(P, "bowl"))),
    ("find the bowl; pick up the bowl", (Subtask(F, "bowl"), Subtask(P, "bowl"))),
    ("Find the bowl. Get it.", (Subtask(F, "bowl"), Subtask(P, "bowl"))),
    ("locate the cups, take them", (Subtask(F, "cup"), Subtask(P, "cup"))),
    ("pick an apple", (Subtask(P, "apple"),)),
    ("pick the apple up", (Subtask(P, "apple"),)),
    ("grab the loaf of bread", (Subtask(P, "bread"),)),
    ("take the coffee mug", (Subtask(P, "mug"),)),
    ("take the bread, go to the fridge, put it inside", BREAD_TO_FRIDGE),
    ("take the bread, go to the fridge, put it in", BREAD_TO_FRIDGE),
    ("take the bread, go to the fridge and drop it", BREAD_TO_FRIDGE),
    ("take the bread and put it into the fridge", (Subtask(P, "bread"), place("bread", "fridge", "in"))),
    ("take the bread and place it inside the refrigerator", (Subtask(P, "bread"), place("bread", "fridge", "in"))),
    ("take the bread and put it inside of the fridge", (Subtask(P, "bread"), place("bread", "fridge", "in"))),
    ("grab the apple, put the apple on the plate", (Subtask(P, "apple"), place("apple", "plate", "on"))),
    ("grab the apple, put it onto the table", (Subtask(P, "apple"), place("apple", "table", "on"))),
    ("grab the apple, set it down on top of the counter", (Subtask(P, "apple"), place("apple", "countertop", "on"))),
    ("grab the apple, leave it on the shelf", (Subtask(P, "apple"), place("apple", "shelf", "on"))),
    ("grab the apple, put down the apple on the stove", (Subtask(P, "apple"), place("apple", "stove", "on"))),
    (
        "grab the apple, go to the sink, and put it down",
        (Subtask(P, "apple"), Subtask(G, "sink"), place("apple", "sink", "on")),
    ),
    ("grab the cup, bring it to the sink", (Subtask(P, "cup"), Subtask(G, "sink"))),
    ("grab the cup, carry it to the table", (Subtask(P, "cup"), Subtask(G, "table"))),
    ("grab the cup, take it to the shelf", (Subtask(P, "cup"), Subtask(G, "shelf"))),
    ("grab the cup, bring the cup to the shelf", (Subtask(P, "cup"), Subtask(G, "shelf"))),
    ("find the fridge and go to it", (Subtask(F, "fridge"), Subtask(G, "fridge"))),
    (
        "first find the vase, next take it, then walk to the table, finally place it on the table please",
        (Subtask(F, "vase"), Subtask(P, "vase"), Subtask(G, "table"), place("vase", "table", "on")),
    ),
    (
        "take the mug, put it in the sink, take the kettle, put it on the stove",
        (Subtask(P, "mug"), place("mug", "sink", "in"), Subtask(P, "kettle"), place("kettle", "stove", "on")),
    ),
    ("FIND THE BREAD, TAKE IT", (Subtask(F, "bread"), Subtask(P, "bread"))),
    ("  find   the  bread ,  take   it  ", (Subtask(F, "bread"), Subtask(P, "bread"))),
]


def test_table_has_at_least_40_paraphrases() -> None:
    assert len({text for text, _ in PARAPHRASES}) >= 40


@pytest.mark.parametrize(("text", "expected"), PARAPHRASES, ids=[text for text, _ in PARAPHRASES])
def test_paraphrase(text: str, expected: tuple[Subtask, ...]) -> None:
    plan = parse_instruction(text)
    assert plan.subtasks == expected
    assert len(plan.stages) == len(expected)
    assert plan.stages[-1] == text.strip().rstrip(".!")
