"""Instruction text -> :class:`~icl_instruction_node.core.plan.Plan` (no ROS).

An instruction is split into clauses at commas (and ``; . ! ?``) and at the words "and" and
"then"; each clause is one subtask (:mod:`~icl_instruction_node.core.subtasks`):
``<verb phrase> <object> [<relation> <receptacle>]``. The plan keeps the text as written; its
stage texts are rendered from the subtasks, so paraphrases of one task get the same canonical
stages (the paper's Table II for :data:`PAPER_INSTRUCTION`), and each stage text parses back to
its stage's subtasks.

Semantics (the task verifier relies on them):

* "it"/"them" is the last named object; in a place or bring clause it is the object in hand.
* pick needs a pickable object and an empty hand; place and bring need the object in hand.
* place without a receptacle uses the last find/goto target that is a receptacle; the relation
  comes from the word ("in"/"inside"/"into" -> in, "on"/"onto" -> on), else from
  :func:`~icl_instruction_node.core.catalogue.place_relation`.
* anything the parser does not understand is an :class:`InstructionError` naming it.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from typing import TypeVar

from icl_instruction_node.core.catalogue import ALL_OBJECTS, PICKABLE, RECEPTACLES, place_relation
from icl_instruction_node.core.plan import (
    MAX_TEXT_LENGTH,
    SUBTASK_TYPES,
    Goto,
    InstructionError,
    Pick,
    Place,
    Plan,
    Subtask,
)
from icl_instruction_node.core.synonyms import (
    CARRY_PICK_VERBS,
    DETERMINERS,
    LEADING_FILLERS,
    OBJECT_FORMS,
    PICK_PARTICLE,
    PLACE_PARTICLE,
    PRONOUNS,
    RELATION_PHRASES,
    SEPARATOR_WORDS,
    TRAILING_FILLERS,
    UNSUPPORTED_OBJECT_FORMS,
    UNSUPPORTED_RELATIONS,
    Phrase,
    describe_verbs,
    verb_phrase_table,
)

#: Longest instruction accepted, in characters (the plan's cap on its text).
MAX_LENGTH = MAX_TEXT_LENGTH
_SEPARATORS = re.compile(
    r"\s*(?:(?:[,;.!?]|\b(?:" + "|".join(SEPARATOR_WORDS) + r")\b)\s*)+", re.IGNORECASE
)
_ALLOWED_CHARACTER = re.compile(r"[A-Za-z0-9\s,;.!?'-]")
_JSON_OPENERS = "{[\""
_VERB_PHRASES = verb_phrase_table()
#: Words that end an object phrase.
_BOUNDARY_WORDS = frozenset(
    {"to", PICK_PARTICLE, PLACE_PARTICLE} | {p[0] for p in RELATION_PHRASES} | {p[0] for p in UNSUPPORTED_RELATIONS}
)
#: Words that start an object phrase (a clause starting with one has no verb).
_OBJECT_START_WORDS = DETERMINERS | PRONOUNS | {p[0] for p in (*OBJECT_FORMS, *UNSUPPORTED_OBJECT_FORMS)}
_RELATION_WORDS = ", ".join(" ".join(phrase) for phrase in RELATION_PHRASES)
_PATTERNS = {
    "find": "find <object>",
    "goto": "go to <object>",
    "pick": "take <object> (or: pick <object> up)",
    "bring": "bring it to <object>",
    "place": "place <object> [in|on <receptacle>]",
}
V = TypeVar("V")
_LONGEST_PHRASE = max(len(p) for p in (*_VERB_PHRASES, *RELATION_PHRASES))


@dataclass
class _Context:
    """What earlier clauses established: the referent of "it", the hand, the last receptacle."""

    last_named: str | None = None
    held: str | None = None
    last_receptacle: str | None = None


@dataclass(frozen=True)
class _Clause:
    """One clause: its original text, its verb, the verb's words and the words after them."""

    text: str
    verb: str
    phrase: tuple[str, ...]
    rest: list[str]

    @property
    def where(self) -> str:
        """The words "in clause '<text>'" for error messages."""
        return f"in clause {self.text!r}"

    def unexpected(self, tail: list[str]) -> InstructionError:
        """Words after the part of the clause the verb's pattern accounts for."""
        words, pattern = " ".join(tail), _PATTERNS[self.verb]
        return InstructionError(f"unexpected words {words!r} {self.where}; a {self.verb} step reads '{pattern}'")


def parse_instruction(text: str) -> Plan:
    """Parse an instruction into a plan; raise :class:`InstructionError` naming what is wrong."""
    _check_text(text)
    spans = _clause_spans(text)
    if not spans:
        raise InstructionError(f"instruction {text.strip()!r} has no steps; start with a verb, e.g. 'find the bread'")
    context = _Context()
    return Plan(text.strip(), tuple(_parse_clause(text[start:end], context) for start, end in spans))


