"""Instruction language: one reading of an instruction for the whole agent.

Typo repair and tokens (:mod:`.text`), the word classes (:mod:`.lexicon`), the one direction
vocabulary and angle table shared with the episode writer (:mod:`.directions`), noun phrases and
landmarks (:mod:`.phrases`), clause splitting (:mod:`.clauses`), the FinalTarget (:mod:`.target`)
and the parsed instruction with its schema fields (:mod:`.parse`). Imports only ``core``.
"""

from himemvln.language.directions import (
    TURN_ANGLES_DEG,
    TURNS,
    Turn,
    primary_directions,
    turn_angle,
    turn_of_angle,
    turn_words,
)
from himemvln.language.parse import (
    NOT_SPECIFIED,
    ParsedInstruction,
    SubInstruction,
    format_directions,
    format_pattern,
    landmarks_of,
    parse_instruction,
)
from himemvln.language.phrases import head_noun
from himemvln.language.target import Target
from himemvln.language.text import normalise

__all__ = [
    "NOT_SPECIFIED",
    "TURNS",
    "TURN_ANGLES_DEG",
    "ParsedInstruction",
    "SubInstruction",
    "Target",
    "Turn",
    "format_directions",
    "format_pattern",
    "head_noun",
    "landmarks_of",
    "normalise",
    "parse_instruction",
    "primary_directions",
    "turn_angle",
    "turn_of_angle",
    "turn_words",
]
