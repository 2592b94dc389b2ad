"""The parser over all 10,819 R2R-CE train instructions: nothing raises, and no landmark or stop
target is a verb, a distance or a turn.

The word lists here are the test's own (the failure classes of issue 20 and common R2R verbs),
not the parser's lexicon, so the check does not only ask the lexicon about itself.
"""

from __future__ import annotations

from himemvln.language import parse_instruction
from himemvln.language.phrases import landmark_problem

VERBS = frozenset(
    """come comes came lead leads led need needs goes go went has have had walk walks turn
    turns take takes make makes stop stops wait waits enter enters leave leaves
    continue continues follow follows keeps pass passes move moves cross crosses climb
    climbs proceed veer bear travel descend ascend stay reach reaches get gets arrive arrives
    see sees look looks use is are be will says find found appears seems walking going
    turning entering heading""".split()
)
DISTANCES = frozenset("feet foot meter meters metre metres inches inch few couple".split())
TURNS = frozenset("left right turn degrees degree angle".split())


def test_every_train_instruction_parses_without_verb_distance_or_turn_landmarks(
    train_texts,
) -> None:
    assert len(train_texts) == 10_819
    bad: list[str] = []
    for eid, text in train_texts.items():
        parsed = parse_instruction(text)
        for lm in parsed.landmarks + parsed.stop_terms:
            words = lm.split()
            kind = landmark_problem(lm)
            if kind is None and words[-1] in VERBS:
                kind = "verb"
            if kind is None and words[-1] in DISTANCES:
                kind = "distance"
            if kind is None and all(w in TURNS for w in words):
                kind = "turn"
            if kind is not None:
                bad.append(f"{eid}: {kind} {lm!r} in {text[:100]!r}")
    assert not bad, "\n".join(bad[:40])
