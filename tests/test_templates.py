"""Instruction templates, held-out pairs and instruction sets (icl_instruction_node.core.templates)."""
from __future__ import annotations

from pathlib import Path

import pytest

from icl_instruction_node.core.catalogue import (
    HOLDS_ONLY,
    PAPER_OBJECTS,
    PAPER_PICKABLE,
    PAPER_RECEPTACLES,
    PICKABLE,
    RECEPTACLES,
    can_hold,
)
from icl_instruction_node.core.parser import PAPER_INSTRUCTION, PAPER_PLAN, parse_instruction
from icl_instruction_node.core.plan import Find, Goto, Pick, Place
from icl_instruction_node.core.templates import (
    DEFAULT_HELDOUT_PAIRS,
    load_instructions,
    pair_name,
    pair_of,
    parse_pairs,
    template_instructions,
    template_pairs,
)


def test_every_template_parses_into_its_four_subtasks() -> None:
    texts = template_instructions(PICKABLE, RECEPTACLES)
    assert len(texts) == len(set(texts)) == sum(can_hold(r, o) for o in PICKABLE for r in RECEPTACLES)
    for text, (item, receptacle) in zip(texts, template_pairs(PICKABLE, RECEPTACLES)):
        plan = parse_instruction(text)
        assert [type(s) for s in plan.subtasks] == [Find, Pick, Goto, Place], text
        assert pair_of(plan) == (item, receptacle)
        assert plan.subtasks[2].object == receptacle and plan.model_text == text


def test_default_templates_are_the_papers_objects_and_say_the_relation_as_the_paper() -> None:
    texts = template_instructions()
    assert len(texts) == len(PAPER_PICKABLE) * len(PAPER_RECEPTACLES)  # none of them is a HOLDS_ONLY receptacle
    assert not set(HOLDS_ONLY) & set(PAPER_RECEPTACLES)
    assert PAPER_INSTRUCTION in texts
    assert "find the cup, take it, go to the sink, and place the cup on it" in texts
    coffee = template_instructions(("cup", "apple"), ("coffee machine",))
    assert coffee == ("find the cup, take it, go to the coffee machine, and place the cup under it",)


def test_default_heldout_pairs_are_templates_and_keep_the_papers_example() -> None:
    assert 4 <= len(DEFAULT_HELDOUT_PAIRS) <= 6
    assert set(DEFAULT_HELDOUT_PAIRS) <= set(template_pairs())
    assert not any(receptacle == "fridge" and item in PAPER_OBJECTS for item, receptacle in DEFAULT_HELDOUT_PAIRS)
    assert parse_pairs(",".join(map(pair_name, DEFAULT_HELDOUT_PAIRS))) == DEFAULT_HELDOUT_PAIRS


def test_parse_pairs() -> None:
    assert parse_pairs("apple:sink, mug : shelf") == (("apple", "sink"), ("mug", "shelf"))
    assert parse_pairs(["apple:sink"]) == (("apple", "sink"),)
    assert parse_pairs("") == ()
    assert parse_pairs("cup:coffee machine", PICKABLE, RECEPTACLES) == (("cup", "coffee machine"),)


@pytest.mark.parametrize(("spec", "message"), [
    ("apple", "malformed pair 'apple'"),
    ("apple:sink:table", "malformed pair"),
    ("apple:", "malformed pair"),
    ("apple:sink,", "malformed pair ''"),
    ("pear:sink", "unknown object 'pear'"),
    ("apple:sinks", "unknown receptacle 'sinks'"),
    ("pot:stove", "unknown object 'pot'"),  # a Table I object: not in the default (paper) sets
    ("apple:sink,apple:sink", "'apple:sink' given twice"),
])
def test_bad_pairs_are_errors_naming_them(spec: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        parse_pairs(spec)


def test_a_pair_no_template_produces_is_an_error() -> None:
    with pytest.raises(ValueError, match="'mug:fruit bowl': the fruit bowl cannot hold the mug"):
        parse_pairs("mug:fruit bowl", PICKABLE, RECEPTACLES)


def test_pair_of_a_plan_that_places_nothing_is_an_error() -> None:
    with pytest.raises(ValueError, match="places nothing"):
        pair_of(parse_instruction("find the apple, take it"))


def test_instruction_sets() -> None:
    templates = load_instructions("templates")
    assert [plan.text for plan in templates] == list(template_instructions())
    paper = load_instructions("paper")
    assert [pair_of(plan) for plan in paper] == [(item, "fridge") for item in PAPER_OBJECTS]
    assert PAPER_PLAN in paper


def test_instruction_file(tmp_path: Path) -> None:
    path = tmp_path / "mine.txt"
    path.write_text("# my kitchen\n\nFind the apple, take it, go to the sink, and put it in the sink.\n"
                    "  find the mug, take it, go to the shelf, and place the mug on it  \n", encoding="utf-8")
    plans = load_instructions(str(path))
    assert [pair_of(plan) for plan in plans] == [("apple", "sink"), ("mug", "shelf")]


@pytest.mark.parametrize(("content", "message"), [
    ("", "is empty"),
    ("# only a comment\n\n", "is empty"),
    ("find the apple\nslice the apple\n", r"bad\.txt:2: unsupported verb 'slice'"),
])
def test_bad_instruction_files_are_errors_naming_the_problem(tmp_path: Path, content: str, message: str) -> None:
    path = tmp_path / "bad.txt"
    path.write_text(content, encoding="utf-8")
    with pytest.raises(ValueError, match=message):
        load_instructions(str(path))


def test_a_missing_or_binary_instruction_file_is_an_error_naming_it(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"instruction file '.*nowhere\.txt' does not exist"):
        load_instructions(str(tmp_path / "nowhere.txt"))
    binary = tmp_path / "binary.txt"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ValueError, match="cannot be read as UTF-8"):
        load_instructions(str(binary))
