"""The words the parser understands: verb phrases, object names, relations and filler words.

Everything here is a plain table so that the parser, the error messages and the vocabulary
(:func:`content_words`) are built from the same lists. Phrases are tuples of lower-case words.
"""
from __future__ import annotations

from icl_instruction_node.core.catalogue import ALL_OBJECTS, SUBSTANCES

Phrase = tuple[str, ...]

#: Verb phrases that start a clause, by plan verb. ``bring`` is "carry the held object to":
#: it becomes a ``goto`` of the destination (``take`` followed by ``to`` is read the same way).
#: A bare "turn"/"switch" needs :data:`SWITCH_PARTICLE` after its object ("turn it on").
VERB_PHRASES: dict[str, tuple[str, ...]] = {
    "find": ("find", "search for", "look for", "locate", "identify", "spot"),
    "pick": ("take", "grab", "pick up", "pick", "get"),
    "goto": (
        "go to", "move to", "head to", "walk to", "navigate to", "drive to", "get to", "return to",
        "go back to", "approach",
    ),
    "place": ("place", "put", "drop", "leave", "set", "put down", "set down"),
    "bring": ("bring", "carry"),
    "open": ("open",),
    "switch_on": ("turn on", "switch on", "turn", "switch"),
    "fill": ("fill", "fill up"),
    "pour": ("pour",),
    "wash": ("wash", "rinse", "clean"),
    "take_out": ("take out", "remove"),
}
#: Pick verbs that mean "carry ... to" when the clause goes on with "to".
CARRY_PICK_VERBS: frozenset[str] = frozenset({"take"})
#: Pick verbs that mean "take ... out" when the clause goes on with :data:`TAKE_OUT_PARTICLE`.
OUT_PICK_VERBS: frozenset[str] = frozenset({"take"})
#: Words allowed right after a pick's object ("pick it up") or a place's object ("put it down").
PICK_PARTICLE = "up"
PLACE_PARTICLE = "down"
#: The word a bare "turn"/"switch" needs after its object, and the one "take X out" needs.
SWITCH_PARTICLE = "on"
TAKE_OUT_PARTICLE = "out"
#: Verb phrases that need :data:`SWITCH_PARTICLE` after the object.
BARE_SWITCH_VERBS: frozenset[Phrase] = frozenset({("turn",), ("switch",)})
#: What may follow a take-out's object: the particle, then (with "of"/"from") the container.
TAKE_OUT_TAILS: tuple[Phrase, ...] = (("out",), ("out", "of"), ("out", "from"), ("from",))
#: Words that name the sink as where a fill or wash happens ("wash it in the sink", "at the sink").
TAP_WORDS: frozenset[str] = frozenset({"in", "at"})
#: The word before a fill's substance ("fill the cup with water") and a pour's source ("from the cup").
WITH_WORD = "with"
FROM_WORD = "from"

#: Relation phrases of a place clause -> plan relation.
RELATION_PHRASES: dict[Phrase, str] = {
    ("in",): "in", ("inside",): "in", ("into",): "in", ("inside", "of"): "in", ("within",): "in",
    ("on",): "on", ("onto",): "on", ("upon",): "on", ("on", "top", "of"): "on",
    ("under",): "under", ("underneath",): "under", ("beneath",): "under",
}
#: Spatial phrases the world cannot check; a place clause using one is an error naming it.
UNSUPPORTED_RELATIONS: tuple[Phrase, ...] = tuple(
    tuple(p.split())
    for p in (
        "in front of", "next to", "below", "above", "over", "behind",
        "beside", "near", "by", "at", "outside", "out of", "out", "off", "from", "with", "for", "towards", "toward",
    )
)

#: Other names of the world's objects (besides each catalogue name and its plural). "milk" and
#: "cereal" name their containers here; in a pour or fill they are substances (:data:`SUBSTANCE_FORMS`).
OBJECT_SYNONYMS: dict[str, str] = {
    "refrigerator": "fridge", "fridge freezer": "fridge",
    "counter": "countertop", "counter top": "countertop", "worktop": "countertop", "kitchen counter": "countertop",
    "cupboard": "shelf", "kitchen shelf": "shelf",
    "kitchen table": "table", "dining table": "table",
    "kitchen sink": "sink",
    "cooker": "stove", "hob": "stove", "stovetop": "stove",
    "loaf of bread": "bread", "loaf": "bread",
    "coffee mug": "mug", "teacup": "cup", "tea cup": "cup", "tea kettle": "kettle", "flower vase": "vase",
    "cooking pot": "pot",
    "carton of milk": "milk carton", "milk": "milk carton",
    "box of cereal": "cereal box", "cereal": "cereal box",
    "bowl of fruit": "fruit bowl",
    "chopping board": "cutting board",
    "coffee maker": "coffee machine", "coffee dispenser": "coffee machine",
}
#: Things people name as objects that the world does not have as one, with their other names.
#: Mentioning one as an object is an error naming the canonical name; water is only a substance.
UNSUPPORTED_OBJECTS: dict[str, str] = {"water": "water"}
#: Substance words of a pour or fill -> the catalogue substance.
SUBSTANCE_FORMS: dict[Phrase, str] = {(substance,): substance for substance in SUBSTANCES}

