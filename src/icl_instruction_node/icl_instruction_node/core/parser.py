"""Instruction text -> :class:`~icl_instruction_node.core.plan.Plan` (no ROS).

An instruction is split into clauses at commas (and ``; . ! ?``) and at the words "and" and
"then"; each clause is one subtask (:mod:`~icl_instruction_node.core.subtasks`):
``<verb phrase> <object> [<relation> <receptacle>]``. The plan keeps the text as written; its
stage texts are rendered from the subtasks, so paraphrases of one task get the same canonical
stages (the paper's Table II for :data:`PAPER_INSTRUCTION`), and each stage text parses back to
its stage's subtasks.

Semantics (the task verifier relies on them):

* "it"/"them" is the last named object; in a place, bring, fill or wash clause, and as what a
  pour pours, it is the object in hand (else the last named one).
* pick and take-out need an empty hand; fill, wash and pour take their object (a pour: its
  source) in hand, so the hand must be empty or hold it already; bring needs the object in hand;
  place needs it in hand, or an empty hand right after the clause that named it (the place then
  picks it up: "find a mug, and place it under the coffee dispenser").
* place without a receptacle uses the last named receptacle; the relation comes from the word
  ("in"/"inside"/"into" -> in, "on"/"onto" -> on, "under"/"beneath" -> under, only for the coffee
  machine), else from :func:`~icl_instruction_node.core.catalogue.place_relation`.
* a pour of a substance pours from the object in hand if it pours that substance, else from the
  substance's :func:`~icl_instruction_node.core.catalogue.default_source`; take-out without a
  container uses the last named openable.
* a verb the object cannot take ("fill the bread", "open the table") and anything else the parser
  does not understand is an :class:`InstructionError` naming it.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from typing import TypeVar

from icl_instruction_node.core.catalogue import (
    ALL_OBJECTS,
    OPENABLE,
    PICKABLE,
    POUR_SOURCES,
    POUR_TARGETS,
    RECEPTACLES,
    WATER,
    WATER_TAP,
    default_source,
    place_relation,
    pour_substance,
)
from icl_instruction_node.core.plan import (
    MAX_TEXT_LENGTH,
    SUBTASK_TYPES,
    Fill,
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
from icl_instruction_node.core.subtasks import place_relations
from icl_instruction_node.core.synonyms import (
    BARE_SWITCH_VERBS,
    CARRY_PICK_VERBS,
    DETERMINERS,
    FROM_WORD,
    LEADING_FILLERS,
    OBJECT_FORMS,
    OUT_PICK_VERBS,
    PICK_PARTICLE,
    PLACE_PARTICLE,
    PRONOUNS,
    RELATION_PHRASES,
    SEPARATOR_WORDS,
    SUBSTANCE_FORMS,
    SWITCH_PARTICLE,
    TAKE_OUT_PARTICLE,
    TAKE_OUT_TAILS,
    TAP_WORDS,
    TRAILING_FILLERS,
    UNSUPPORTED_OBJECT_FORMS,
    UNSUPPORTED_RELATIONS,
    WITH_WORD,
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
    {"to", PICK_PARTICLE, PLACE_PARTICLE, SWITCH_PARTICLE, TAKE_OUT_PARTICLE, WITH_WORD, FROM_WORD} | TAP_WORDS
    | {p[0] for p in RELATION_PHRASES} | {p[0] for p in UNSUPPORTED_RELATIONS}
)
#: Words that start an object phrase (a clause starting with one has no verb).
_OBJECT_START_WORDS = DETERMINERS | PRONOUNS | {p[0] for p in (*OBJECT_FORMS, *UNSUPPORTED_OBJECT_FORMS)}
_RELATION_WORDS = ", ".join(" ".join(phrase) for phrase in RELATION_PHRASES)
_PATTERNS = {
    "find": "find <object>",
    "goto": "go to <object>",
    "pick": "take <object> (or: pick <object> up)",
    "bring": "bring it to <object>",
    "place": "place <object> [in|on|under <receptacle>]",
    "open": "open <object>",
    "switch_on": "turn on <object> (or: turn <object> on)",
    "fill": "fill <object> [with water] [at the sink]",
    "pour": "pour water|cereal|milk [from <source>] into <container> (or: pour <source> into <container>)",
    "wash": "wash <object> [in the sink]",
    "take_out": "take <object> out [of <container>] (or: take out <object>, remove <object> [from <container>])",
}
#: What each verb says in an impossible-pair error, and what it calls the objects it accepts
#: (its subtask class's ``allowed_objects``).
_CANNOT = {
    "open": ("open", "openable"),
    "switch_on": ("switch on", "switchable"),
    "fill": ("fill", "fillable"),
    "pour": ("pour from", "pourable"),
    "wash": ("wash", "washable"),
    "take_out": ("take out", "pickable"),
}
_TAKE_OUT_TAILS: dict[Phrase, Phrase] = {tail: tail for tail in TAKE_OUT_TAILS}
V = TypeVar("V")
_LONGEST_PHRASE = max(len(p) for p in (*_VERB_PHRASES, *RELATION_PHRASES, *TAKE_OUT_TAILS))


@dataclass
class _Context:
    """What earlier clauses established: the referent of "it", the hand, the last receptacle and openable."""

    last_named: str | None = None
    held: str | None = None
    last_receptacle: str | None = None
    last_openable: str | None = None

    @property
    def in_hand_or_named(self) -> str | None:
        """What "it" means for a verb that acts on the object in hand: that object, else the last named."""
        return self.held or self.last_named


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
    elif verb == "pick" and len(phrase) == 1 and phrase[0] in OUT_PICK_VERBS and TAKE_OUT_PARTICLE in rest:
        verb = "take_out"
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
    """Record a named target (the new referent of "it"; a receptacle for later places, an
    openable for later take-outs)."""
    context.last_named = target
    if target in RECEPTACLES:
        context.last_receptacle = target
    if target in OPENABLE:
        context.last_openable = target
    return target


def _require(target: str, clause: _Clause) -> str:
    """``target`` when the clause's verb can act on it, else the error naming both (``_CANNOT``)."""
    (doing, kind), allowed = _CANNOT[clause.verb], SUBTASK_TYPES[clause.verb].allowed_objects
    if target not in allowed:
        raise InstructionError(f"cannot {doing} {target!r} {clause.where}; {kind}: {', '.join(allowed)}")
    return target


