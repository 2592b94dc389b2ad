"""MiniLM in numpy: same numbers as sentence-transformers, offline, cached."""

from __future__ import annotations

import gzip
import importlib.util
import json
import socket

import numpy as np
import pytest

from himemvln.navigator.text_similarity import (
    LexicalSimilarity,
    MiniLMEncoder,
    MiniLMSimilarity,
    WordPieceTokenizer,
    model_dir,
)

PHRASES = [
    "sofa",
    "couch",
    "bed",
    "stairs",
    "staircase",
    "white double doors",
    "Walk past the sofa, then turn LEFT into the hallway!",
    "café naïve",
    "tv room",
]


def test_synonyms_score_higher_than_neighbours(minilm):
    m = minilm.matrix(["couch", "stairs"], ["sofa", "bed", "staircase", "kitchen"])
    assert m[0, 0] > m[0, 1] + 0.2  # couch~sofa well above couch~bed
    assert m[1, 2] > 0.85 and m[1, 3] < 0.5


def test_embeddings_are_cached_per_string():
    class Counting(MiniLMEncoder):
        calls: list[int] = []

        def encode(self, texts, batch_size=64):
            self.calls.append(len(texts))
            return super().encode(texts, batch_size)

    sim = MiniLMSimilarity(Counting())
    sim.matrix(["sofa", "bed"], ["couch"])
    sim.matrix(["Sofa ", "couch"], ["bed"])  # all known (case and spaces folded)
    assert Counting.calls == [3]


def test_loads_and_encodes_without_network(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("MiniLM tried to open a network connection")

    monkeypatch.setattr(socket.socket, "connect", refuse)
    monkeypatch.setattr(socket, "create_connection", refuse)
    emb = MiniLMEncoder().encode(["sofa"])
    assert emb.shape == (1, 384) and np.isclose(np.linalg.norm(emb), 1.0)


def test_wordpiece_matches_the_reference_tokenizer(r2r_episodes_path):
    tokenizers = pytest.importorskip("tokenizers")
    ref = tokenizers.Tokenizer.from_file(str(model_dir() / "tokenizer.json"))
    ref.no_padding()
    ref.no_truncation()
    ours = WordPieceTokenizer(model_dir() / "vocab.txt")
    with gzip.open(r2r_episodes_path, "rt") as f:
        texts = [e["instruction"]["instruction_text"] for e in json.load(f)["episodes"]]
    for text in PHRASES + texts:
        assert ours.encode(text, max_length=10_000) == ref.encode(text).ids, text
        assert ours.count(text) == len(ref.encode(text).ids) - 2


@pytest.mark.slow
@pytest.mark.skipif(
    importlib.util.find_spec("sentence_transformers") is None,
    reason="sentence-transformers not installed",
)
def test_matches_sentence_transformers(minilm):
    from sentence_transformers import SentenceTransformer

    ref = SentenceTransformer(str(model_dir()), device="cpu").encode(
        PHRASES, normalize_embeddings=True
    )
    ours = minilm.embed(PHRASES)
    np.testing.assert_allclose(np.sum(ours * ref, axis=1), 1.0, atol=1e-4)


def test_lexical_folds_plurals_and_ignores_adjectives_only_by_head():
    m = LexicalSimilarity().matrix(["white doors", "sofa"], ["door", "couch", "glass"])
    assert m.tolist() == [[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
