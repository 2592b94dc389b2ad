"""Instruction text made regular: lower case, one apostrophe, the typo table, tokens.

Human R2R instructions are typed fast: "passed the table", "door way", "int he", "dinning room",
"a let", "pasr". The one typo table below is applied by every reader of an instruction (the
Globaler's rules, the heuristic navigator, ``himemvln dataset parse``), so they see the same words.
"""

from __future__ import annotations

import re

# (words, replacement): typos and split compounds seen in R2R-CE train/val_seen instructions.
TYPOS: tuple[tuple[str, str], ...] = (
    ("wlk", "walk"),
    ("strait", "straight"),
    ("dinning", "dining"),
    ("int he", "in the"),
    ("door way", "doorway"),
    ("bed room", "bedroom"),
    ("bath room", "bathroom"),
    ("entry way", "entryway"),
    ("stair well", "stairwell"),
    ("stair case", "staircase"),
    ("wash room", "washroom"),
    ("hall way", "hallway"),
    ("up stairs", "upstairs"),
    ("down stairs", "downstairs"),
    ("t.v.", "tv"),
    ("left-most", "leftmost"),
    ("right-most", "rightmost"),
    ("the the", "the"),
    ("fowards", "towards"),
    ("take a let", "take a left"),
    ("pasr", "past"),
    ("passed", "past"),
    ("al the way", "all the way"),
    ("fire place", "fireplace"),
    ("counter top", "countertop"),
    ("night stand", "nightstand"),
    ("end up", "arrive"),
)
# Each typo is looked for only where its words occur (a substring test is ~100x cheaper).
_TYPOS = tuple(
    (words, re.compile(r"(?<![a-z0-9])" + re.escape(words) + r"(?![a-z0-9])"), repl)
    for words, repl in TYPOS
)
_TOKEN = re.compile(r"[a-z0-9][a-z0-9'\-]*")
_SENTENCE = re.compile(r"[.!?;:\n]+")


def normalise(text: str) -> str:
    """Lower case, straight quotes, the typo table, single spaces; sentence ends kept."""
    t = text.lower().replace("\u2019", "'").replace("\u2018", "'")
    t = t.replace("\u201c", '"').replace("\u201d", '"')
    t = re.sub(r"\.(?=[a-z])", ". ", t)  # "bed lamp.turn left"
    for words, pattern, repl in _TYPOS:
        if words in t:
            t = pattern.sub(repl, t)
    return re.sub(r"\s+", " ", t).strip()


def tokenize(text: str) -> list[str]:
    """Word tokens of normalised text ("you're", "u-turn" and "3rd" stay one token)."""
    return [t.strip("'-") for t in _TOKEN.findall(text) if t.strip("'-")]


def sentences(text: str) -> list[str]:
    """The sentences of normalised text, without their end marks."""
    return [s.strip() for s in _SENTENCE.split(text) if s.strip(" ,\"'()-")]