def _take_in_hand(target: str, clause: _Clause, context: _Context, doing: str, again: bool) -> None:
    """The robot picks ``target`` up (``again``: or already holds it); holding anything else is an error."""
    if context.held is not None and not (again and context.held == target):
        raise InstructionError(
            f"cannot {doing} {target!r} {clause.where} while holding {context.held!r}; place it first"
        )
    context.held = target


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
    _take_in_hand(target, clause, context, "pick up", again=False)
    return Pick(target)


def _held_object(phrase: list[str], clause: _Clause, context: _Context) -> str:
    """The object a place/bring clause moves: the one in hand, or (place) the one the clause
    before named, with an empty hand (the place picks it up)."""
    named_before = context.last_named
    target = _resolve(phrase, clause, context.in_hand_or_named)
    context.last_named = target
    action = "bring" if clause.verb == "bring" else "place"
    if target not in PICKABLE:
        raise InstructionError(f"cannot {action} {target!r} {clause.where}; movable: {', '.join(PICKABLE)}")
    picked_on_the_way = action == "place" and context.held is None and target == named_before
    if target != context.held and not picked_on_the_way:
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
    if relation is not None and relation not in place_relations(receptacle):
        raise InstructionError(f"unsupported relation {' '.join(tail[:length])!r} for {receptacle!r} {clause.where}; "
                               f"supported: {', '.join(place_relations(receptacle))}")
    context.held = None
    return Place(target, receptacle, relation or place_relation(receptacle))


def _receptacle(phrase: list[str], clause: _Clause, context: _Context) -> str:
    """The named receptacle, or the last named receptacle when none is named."""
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


