"""Clause splitting: an instruction as the ordered steps a walker would take.

Sentences, then commas, then "and"/"then" before a motion verb, then a strong verb that starts a
new action without a connector ("...past the bar turn left"). A fragment that cannot stand as a
step ("once out", "at the top of the stairs") joins its neighbour; a list continued after a comma
("past the table, the chairs and the sofa") stays in its clause.
"""

from __future__ import annotations

import re

from himemvln.language.lexicon import (
    DETS,
    DIRECTION_WORDS,
    MOTION_VERBS,
    NOUN_VERBS,
    STOP_WORDS,
    VERBS,
)
from himemvln.language.phrases import chunk, phrase_landmarks
from himemvln.language.text import normalise, sentences

# Verbs that start a clause even without "and"/"," before them ("...bar turn left").
STRONG_VERBS = frozenset(
    "walk go turn take make stop wait stand enter exit leave continue follow climb proceed "
    "travel cross".split()
)
# Words after which a verb form is a noun ("a right turn", "the exit").
_NOUN_CONTEXT = frozenset(
    "a an the this that right left sharp slight hard first second third next last u tv".split()
)
# Verbs after these are not imperatives ("once you enter the room", "there will be").
_NO_SPLIT_AFTER = frozenset({"you", "will", "can", "to", "should", "would", "and", "then"})
CONNECTORS = frozenset({"and", "then", "now", "once", "immediately", "again", "also"})
PATH_PREPOSITIONS = frozenset(
    "past through towards toward into onto to across along around down up by near beside "
    "between inside outside under over behind in at on out from alongside until opposite "
    "beyond".split()
)
_CLAUSE_VERBS = MOTION_VERBS | STOP_WORDS | {"come"}  # "then come to a stop"
_NEGATIONS = frozenset({"don't", "dont", "never", "avoid"})
_TOKEN = re.compile(r"[a-z0-9][a-z0-9'\-]*|,")


def _starts_clause(tokens: list[str], i: int) -> bool:
    """Whether a clause starts at token ``i`` (not the first of its sentence)."""
    tok, prev = tokens[i], tokens[i - 1]
    if prev == ",":
        return tok != ","
    nxt = tokens[i + 1] if i + 1 < len(tokens) else ""
    if tok in ("and", "then"):
        after = (
            nxt if nxt not in ("then", "and") else (tokens[i + 2] if i + 2 < len(tokens) else "")
        )
        return after in _CLAUSE_VERBS or (tok == "then" and bool(after))
    if tok in NOUN_VERBS and _ends_noun_phrase(tokens, i - 1):
        return False  # "the television stand", "the kitchen exit": a compound noun
    return tok in STRONG_VERBS and prev not in _NOUN_CONTEXT | _NO_SPLIT_AFTER | CONNECTORS


def _ends_noun_phrase(tokens: list[str], i: int) -> bool:
    """Token ``i`` is a noun right after a determiner ("the television", "a coat")."""
    word = tokens[i]
    return i >= 1 and tokens[i - 1] in DETS and word not in VERBS and word not in DIRECTION_WORDS


def _split(tokens: list[str]) -> list[list[str]]:
    clauses: list[list[str]] = [[]]
    for i, tok in enumerate(tokens):
        if i > 0 and _starts_clause(tokens, i) and clauses[-1]:
            clauses.append([])
        if tok != ",":
            clauses[-1].append(tok)
    return [c for c in clauses if c]


def _strip_connectors(words: list[str]) -> list[str]:
    while words and words[0] in CONNECTORS:
        words = words[1:]
    while words and words[-1] in CONNECTORS | {"to"}:
        words = words[:-1]
    return words


def is_standalone(words: list[str]) -> bool:
    """A clause that can stand as a step: a verb or direction near its start, or a path to a
    landmark ("through the den"); a bare "once out" is not one."""
    if any(w in _CLAUSE_VERBS or w in DIRECTION_WORDS for w in words[:3]):
        return True
    return (
        words[0] in PATH_PREPOSITIONS
        and words[0] not in ("in", "on", "at", "of")
        and any(phrase_landmarks(p) for p in chunk(words))
    )


def split_clauses(text: str, *, normalised: bool = False) -> list[list[str]]:
    """The steps of an instruction, each as its tokens (never raises; empty for no words)."""
    pending: list[str] = []  # a verbless fragment waiting to be joined to the next clause
    clauses: list[list[str]] = []
    for sentence in sentences(text if normalised else normalise(text)):
        for raw in _split(_TOKEN.findall(sentence)):
            words = _strip_connectors(raw)
            if not words or words[0] in _NEGATIONS or words[:2] == ["do", "not"]:
                continue  # "do not move the furniture" is no step to take
            if pending:
                words, pending = pending + words, []
            if is_standalone(words) or not clauses:
                if not is_standalone(words) and not any(w in _CLAUSE_VERBS for w in words):
                    pending = words  # "at the top of the stairs" + "turn right"
                    continue
                clauses.append(words)
            else:
                clauses[-1] = clauses[-1] + words  # a list continued after a comma
    if pending:
        clauses.append(pending)
    return clauses
