"""Generated input (over 10,000 strings in all): the parser gives a plan or an InstructionError, nothing else."""
from __future__ import annotations

import string

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from icl_instruction_node.core.parser import parse_instruction
from icl_instruction_node.core.plan import InstructionError, Plan
from icl_instruction_node.core.synonyms import (
    DETERMINERS,
    OBJECT_FORMS,
    PRONOUNS,
    RELATION_PHRASES,
    UNSUPPORTED_OBJECT_FORMS,
    UNSUPPORTED_RELATIONS,
    VERB_PHRASES,
)
from icl_instruction_node.core.tokenizer import STOP_WORDS

FAST = dict(deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
VOCABULARY = sorted(
    {phrase for phrases in VERB_PHRASES.values() for phrase in phrases}
    | {" ".join(p) for p in (*OBJECT_FORMS, *UNSUPPORTED_OBJECT_FORMS, *RELATION_PHRASES, *UNSUPPORTED_RELATIONS)}
    | DETERMINERS
    | PRONOUNS
    | STOP_WORDS
    | {"up", "down", "to", ",", ".", "and", "then", "wash", "slice", "{", "\u00e9"}
)
word_salad = st.lists(st.sampled_from(VOCABULARY), max_size=25).map(" ".join)
OBJECT_NAMES = sorted(" ".join(p) for p in OBJECT_FORMS) + ["it", "them"]
RELATION_WORDS = sorted(" ".join(p) for p in RELATION_PHRASES) + [
    "up", "down", "to", "with", "at", "from", "out", "out of", "with water in", "from the kettle into"]
object_phrase = st.tuples(st.sampled_from(sorted(DETERMINERS | {""})), st.sampled_from(OBJECT_NAMES)).map(" ".join)
clause_rest = st.one_of(
    word_salad,
    object_phrase,
    st.tuples(object_phrase, st.sampled_from(RELATION_WORDS), object_phrase).map(" ".join),
)
sentence_like = st.lists(
    st.tuples(
        st.sampled_from(sorted(p for ps in VERB_PHRASES.values() for p in ps)),
        clause_rest,
        st.sampled_from([", ", " and ", " then ", ", and then ", ". "]),
    ),
    min_size=1,
    max_size=5,
).map(lambda clauses: "".join(f"{verb} {rest}{sep}" for verb, rest, sep in clauses))

def check(text: object) -> None:
    """A plan whose stages grow clause by clause and whose canonical text parses back to it, or the
    parser's own error with an ASCII message."""
    try:
        plan = parse_instruction(text)  # type: ignore[arg-type]
    except InstructionError as error:
        assert str(error) and str(error).isascii()
        return
    assert isinstance(plan, Plan) and len(plan.stages) == len(plan.subtasks) >= 1
    assert all(later.startswith(earlier) for earlier, later in zip(plan.stages, plan.stages[1:]))
    assert parse_instruction(plan.model_text) == plan and plan.text == text.strip()


@settings(max_examples=3000, **FAST)
@given(st.text(max_size=300))
def test_arbitrary_unicode(text: str) -> None:
    check(text)


@settings(max_examples=2000, **FAST)
@given(st.text(alphabet=string.printable, max_size=300))
def test_printable_ascii(text: str) -> None:
    check(text)


@settings(max_examples=3000, **FAST)
@given(word_salad)
def test_word_salad(text: str) -> None:
    check(text)


@pytest.mark.slow  # 2,500 parses of whole sentences: 4-6 s
@settings(max_examples=2500, **FAST)
@given(sentence_like)
def test_verb_led_clauses(text: str) -> None:
    check(text)


@settings(max_examples=100, **FAST)
@given(st.one_of(st.none(), st.integers(), st.binary(), st.lists(st.text())))
def test_non_text(value: object) -> None:
    check(value)