def _parse_open(clause: _Clause, context: _Context) -> Subtask:
    """``open <object>``."""
    phrase, tail = _split_object(clause.rest)
    if tail:
        raise clause.unexpected(tail)
    return Open(_visited(_require(_resolve(phrase, clause, context.last_named), clause), context))


def _parse_switch_on(clause: _Clause, context: _Context) -> Subtask:
    """``turn on <object>`` / ``turn <object> on`` (also "switch")."""
    phrase, tail = _split_object(clause.rest)
    if clause.phrase in BARE_SWITCH_VERBS:
        if tail[:1] != [SWITCH_PARTICLE]:
            raise InstructionError(f"{clause.phrase[0]!r} without {SWITCH_PARTICLE!r} {clause.where}; "
                                   f"a switch_on step reads '{_PATTERNS['switch_on']}'")
        tail = tail[1:]
    if tail:
        raise clause.unexpected(tail)
    return SwitchOn(_visited(_require(_resolve(phrase, clause, context.last_named), clause), context))


def _substance(words: list[str]) -> str | None:
    """The substance ``words`` name ("water", "some milk"), or None."""
    while words and words[0] in DETERMINERS:
        words = words[1:]
    return SUBSTANCE_FORMS.get(tuple(words))


def _at_the_tap(tail: list[str], clause: _Clause) -> None:
    """Accept nothing, or "in/at the sink", after a fill or wash."""
    if not tail:
        return
    if tail[0] not in TAP_WORDS:
        raise clause.unexpected(tail)
    place, extra = _split_object(tail[1:])
    if extra:
        raise clause.unexpected(extra)
    if _resolve(place, clause, WATER_TAP) != WATER_TAP:
        raise InstructionError(f"{clause.verb} happens at the {WATER_TAP} {clause.where}, "
                               f"not at {' '.join(place)!r}; say 'in the {WATER_TAP}' or nothing")


def _parse_fill(clause: _Clause, context: _Context) -> Subtask:
    """``fill <object> [up] [with water] [at the sink]``: the object is taken in hand."""
    phrase, tail = _split_object(clause.rest)
    target = _require(_resolve(phrase, clause, context.in_hand_or_named), clause)
    if tail[:1] == [PICK_PARTICLE]:
        tail = tail[1:]
    if tail[:1] == [WITH_WORD]:
        what, tail = _split_object(tail[1:])
        if _substance(what) != WATER:
            raise InstructionError(f"cannot fill {target!r} with {' '.join(what)!r} {clause.where}; "
                                   f"the {WATER_TAP} fills with {WATER} only")
    _at_the_tap(tail, clause)
    _take_in_hand(target, clause, context, "fill", again=True)
    return Fill(_visited(target, context))


def _parse_wash(clause: _Clause, context: _Context) -> Subtask:
    """``wash <object> [in the sink]``: the object is taken in hand."""
    phrase, tail = _split_object(clause.rest)
    target = _require(_resolve(phrase, clause, context.in_hand_or_named), clause)
    _at_the_tap(tail, clause)
    _take_in_hand(target, clause, context, "wash", again=True)
    return Wash(_visited(target, context))


def _pour_source(substance: str | None, source: str | None, clause: _Clause, context: _Context) -> str:
    """What a pour pours from: the named source, else the held object if it pours ``substance``,
    else the substance's default source."""
    if source is None:
        held = context.held
        source = held if held in POUR_SOURCES and pour_substance(held) == substance else default_source(substance)
    elif substance is not None and pour_substance(source) != substance:
        raise InstructionError(f"cannot pour {substance} from {source!r} {clause.where}: "
                               f"it pours {pour_substance(source)}")
    _take_in_hand(source, clause, context, "pour from", again=True)
    return source


