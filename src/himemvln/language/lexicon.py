"""The word classes the instruction rules run on (R2R-CE human instructions and the house
writer's phrasing). One list per class, used by every reader of an instruction."""

from __future__ import annotations

DETS = frozenset("the a an this that these those your another its their my".split())
PREPS = frozenset(
    "to into towards toward through past by at near in on onto inside outside across along "
    "alongside around between behind beside besides before after under over up down from of "
    "with off out front beyond until till via against underneath above below within thru "
    "opposite among beneath for".split()
)
MULTI_PREPS: tuple[tuple[str, ...], ...] = (
    ("in", "front", "of"),
    ("on", "top", "of"),
    ("outside", "of"),
    ("out", "of"),
    ("next", "to"),
    ("in", "between"),
    ("up", "to"),
    ("in", "to"),
    ("close", "to"),
    ("right", "next", "to"),
    ("just", "inside"),
    ("just", "outside"),
    ("just", "past"),
    ("right", "in", "front", "of"),
    ("just", "before"),
    ("right", "before"),
    ("just", "in", "front", "of"),
    ("right", "by"),
    ("just", "by"),
    ("right", "at"),
)
# Every verb form the rules must not take for a place (R2R: "come", "lead", "need", "has").
VERBS = frozenset(
    """walk walks walked go goes went gone turn turns turned take takes took taken make makes
    made stop stops stopped wait waits waited stand stands stood enter enters entered exit exits
    exited leave leaves head heads headed continue continues continued follow follows
    followed keep keeps kept pass passes move moves moved cross crosses crossed face faces
    faced climb climbs climbed proceed proceeds proceeded step veer veers bear bears travel
    travels descend descends descended ascend ascends ascended stay stays remain remains halt
    hang reach reaches reached get gets got arrive arrives arrived come comes came see sees saw
    seen look looks looked use uses used run runs approach approaches pause exiting leading
    leads lead going walking entering heading keeping following facing turning passing is are
    was were be been being will would should can could may might must shall do does did done
    say says said has have had having find finds found stopping waiting standing need needs
    needed want wants begin begins began start starts started hold holds held spin spins
    swing curve curves wind winds winding veering bearing moving making taking climbing
    descending ascending reaching getting coming seeing looking passing crossing exiting
    leaving stepping locate locates located notice notices see reach hit hits try tries
    ends become becomes let lets put puts sit sits lie lies lies meet meets shows
    show tell tells hangs hung sits rests appear appears seem seems reverse""".split()
)
MOTION_VERBS = frozenset(
    "walk go turn take make enter exit leave head continue follow keep pass move cross climb "
    "proceed step veer bear travel descend ascend approach circle hang curve spin face".split()
)
STOP_WORDS = frozenset("stop wait stand halt remain stay".split())
DIRECTION_WORDS = frozenset(
    "left right straight forward forwards ahead around back slightly slight sharp hard "
    "leftmost rightmost upstairs downstairs".split()
)
BREAK = frozenset(
    "when once until where which who so as if while then and or but because whereupon that's "
    "it's there's you'll you're you've we'll unless".split()
)
FILLER = frozenset(
    "you it there here all way again also just immediately directly little bit more yourself "
    "me them one ones thing things not no very really almost about halfway midway closer "
    "further farther nearer".split()
)
# -ing words that are nouns in houses (the other -ing words longer than 5 letters are verbs).
NOUN_ING = frozenset(
    "landing ceiling painting paintings railing railings building opening openings dining "
    "living sitting seating clothing lighting molding moulding paneling flooring carpeting "
    "drawing drawings awning string spring siding ironing washing dressing changing waiting "
    "ping swimming rocking reading recording sliding folding dressing".split()
)
# Verbs that are also nouns inside a phrase: "the animal head", "the first step".
NOUN_VERBS = frozenset("head step face exit stand can".split())
# FinalTarget placeholders that point back to a place named earlier ("this room").
ANAPHORA_NOUNS = frozenset("room area place spot one".split())
# Places by where they are in another place: "the corner of the bar", "the end of the hall".
RELATIONAL = frozenset(
    "end corner side top bottom edge middle front center centre inside outside way entrance "
    "threshold part direction base foot half rest back far beginning start intersection "
    "other".split()
)
# Where in a place, with no place: "stop at the end", "the middle", "the top".
POSITION_WORDS = frozenset(
    "end middle top bottom side corner edge center centre front back base foot far other rest "
    "half part beginning start".split()
)
GENERIC = frozenset("room area place spot thing one space location level".split())
# Amounts and distances: "a step", "a few steps", "a couple of feet", "two metres".
AMOUNT_UNITS = frozenset(
    "step steps stair feet foot ft meter meters metre metres m inch inches pace paces bit".split()
)
AMOUNT_WORDS = frozenset(
    "a an few couple of several some two three four five six seven eight nine ten one more "
    "little extra additional further couple big small short tiny quick approximately about "
    "roughly around".split()
)
# Turn phrases: "a hard left", "a forty-five degree angle to the left", "another right turn".
TURN_NOUNS = frozenset(
    "left right turn turns u-turn degree degrees angle 90 ninety 45 forty-five 180 360".split()
)
TURN_MODIFIERS = frozenset(
    "a an the another hard sharp slight quick immediate first second third next last soft "
    "little small big full half about approximately thirty forty fifty sixty seventy eighty "
    "ninety hundred five".split()
)
ADJECTIVES = frozenset(
    """white black red brown blue green yellow grey gray gold golden silver wooden wood glass
    metal large small big little long short tall wide narrow open closed double round square
    sliding french tiled tile carpeted dark light huge tiny low high glass-paneled bright
    marble stone brick lower upper pink purple orange beige tan cream violet dim""".split()
)
