"""Noun phrases of a clause, the landmarks they name, and their head nouns.

A :class:`Phrase` is a noun phrase with the word that introduced it ("into the kitchen"), its
of-chain ("the corner of the bar") and a side attachment ("the door on your left"). A landmark is
what a phrase names that a camera could see: determiners, ordinals, amounts and position words
dropped ("the first doorway on the left" -> "doorway", "the corner of the bar" -> "bar"). Amount
phrases ("a few steps"), turn phrases ("a hard left") and verbs are never landmarks.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

from himemvln.language.lexicon import (
    ADJECTIVES,
    AMOUNT_UNITS,
    AMOUNT_WORDS,
    BREAK,
    DETS,
    DIRECTION_WORDS,
    FILLER,
    GENERIC,
    MULTI_PREPS,
    NOUN_ING,
    NOUN_VERBS,
    POSITION_WORDS,
    PREPS,
    RELATIONAL,
    TURN_MODIFIERS,
    TURN_NOUNS,
    VERBS,
)

STRONG_INTROS = frozenset(
    "into to towards toward onto inside enter entering reach get arrive up_to in_to".split()
)
MEDIUM_INTROS = frozenset("through thru in at across take in_front_of".split())
# Words a landmark drops: which one of several it is, how many, which side.
_LANDMARK_DROP = (
    frozenset(
        "first second third fourth fifth sixth seventh eighth last next final other few several "
        "many some each every both same whole entire far near nearest closest very".split()
    )
    | DIRECTION_WORDS
    | DETS
    | FILLER
    | {"and", "of", "s", "'s", "just", "right"}
)
# After "head"/"step"/"exit" these make it the verb: "the bathroom head left", "the hall step in".
_AFTER_VERB = frozenset(
    "left right straight forward forwards ahead up down back around towards toward to into "
    "through out past at when once there here in onto inside outside over".split()
)
# Units of a distance that are never a thing to see (a step can be a stair).
DISTANCE_UNITS = AMOUNT_UNITS - {"step", "steps", "stair"}
_STAIR_INTROS = frozenset("up down on onto at of climb descend ascend".split())
_SIDE_ADJECTIVES = frozenset("left right front back outside inside".split())
TRAILING_GENERIC = frozenset("area space section part level".split())  # "kitchen area"
ORDINAL = re.compile(
    r"^(?:\d+(?:st|nd|rd|th)?|first|second|third|fourth|fifth|sixth|seventh"
    r"|eighth|ninth|tenth|last|next|final)$"
)


@dataclass(frozen=True)
class Phrase:
    """A noun phrase of a clause: the word that introduced it, its tokens and its span."""

    intro: str | None
    tokens: tuple[str, ...]
    start: int
    end: int  # exclusive, including attachments (of-chains, "on the left")

    @property
    def text(self) -> str:
        return " ".join(self.tokens)

    @property
    def strength(self) -> int:
        """2: a destination (into, to, enter), 1: a place (through, in, at), 0: passed by."""
        if self.intro in STRONG_INTROS:
            return 2
        return 1 if self.intro in MEDIUM_INTROS else 0


def is_gerund(tok: str) -> bool:
    return tok.endswith("ing") and len(tok) > 5 and tok not in NOUN_ING


def nounish(tok: str) -> bool:
    """Whether a token can be part of a noun phrase."""
    return not (
        tok in PREPS
        or tok in VERBS
        or tok in BREAK
        or tok in DIRECTION_WORDS
        or tok in FILLER
        or tok in DETS
        or is_gerund(tok)
        or tok in ("s", "'s")
    )


# first word -> the multi-word prepositions starting with it, longest first
_MULTI_BY_FIRST: dict[str, list[tuple[str, ...]]] = {}
for _words in sorted(MULTI_PREPS, key=len, reverse=True):
    _MULTI_BY_FIRST.setdefault(_words[0], []).append(_words)


def _match_multi(tokens: Sequence[str], i: int) -> tuple[str, int] | None:
    for words in _MULTI_BY_FIRST.get(tokens[i], ()):
        if tuple(tokens[i : i + len(words)]) == words:
            kept = [w for w in words if w not in ("right", "just")]
            return "_".join(kept) or words[-1], len(words)
    return None


def _direction_attachment(tokens: Sequence[str], i: int) -> int:
    """Length of 'on the left' / 'to your right' / '(directly) in front of you' / 'ahead' at i."""
    t = list(tokens[i : i + 5])
    sides = ("left", "right")
    if len(t) >= 2 and t[0] in ("on", "to") and t[1] in sides:  # "on left"
        return 2
    if len(t) >= 3 and t[0] in ("on", "to") and t[1] in ("the", "your", "you") and t[2] in sides:
        # "to the left of" ends in "of": the caller attaches the landmark after it
        return 3 + (1 if len(t) >= 4 and t[3] in ("side", "of") else 0)
    k = 1 if t and t[0] in ("directly", "straight", "right", "just", "immediately") else 0
    if t[k : k + 2] in (["left", "of"], ["right", "of"]):
        return k + 2  # "the doorway directly left of the staircase"
    if t[k : k + 4] == ["in", "front", "of", "you"]:
        return k + 4
    if t[k : k + 1] == ["ahead"]:
        return k + 1
    return 0


def _is_pronoun(tokens: Sequence[str], i: int) -> bool:
    """'this is your goal': a demonstrative before a copula stands alone, it is no determiner."""
    after = tokens[i + 1] if i + 1 < len(tokens) else ""
    return tokens[i] in ("this", "that") and after in ("is", "was", "'s")


def _np_body(tokens: Sequence[str], i: int) -> int:
    """End index of the noun phrase whose first word is at i (determiner and coordination)."""
    n = len(tokens)
    j = i + 1 if tokens[i] in DETS else i
    first = j
    while j < n:
        tok = tokens[j]
        nxt = tokens[j + 1] if j + 1 < n else ""
        if j > i and _match_multi(tokens, j) is not None:
            break  # "the opening next to the counter"
        if nounish(tok) or tok.isdigit():
            j += 1
        elif tok in _SIDE_ADJECTIVES and j > 0 and tokens[j - 1] in DETS and nounish(nxt):
            j += 1  # "the right doorway", "the front door"
        elif is_gerund(tok) and tok not in VERBS and nounish(nxt) and nxt not in ("and",):
            j += 1  # "the mirror sliding closet doors"
        elif tok in ("little", "more") and nounish(nxt):
            j += 1  # "the little room"
        elif (
            tok in NOUN_VERBS
            and (nxt not in DETS or _is_pronoun(tokens, j + 1))
            and nxt not in _AFTER_VERB
            and (j > first or nounish(nxt))
        ):
            j += 1  # "the animal head", "the tv stand", "the exit sign"; not "come to a stop"
        elif tok == "and" and nounish(nxt) and nxt not in VERBS:
            j += 1  # "the tub and sink"
        elif tok == "and" and nxt in DETS and j + 2 < n and nounish(tokens[j + 2]):
            j += 2  # "the closet and the sink"
        else:
            break
    return j


def chunk(tokens: Sequence[str]) -> list[Phrase]:
    """Noun phrases in order, each with the preposition or verb that introduced it."""
    phrases: list[Phrase] = []
    intro: str | None = None
    i, n = 0, len(tokens)
    while i < n:
        tok = tokens[i]
        multi = _match_multi(tokens, i)
        if multi is not None:
            intro, i = multi[0], i + multi[1]
            continue
        if tok in PREPS or tok in VERBS:
            intro, i = tok, i + 1
            continue
        if tok in BREAK:
            intro, i = None, i + 1
            continue
        if tok in DETS or nounish(tok):
            j = _np_body(tokens, i)
            words = [w for w in tokens[i:j] if w not in DETS and w != "and"]
            if not words or all(w in FILLER for w in words):
                i = max(j, i + 1)
                continue
            end = j
            while (
                end + 1 < n
                and tokens[end] == "of"
                and (tokens[end + 1] in DETS or nounish(tokens[end + 1]))
            ):
                end = _np_body(tokens, end + 1)  # "the corner of the bar"
            end += _direction_attachment(tokens, end)
            if (
                end < n
                and tokens[end - 1] == "of"
                and (tokens[end] in DETS or nounish(tokens[end]))
            ):
                end = _np_body(tokens, end)
            phrases.append(Phrase(intro, tuple(tokens[i:end]), i, end))
            intro, i = None, end
            continue
        i += 1
    return phrases


# -- what a phrase names -----------------------------------------------------------------------
def is_amount(words: Sequence[str], intro: str | None = None) -> bool:
    """'a step', 'a few steps', 'a couple of feet', 'two metres', 'a bit': a distance; but
    "down four steps" and "on the first step" are stairs."""
    if intro in _STAIR_INTROS:
        return False
    content = [w for w in words if (w not in DETS or w in ("a", "an")) and w not in DIRECTION_WORDS]
    if not content or content[-1] not in AMOUNT_UNITS:
        return False
    return all(w in AMOUNT_WORDS or w.isdigit() for w in content[:-1])


def is_turn_phrase(words: Sequence[str]) -> bool:
    """'a hard left', 'another right turn', 'a forty-five degree angle': a turn, not a place."""
    content = [w for w in words if w not in TURN_MODIFIERS and w not in ("to", "your", "of")]
    return bool(content) and all(w in TURN_NOUNS for w in content)


def noun_groups(phrase: Phrase) -> list[tuple[str, ...]]:
    """The phrase cut at 'of', 'and' and side attachments: ('corner',), ('bar',)."""
    groups: list[tuple[str, ...]] = []
    cur: list[str] = []
    for w in phrase.tokens:
        if w == "and" and cur and all(x in ADJECTIVES or x in DETS for x in cur):
            continue  # "the pink, green and brown couch" is one couch
        if w in ("of", "on", "to", "and") or w in ("left", "right") and not cur:
            if cur:
                groups.append(tuple(cur))
            cur = []
            continue
        cur.append(w)
    if cur:
        groups.append(tuple(cur))
    return groups


def landmark_of(words: Sequence[str], keep_places: bool = False) -> str | None:
    """The matchable words of one noun group, or None ('the first doorway' -> 'doorway').

    ``keep_places`` keeps relational places other than bare positions ("the kitchen
    entrance", "the threshold"): a stop place keeps its own words.
    """
    if is_amount(words) or is_turn_phrase(words):
        return None
    drop = POSITION_WORDS if keep_places else RELATIONAL
    kept = [
        w
        for w in words
        if w not in _LANDMARK_DROP
        and w not in drop
        and not ORDINAL.match(w)
        and (w not in VERBS or w in NOUN_VERBS)
        and not w.isdigit()
    ]
    while len(kept) > 1 and kept[-1] in TRAILING_GENERIC and not kept[-2].endswith("ing"):
        kept = kept[:-1]  # "kitchen area" -> "kitchen", but "sitting area" stays
    if not kept or (len(kept) == 1 and kept[0] in GENERIC):
        return None
    if all(w in ADJECTIVES for w in kept) or landmark_problem(" ".join(kept)) is not None:
        return None
    return " ".join(kept)


def landmark_problem(landmark: str) -> str | None:
    """Why a landmark is not one: "verb", "distance" or "turn"; None when it is a place."""
    words = landmark.split()
    if any(w in VERBS and w not in NOUN_VERBS for w in words):
        return "verb"
    if all(w in TURN_NOUNS or w in TURN_MODIFIERS for w in words):
        return "turn"
    if all(w in DISTANCE_UNITS or w in AMOUNT_WORDS or w.isdigit() for w in words):
        return "distance"
    return None


def phrase_landmarks(phrase: Phrase, keep_places: bool = False) -> list[str]:
    """The landmarks one phrase names, in order ('the corner of the bar' -> ['bar'])."""
    out: list[str] = []
    for group in noun_groups(phrase):
        lm = landmark_of(group, keep_places)
        if lm and lm not in out:
            out.append(lm)
    return out


# A head noun ends where the first modifier phrase starts: "the table under the mirror".
_HEAD_CUT = frozenset(
    "of to on in at near by with under before after behind beside between from into leading just "
    "exiting that which directly straight where for above below across inside outside past "
    "around".split()
)


def head_noun(phrase: str) -> str:
    """Last word before the first modifier ("next" only as "next to"), plural 's' dropped."""
    words = re.findall(r"[a-z0-9']+", phrase.lower())
    kept: list[str] = []
    for i, w in enumerate(words):
        if not [k for k in kept if k not in DETS]:
            if w in DETS or w in ("that", "outside", "inside"):
                kept.append(w)  # "that hallway", "the outside doorstep"
                continue
        if w in _HEAD_CUT or (w == "next" and words[i + 1 : i + 2] == ["to"]):
            break
        kept.append(w)
    kept = [w for w in kept if w not in DETS]
    if not kept:
        return ""
    head = kept[-1]
    return head[:-1] if len(head) > 3 and head.endswith("s") and not head.endswith("ss") else head
