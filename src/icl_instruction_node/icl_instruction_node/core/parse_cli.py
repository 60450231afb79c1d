"""``icl parse "<instruction>"``: print an instruction's plan without ROS.

Prints the plan as JSON (``--stages``: the curriculum stage texts, one per line). Exit code 0,
or 1 with the parser's message on stderr when the instruction does not parse.
"""
from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

from icl_instruction_node.core.parser import parse_instruction
from icl_instruction_node.core.plan import InstructionError, Plan


def format_plan(plan: Plan, stages_only: bool) -> str:
    """The plan as indented JSON, or its stage texts one per line."""
    return "\n".join(plan.stages) if stages_only else json.dumps(plan.to_dict(), indent=2)


def add_output_options(parser: argparse.ArgumentParser) -> None:
    """The ``--stages`` option shared by ``icl parse`` and ``icl instruct``."""
    parser.add_argument("--stages", action="store_true", help="print the stage texts, one per line, instead of JSON")


def main(argv: Sequence[str] | None = None) -> int:
    """Parse the instruction given on the command line and print its plan."""
    parser = argparse.ArgumentParser(prog="icl parse", description="Print the plan of an instruction (no ROS).")
    parser.add_argument("instruction", nargs="+", help="the instruction (words are joined with spaces)")
    add_output_options(parser)
    args = parser.parse_args(argv)
    try:
        plan = parse_instruction(" ".join(args.instruction))
    except InstructionError as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    print(format_plan(plan, args.stages))
    return 0


if __name__ == "__main__":
    sys.exit(main())