def check_length(text: str) -> None:
    """Refuse an instruction over :data:`MAX_LENGTH` characters (the first check of every parse)."""
    if len(text) > MAX_LENGTH:
        raise InstructionError(f"instruction too long: {len(text)} characters; the limit is {MAX_LENGTH}")


def _check_text(text: object) -> None:
    """Reject what is not plain English text before looking at words."""
    if not isinstance(text, str):
        raise InstructionError(f"an instruction must be text (str), got {type(text).__name__}")
    check_length(text)
    stripped = text.strip()
    if not stripped:
        raise InstructionError("empty instruction; give a task such as 'find the bread, take it'")
    if stripped[0] in _JSON_OPENERS:
        raise InstructionError(
            f"instruction looks like JSON (starts with {stripped[0]!r}); send the plain text, "
            "e.g. 'find the bread, take it'"
        )
    for position, character in enumerate(text):
        if ord(character) > 127:
            raise InstructionError(
                f"unsupported character {ascii(character)} (U+{ord(character):04X}) at position {position}; "
                "instructions are plain ASCII English text"
            )
        if not _ALLOWED_CHARACTER.fullmatch(character):
            raise InstructionError(
                f"unsupported character {character!r} at position {position}; "
                "allowed: letters, digits, spaces and , ; . ! ? ' -"
            )


def _clause_spans(text: str) -> list[tuple[int, int]]:
    """(start, end) of each non-empty clause between separators, surrounding spaces excluded."""
    spans, start = [], 0
    for separator in (*_SEPARATORS.finditer(text), None):
        end = separator.start() if separator else len(text)
        clause = text[start:end]
        if clause.strip():
            leading = len(clause) - len(clause.lstrip())
            spans.append((start + leading, start + len(clause.rstrip())))
        if separator:
            start = separator.end()
    return spans


def _longest_prefix(words: list[str], table: dict[Phrase, V]) -> tuple[V | None, int]:
    """The value of the longest phrase of ``table`` that ``words`` starts with, and its length."""
    for length in range(min(len(words), _LONGEST_PHRASE), 0, -1):
        value = table.get(tuple(words[:length]))
        if value is not None:
            return value, length
    return None, 0


def _parse_clause(text: str, context: _Context) -> Subtask:
    """One clause -> one subtask, updating ``context``."""
    words = text.lower().split()
    while words and words[0] in LEADING_FILLERS:
        words = words[1:]
    while words and words[-1] in TRAILING_FILLERS:
        words = words[:-1]
    verb, length = _longest_prefix(words, _VERB_PHRASES)
    if verb is None:
        if not words or words[0] in _OBJECT_START_WORDS:
            raise InstructionError(f"clause {text!r} has no verb; start each step with one of: {describe_verbs()}")
        raise InstructionError(f"unsupported verb {words[0]!r} in clause {text!r}; supported: {describe_verbs()}")
    phrase, rest = tuple(words[:length]), words[length:]
    if verb == "pick" and len(phrase) == 1 and phrase[0] in CARRY_PICK_VERBS and "to" in rest:
        verb = "bring"
    return _PARSERS[verb](_Clause(text, verb, phrase, rest), context)


def _split_object(words: list[str]) -> tuple[list[str], list[str]]:
    """Split ``words`` into the object phrase and what follows it (from the first boundary word)."""
    for index, word in enumerate(words):
        if word in _BOUNDARY_WORDS:
            return words[:index], words[index:]
    return words, []


def _resolve(phrase: list[str], clause: _Clause, referent: str | None) -> str:
    """The catalogue name an object phrase names; ``referent`` is what "it"/"them" means here."""
    if len(phrase) == 1 and phrase[0] in PRONOUNS:
        if referent is None:
            raise InstructionError(f"{phrase[0]!r} {clause.where} refers to nothing; name an object before it")
        return referent
    while phrase and phrase[0] in DETERMINERS:
        phrase = phrase[1:]
    if not phrase:
        raise InstructionError(f"no object named {clause.where}; supported: {', '.join(ALL_OBJECTS)}")
    key = tuple(phrase)
    if key in OBJECT_FORMS:
        return OBJECT_FORMS[key]
    name = UNSUPPORTED_OBJECT_FORMS.get(key, " ".join(phrase))
    raise InstructionError(f"unsupported object {name!r} {clause.where}; supported: {', '.join(ALL_OBJECTS)}")


def _visited(target: str, context: _Context) -> str:
    """Record a find/goto target (the new referent of "it"; a receptacle for later places)."""
    context.last_named = target
    if target in RECEPTACLES:
        context.last_receptacle = target
    return target


