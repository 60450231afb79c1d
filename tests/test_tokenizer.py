"""Tokeniser, GloVe table and vocabulary (the API the trainer codes against)."""
from __future__ import annotations

import io
import json

import numpy as np
import pytest
import torch

from icl_instruction_node.core.parser import parse_instruction
from test_parser_paraphrases import PARAPHRASES
from icl_instruction_node.core.synonyms import content_words
from icl_instruction_node.core.tokenizer import (
    GLOVE_DIM,
    STOP_WORDS,
    GloveTable,
    Vocabulary,
    build_vocabulary,
    default_glove_table,
    fallback_vector,
    tokenize,
)

PAPER_EXAMPLE = "Find the bread, take it, go to the fridge, and place the bread inside."


def test_tokenize_lowercases_and_drops_punctuation_and_stop_words() -> None:
    assert tokenize(PAPER_EXAMPLE) == ["find", "bread", "take", "it", "go", "to", "fridge", "place", "bread", "inside"]
    assert tokenize("Put the apple ON the plate!!") == ["put", "apple", "on", "plate"]


def test_stop_words_keep_every_word_the_parser_needs() -> None:
    assert {"in", "on", "inside", "into", "onto", "to", "up", "it"}.isdisjoint(STOP_WORDS)
    table_i = {"open", "turn", "switch", "fill", "with", "water", "pour", "cereal", "milk", "wash", "rinse", "out",
               "from", "under", "beneath", "carton", "machine", "dispenser", "board", "cabinet", "pot"}
    assert table_i <= content_words() and table_i.isdisjoint(STOP_WORDS)
    assert not STOP_WORDS & content_words()
    assert {"the", "a", "and", "then", "please"} <= STOP_WORDS


def test_tokenize_rejects_non_text() -> None:
    with pytest.raises(TypeError, match="got int"):
        tokenize(3)  # type: ignore[arg-type]


def test_glove_table_is_lazy_and_memory_mapped(tmp_path) -> None:
    missing = GloveTable(tmp_path)  # constructing opens nothing
    assert not missing.loaded
    with pytest.raises(FileNotFoundError, match="glove_6B_50d_emb.npy"):
        missing.vector("bread")
    table = GloveTable()
    assert not table.loaded
    assert "bread" in table and len(table) == 400_000
    assert isinstance(table.vectors, np.memmap) and table.vectors.shape == (400_000, GLOVE_DIM)
    assert table.vector("the").dtype == np.float32
    assert table.vector("zzzznotaword") is None


def _cosine(a: str, b: str) -> float:
    u, v = default_glove_table().vector(a), default_glove_table().vector(b)
    return float(u @ v / np.linalg.norm(u) / np.linalg.norm(v))


def test_glove_rows_match_their_words() -> None:
    assert _cosine("fridge", "refrigerator") > 0.7 > _cosine("fridge", "guitar")


def test_vocabulary_ids_and_encode() -> None:
    vocabulary = Vocabulary(["bread", "find", "fridge"])
    assert (Vocabulary.PAD_ID, Vocabulary.UNK_ID) == (0, 1)
    assert len(vocabulary) == 5
    encoded = vocabulary.encode("Find the bread and the unicorn", max_len=6)
    assert encoded.dtype == np.int64
    assert encoded.tolist() == [vocabulary.id("find"), vocabulary.id("bread"), Vocabulary.UNK_ID, 0, 0, 0]
    truncated = vocabulary.encode("find bread fridge find", max_len=2)
    assert truncated.tolist() == [vocabulary.id("find"), vocabulary.id("bread")]


@pytest.mark.parametrize("max_len", [0, -3, 2.5, True, "8"])
def test_encode_rejects_bad_max_len(max_len: object) -> None:
    with pytest.raises(ValueError, match="max_len must be a positive integer"):
        Vocabulary(["bread"]).encode("bread", max_len)  # type: ignore[arg-type]


def test_embedding_matrix() -> None:
    vocabulary = Vocabulary(["bread", "worktops"])  # "worktops" is not in GloVe
    matrix = vocabulary.embedding_matrix()
    assert matrix.shape == (4, GLOVE_DIM) and matrix.dtype == np.float32
    assert not matrix[Vocabulary.PAD_ID].any()
    np.testing.assert_array_equal(matrix[Vocabulary.UNK_ID], fallback_vector("<unk>"))
    np.testing.assert_array_equal(matrix[vocabulary.id("bread")], default_glove_table().vector("bread"))
    np.testing.assert_array_equal(matrix[vocabulary.id("worktops")], fallback_vector("worktops"))
    assert 0 < np.abs(fallback_vector("worktops")).max() < 1


def test_vocabulary_round_trips_through_json_and_a_weights_only_checkpoint() -> None:
    vocabulary = build_vocabulary([PAPER_EXAMPLE])
    assert Vocabulary.from_dict(json.loads(json.dumps(vocabulary.to_dict()))) == vocabulary
    buffer = io.BytesIO()
    torch.save({"vocabulary": vocabulary.to_dict()}, buffer)
    buffer.seek(0)
    loaded = torch.load(buffer, weights_only=True)
    assert Vocabulary.from_dict(loaded["vocabulary"]).words == vocabulary.words


@pytest.mark.parametrize(
    "data",
    [None, [], {"words": ["<pad>", "<unk>"]}, {"format": "icl-vocabulary-1", "words": ["bread"]},
     {"format": "icl-vocabulary-1", "words": ["<pad>", "<unk>", "a", "a"]},
     {"format": "icl-vocabulary-1", "words": ["<pad>", "<unk>", 7]}],
)
def test_from_dict_rejects_bad_data(data: object) -> None:
    with pytest.raises(ValueError, match="vocabular"):
        Vocabulary.from_dict(data)


def test_build_vocabulary_covers_every_parsable_instruction() -> None:
    vocabulary = build_vocabulary(["walk slowly"])
    assert "slowly" in vocabulary and "refrigerator" in vocabulary and "cupboard" in vocabulary
    assert build_vocabulary(["walk slowly"]) == vocabulary  # reproducible order
    for text in (
        PAPER_EXAMPLE,
        "Search for the apple, grab it, move to the table, and put the apple on the plate.",
        "locate the potatoes, pick them up, head to the kitchen counter and set them down on top of it",
        "grab the teacup, carry it to the refrigerator, place it inside of the fridge",
    ):
        parse_instruction(text)  # parsable
        assert Vocabulary.UNK_ID not in vocabulary.encode(text, 40)


def test_no_paraphrase_encodes_an_unknown_word() -> None:
    vocabulary = build_vocabulary([])
    for text, _ in PARAPHRASES:
        assert Vocabulary.UNK_ID not in vocabulary.encode(text, 40), text
