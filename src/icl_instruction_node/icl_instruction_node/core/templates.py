"""Instruction templates, held-out (object, receptacle) pairs and instruction sets (no ROS).

A template is the paper's four-clause task over any object and receptacle the world supports:
"find the X, take it, go to the R, and place the X <relation>", rendered from its subtasks (so
the relation is said as the parser and the curriculum stages say it: "inside", "on it", "under
it") and parsed back by :func:`~icl_instruction_node.core.parser.parse_instruction`. Which X may
go on which R is the catalogue's :func:`~icl_instruction_node.core.catalogue.can_hold`.

The default sets are the paper's 9 pickable objects and 7 receptacles (the objects experiment's
world); Table I's objects are added by passing them (``PICKABLE``, ``RECEPTACLES``), to the
templates and to :func:`parse_pairs` alike.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

from icl_instruction_node.core.catalogue import (
    PAPER_OBJECTS,
    PAPER_PICKABLE,
    PAPER_RECEPTACLES,
    can_hold,
    place_relation,
)
from icl_instruction_node.core.parser import PAPER_PLAN, parse_instruction
from icl_instruction_node.core.plan import Find, Goto, InstructionError, Pick, Place, Plan

#: (object, receptacle): what a template carries where.
Pair = tuple[str, str]

#: Pairs kept out of training by default: each object and receptacle of one of them is still
#: trained with other partners, so the pair tests composition, not a new word. None is an
#: (bowl | bread | vase, fridge) pair: the paper's example stays in distribution.
DEFAULT_HELDOUT_PAIRS: tuple[Pair, ...] = (
    ("apple", "sink"), ("mug", "shelf"), ("potato", "stove"), ("cup", "table"), ("ladle", "countertop"),
    ("bowl", "plate"),
)

#: The instruction-set keywords of :func:`load_instructions` (anything else is a file path).
INSTRUCTION_SETS: tuple[str, ...] = ("templates", "paper")


def template_plan(item: str, receptacle: str) -> Plan:
    """The plan "find the ITEM, take it, go to the RECEPTACLE, and place the ITEM <relation>";
    an item the receptacle cannot hold, or an unknown name, is an :class:`InstructionError`."""
    return Plan.of((Find(item), Pick(item), Goto(receptacle), Place(item, receptacle, place_relation(receptacle))))


def template_pairs(objects: Sequence[str] = PAPER_PICKABLE,
                   receptacles: Sequence[str] = PAPER_RECEPTACLES) -> tuple[Pair, ...]:
    """Every (object, receptacle) pair of ``objects`` x ``receptacles`` the receptacle can hold,
    objects first."""
    return tuple((item, receptacle) for item in objects for receptacle in receptacles if can_hold(receptacle, item))


def template_instructions(objects: Sequence[str] = PAPER_PICKABLE,
                          receptacles: Sequence[str] = PAPER_RECEPTACLES) -> tuple[str, ...]:
    """The text of every template over ``objects`` and ``receptacles`` (see the module docstring)."""
    return tuple(template_plan(item, receptacle).text for item, receptacle in template_pairs(objects, receptacles))


def pair_of(plan: Plan) -> Pair:
    """(the plan's first-named object, the receptacle of its last place); a plan that places
    nothing is a ``ValueError`` naming it."""
    places = [subtask for subtask in plan.subtasks if isinstance(subtask, Place)]
    if not places:
        raise ValueError(f"instruction {plan.text!r} places nothing, so it has no (object, receptacle) pair")
    return plan.subtasks[0].object, places[-1].receptacle


def pair_name(pair: Pair) -> str:
    """``"object:receptacle"``, the form :func:`parse_pairs` reads (and a config stores)."""
    return f"{pair[0]}:{pair[1]}"


def parse_pairs(spec: str | Sequence[str], objects: Sequence[str] = PAPER_PICKABLE,
                receptacles: Sequence[str] = PAPER_RECEPTACLES) -> tuple[Pair, ...]:
    """Pairs from ``"apple:sink,mug:shelf"`` (or a sequence of ``"object:receptacle"`` strings).

    Each pair must be one a template over ``objects`` and ``receptacles`` produces; a malformed
    entry, an unknown name, a pair no template produces or one given twice is a ``ValueError``
    naming it. An empty spec is no pairs.
    """
    if isinstance(spec, str):
        spec = spec.split(",") if spec.strip() else []
    supported = set(template_pairs(objects, receptacles))
    pairs: list[Pair] = []
    for entry in spec:
        pair = _pair(entry, objects, receptacles)
        if pair not in supported:
            raise ValueError(f"held-out pair {entry.strip()!r}: the {pair[1]} cannot hold the {pair[0]}, "
                             f"so no template produces it")
        if pair in pairs:
            raise ValueError(f"held-out pair {entry.strip()!r} given twice")
        pairs.append(pair)
    return tuple(pairs)


def _pair(entry: object, objects: Sequence[str], receptacles: Sequence[str]) -> Pair:
    """One ``"object:receptacle"`` entry, its names checked against ``objects`` / ``receptacles``."""
    parts = entry.split(":") if isinstance(entry, str) else []
    if len(parts) != 2 or not all(part.strip() for part in parts):
        raise ValueError(f"malformed pair {entry!r}; write object:receptacle, e.g. apple:sink")
    item, receptacle = (part.strip() for part in parts)
    if item not in objects:
        raise ValueError(f"unknown object {item!r} in pair {entry.strip()!r}; supported: {', '.join(objects)}")
    if receptacle not in receptacles:
        raise ValueError(f"unknown receptacle {receptacle!r} in pair {entry.strip()!r}; "
                         f"supported: {', '.join(receptacles)}")
    return item, receptacle


#: Largest instruction file read (about 10 000 instructions).
MAX_INSTRUCTION_FILE_BYTES = 1 << 20


def load_instructions(spec: str) -> tuple[Plan, ...]:
    """The plans of an instruction set: ``"templates"`` (every template), ``"paper"`` (the paper's
    instruction over bowl, bread and vase) or the path of a UTF-8 text file, one instruction a line
    (blank lines and ``#`` comments skipped).

    A missing file, a line that does not parse (named by file and line number) or an empty set is
    a ``ValueError``.
    """
    if spec == "templates":
        plans = tuple(template_plan(item, receptacle) for item, receptacle in template_pairs())
    elif spec == "paper":
        plans = tuple(PAPER_PLAN.retarget(item) for item in PAPER_OBJECTS)
    else:
        plans = _instruction_file(Path(spec))
    if not plans:
        raise ValueError(f"instruction set {spec!r} is empty")
    return plans


def _instruction_file(path: Path) -> tuple[Plan, ...]:
    """The plans of an instruction file (see :func:`load_instructions`)."""
    try:
        with path.open("rb") as stream:
            data = stream.read(MAX_INSTRUCTION_FILE_BYTES + 1)  # bounded: /dev/zero or a huge file is refused
        if len(data) > MAX_INSTRUCTION_FILE_BYTES:
            raise ValueError(f"instruction file {str(path)!r:.200} is larger than {MAX_INSTRUCTION_FILE_BYTES} bytes")
        lines = data.decode("utf-8").splitlines()
    except FileNotFoundError:
        raise ValueError(f"instruction file {str(path)!r} does not exist (or use one of: "
                         f"{', '.join(INSTRUCTION_SETS)})") from None
    except (OSError, UnicodeDecodeError) as error:
        raise ValueError(f"instruction file {str(path)!r} cannot be read as UTF-8 text: {error}") from None
    plans = []
    for number, line in enumerate(lines, start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        try:
            plans.append(parse_instruction(text))
        except InstructionError as error:
            raise ValueError(f"{path}:{number}: {error}") from None
    return tuple(plans)