#: Words that refer back to the last named object.
PRONOUNS: frozenset[str] = frozenset({"it", "them"})
#: Words skipped in front of an object name.
DETERMINERS: frozenset[str] = frozenset({"the", "a", "an", "some", "this", "that", "these", "those", "my", "your"})
#: Words skipped at the start (and "please" also at the end) of a clause.
LEADING_FILLERS: frozenset[str] = frozenset({"please", "now", "first", "next", "finally", "lastly", "also"})
TRAILING_FILLERS: frozenset[str] = frozenset({"please"})
#: Words that split an instruction into clauses (with , ; . ! ?).
SEPARATOR_WORDS: tuple[str, ...] = ("and", "then")


def plural(name: str) -> str:
    """The plural of an object name: "potato" -> "potatoes", "shelf" -> "shelves"; "X of Y" -> "Xs of Y"."""
    noun, of, rest = name.partition(" of ")
    head, _, last = noun.rpartition(" ")
    if last.endswith("f"):
        inflected = last[:-1] + "ves"
    elif last.endswith(("o", "s", "sh", "ch", "x")):
        inflected = last + "es"
    else:
        inflected = last + "s"
    return f"{head} {inflected}".strip() + of + rest


def _with_plurals(names: dict[str, str]) -> dict[Phrase, str]:
    """Each name and its plural, as word tuples, mapped to the canonical name."""
    forms: dict[Phrase, str] = {}
    for name, canonical in names.items():
        forms[tuple(name.split())] = canonical
        forms[tuple(plural(name).split())] = canonical
    return forms


#: Every accepted spelling of a world object -> its catalogue name.
OBJECT_FORMS: dict[Phrase, str] = _with_plurals({**{name: name for name in ALL_OBJECTS}, **OBJECT_SYNONYMS})
#: Every known spelling of an object the world lacks -> the name used in the error.
UNSUPPORTED_OBJECT_FORMS: dict[Phrase, str] = _with_plurals(UNSUPPORTED_OBJECTS)


def verb_phrase_table() -> dict[Phrase, str]:
    """Every verb phrase as a word tuple -> its verb (a key of :data:`VERB_PHRASES`)."""
    return {tuple(phrase.split()): verb for verb, phrases in VERB_PHRASES.items() for phrase in phrases}


def describe_verbs() -> str:
    """The supported verbs and their phrasings, for error messages."""
    carry = "/".join((*VERB_PHRASES["bring"], *sorted(CARRY_PICK_VERBS)))
    return "; ".join(
        (
            f"find ({', '.join(VERB_PHRASES['find'])})",
            f"pick ({', '.join(VERB_PHRASES['pick'])})",
            f"goto ({', '.join(VERB_PHRASES['goto'])}, {carry} it to)",
            f"place ({', '.join(VERB_PHRASES['place'])} ... in/inside/into/on/onto/under)",
            f"open ({', '.join(VERB_PHRASES['open'])})",
            f"switch_on ({', '.join(p for p in VERB_PHRASES['switch_on'] if (p,) not in BARE_SWITCH_VERBS)}, "
            f"{'/'.join(p for (p,) in sorted(BARE_SWITCH_VERBS))} ... {SWITCH_PARTICLE})",
            f"fill ({', '.join(VERB_PHRASES['fill'])} ... with water)",
            f"pour ({', '.join(VERB_PHRASES['pour'])} {'/'.join(SUBSTANCES)} into ...)",
            f"wash ({', '.join(VERB_PHRASES['wash'])})",
            f"take_out ({'/'.join(sorted(OUT_PICK_VERBS))} ... {TAKE_OUT_PARTICLE}, "
            f"{', '.join(VERB_PHRASES['take_out'])})",
        )
    )


def content_words() -> frozenset[str]:
    """Every word a parsable instruction can contain besides separators, determiners and fillers."""
    phrases = [*verb_phrase_table(), *RELATION_PHRASES, *OBJECT_FORMS, *SUBSTANCE_FORMS, *TAKE_OUT_TAILS]
    words = {word for phrase in phrases for word in phrase}
    return frozenset(words | PRONOUNS | TAP_WORDS | {PICK_PARTICLE, PLACE_PARTICLE, WITH_WORD})
