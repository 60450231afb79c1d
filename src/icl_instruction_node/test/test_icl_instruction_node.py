"""Smoke test of the installed icl_instruction_node (``colcon test``; the full suite is ``make test``)."""
import pytest

from icl_instruction_node.core.parser import PAPER_INSTRUCTION, PAPER_PLAN, parse_instruction
from icl_instruction_node.core.plan import InstructionError, Plan


def test_the_papers_instruction_parses_into_its_plan() -> None:
    plan = parse_instruction(PAPER_INSTRUCTION)
    assert plan == PAPER_PLAN and len(plan.subtasks) == 4
    assert Plan.from_json(plan.to_json()) == plan


def test_an_unknown_verb_is_refused_by_name() -> None:
    with pytest.raises(InstructionError, match="fly"):
        parse_instruction("fly to the moon")