def _parse_pour(clause: _Clause, context: _Context) -> Subtask:
    """``pour <substance> [from <source>] into <container>`` / ``pour <source> into <container>``."""
    what, tail = _split_object(clause.rest)
    substance, source = _substance(what), None
    if substance is None:
        source = _require(_resolve(what, clause, context.in_hand_or_named), clause)
    elif tail[:1] == [FROM_WORD]:
        named, tail = _split_object(tail[1:])
        source = _require(_resolve(named, clause, context.in_hand_or_named), clause)
    relation, length = _longest_prefix(tail, RELATION_PHRASES)
    if relation != "in":
        raise clause.unexpected(tail) if tail else InstructionError(
            f"no container to pour into {clause.where}; say 'into <container>'")
    container, extra = _split_object(tail[length:])
    if extra:
        raise clause.unexpected(extra)
    target = _resolve(container, clause, context.last_named)
    if target not in POUR_TARGETS:
        raise InstructionError(f"cannot pour into {target!r} {clause.where}; containers: {', '.join(POUR_TARGETS)}")
    source = _pour_source(substance, source, clause, context)
    if source == target:
        raise InstructionError(f"cannot pour {source!r} into itself {clause.where}")
    return Pour(source, _visited(target, context))


def _parse_take_out(clause: _Clause, context: _Context) -> Subtask:
    """``take <object> out [of <container>]`` / ``take out <object> [from <container>]`` /
    ``remove <object> [from <container>]``; no container: the last named openable."""
    phrase, tail = _split_object(clause.rest)
    if clause.phrase == ("take",) and tail[:1] != [TAKE_OUT_PARTICLE]:
        raise clause.unexpected(tail)
    intro, length = _longest_prefix(tail, _TAKE_OUT_TAILS)
    if tail and intro is None:
        raise clause.unexpected(tail)
    container_phrase, extra = _split_object(tail[length:])
    if container_phrase and intro == (TAKE_OUT_PARTICLE,):  # "take it out the fridge": no "of"
        raise clause.unexpected(container_phrase)
    if extra:
        raise clause.unexpected(extra)
    target = _require(_resolve(phrase, clause, context.last_named), clause)
    container = _container(container_phrase, clause, context)
    _take_in_hand(target, clause, context, "take out", again=False)
    context.last_named = target
    return TakeOut(target, container)


def _container(phrase: list[str], clause: _Clause, context: _Context) -> str:
    """The openable named, or the last named openable when none is named."""
    if phrase:
        container = _resolve(phrase, clause, context.last_openable)
    elif context.last_openable is None:
        raise InstructionError(
            f"no container named {clause.where} and none was found or opened before; "
            f"say where from, e.g. 'out of the fridge'; openable: {', '.join(OPENABLE)}"
        )
    else:
        container = context.last_openable
    if container not in OPENABLE:
        raise InstructionError(
            f"cannot take anything out of {container!r} {clause.where}; openable: {', '.join(OPENABLE)}"
        )
    context.last_openable = container
    return container


_PARSERS = {
    "find": _parse_visit,
    "goto": _parse_visit,
    "pick": _parse_pick,
    "bring": _parse_bring,
    "place": _parse_place,
    "open": _parse_open,
    "switch_on": _parse_switch_on,
    "fill": _parse_fill,
    "pour": _parse_pour,
    "wash": _parse_wash,
    "take_out": _parse_take_out,
}


#: The paper's example instruction (Table II) and its plan; every package takes them from here.
PAPER_INSTRUCTION = "find the bread, take it, go to the fridge, and place the bread inside"
PAPER_PLAN = parse_instruction(PAPER_INSTRUCTION)
#: The paper's Table I, as printed (instruction 1 is the example above, in the paper's capitals).
TABLE_I: tuple[str, ...] = (
    "Find the bread, take it, go to the fridge, and place the bread inside.",
    "Search for the apple, grab it, move to the table, and put the apple on the plate.",
    "Identify the stove, turn it on, go to the pot, and pour water into it.",
    "Search for the cup, take it, go to the sink, and fill the cup with water.",
    "Spot the refrigerator, open it, find the milk carton, and take it out.",
    "Locate the cereal box, pick it up, then find the bowl and pour cereal into it.",
    "Identify the fruit bowl, pick an apple, wash it in the sink, and place it on the cutting board.",
    "Spot the coffee machine, turn it on, find a mug, and place it under the coffee dispenser.",
)