def _parse_visit(clause: _Clause, context: _Context) -> Subtask:
    """``find <object>`` / ``go to <object>``."""
    phrase, tail = _split_object(clause.rest)
    if tail:
        raise clause.unexpected(tail)
    return SUBTASK_TYPES[clause.verb](_visited(_resolve(phrase, clause, context.last_named), context))


def _parse_pick(clause: _Clause, context: _Context) -> Subtask:
    """``take <object>`` / ``pick <object> up``."""
    phrase, tail = _split_object(clause.rest)
    if tail and not (clause.phrase == ("pick",) and tail == [PICK_PARTICLE]):
        raise clause.unexpected(tail)
    target = _resolve(phrase, clause, context.last_named)
    context.last_named = target
    if target not in PICKABLE:
        raise InstructionError(f"cannot pick up {target!r} {clause.where}; pickable: {', '.join(PICKABLE)}")
    if context.held is not None:
        raise InstructionError(
            f"cannot pick up {target!r} {clause.where} while holding {context.held!r}; place it first"
        )
    context.held = target
    return Pick(target)


def _held_object(phrase: list[str], clause: _Clause, context: _Context) -> str:
    """The object a place/bring clause moves; it must be the one in hand."""
    target = _resolve(phrase, clause, context.held or context.last_named)
    context.last_named = target
    action = "bring" if clause.verb == "bring" else "place"
    if target not in PICKABLE:
        raise InstructionError(f"cannot {action} {target!r} {clause.where}; movable: {', '.join(PICKABLE)}")
    if target != context.held:
        holding = f"the robot holds {context.held!r}" if context.held else "pick it up first"
        raise InstructionError(f"cannot {action} {target!r} {clause.where}: it is not in hand ({holding})")
    return target


def _parse_bring(clause: _Clause, context: _Context) -> Subtask:
    """``bring <held object> to <object>`` -> goto the destination."""
    phrase, tail = _split_object(clause.rest)
    if tail[:1] != ["to"]:
        raise clause.unexpected(tail) if tail else InstructionError(f"no destination {clause.where}; say 'to <object>'")
    _held_object(phrase, clause, context)
    destination, extra = _split_object(tail[1:])
    if extra:
        raise clause.unexpected(extra)
    return Goto(_visited(_resolve(destination, clause, context.last_named), context))


def _parse_place(clause: _Clause, context: _Context) -> Subtask:
    """``place <held object> [down] [<relation> [<receptacle>]]``."""
    phrase, tail = _split_object(clause.rest)
    target = _held_object(phrase, clause, context)
    if tail[:1] == [PLACE_PARTICLE]:
        tail = tail[1:]
    relation, length = _longest_prefix(tail, RELATION_PHRASES)
    unsupported = next((p for p in UNSUPPORTED_RELATIONS if len(p) > length and tuple(tail[: len(p)]) == p), None)
    if unsupported is not None:
        raise InstructionError(
            f"unsupported relation {' '.join(unsupported)!r} {clause.where}; supported: {_RELATION_WORDS}"
        )
    if tail and relation is None:
        raise clause.unexpected(tail)
    receptacle_phrase, extra = _split_object(tail[length:])
    if extra:
        raise clause.unexpected(extra)
    receptacle = _receptacle(receptacle_phrase, clause, context)
    context.held = None
    return Place(target, receptacle, relation or place_relation(receptacle))


def _receptacle(phrase: list[str], clause: _Clause, context: _Context) -> str:
    """The named receptacle, or the last find/goto receptacle when none is named."""
    if phrase:
        receptacle = _resolve(phrase, clause, context.last_receptacle)
        context.last_named = receptacle
    elif context.last_receptacle is None:
        raise InstructionError(
            f"no receptacle named {clause.where} and none was found or visited before; "
            f"say where, e.g. 'in the fridge'; receptacles: {', '.join(RECEPTACLES)}"
        )
    else:
        receptacle = context.last_receptacle
    if receptacle not in RECEPTACLES:
        raise InstructionError(
            f"cannot place anything in or on {receptacle!r} {clause.where}; receptacles: {', '.join(RECEPTACLES)}"
        )
    return receptacle


_PARSERS = {
    "find": _parse_visit,
    "goto": _parse_visit,
    "pick": _parse_pick,
    "bring": _parse_bring,
    "place": _parse_place,
}


#: The paper's example instruction (Table II) and its plan; every package takes them from here.
PAPER_INSTRUCTION = "find the bread, take it, go to the fridge, and place the bread inside"
PAPER_PLAN = parse_instruction(PAPER_INSTRUCTION)
