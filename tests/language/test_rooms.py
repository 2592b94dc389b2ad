"""One room-name table for the instruction writer and the navigators."""

from __future__ import annotations

import himemvln.datasets.instructions as writer
from himemvln.envs.house.spec import ROOM_KINDS
from himemvln.language.rooms import ROOM_NAMES, room_kind


def test_every_name_reads_back_to_its_kind() -> None:
    for kind, names in ROOM_NAMES.items():
        assert room_kind(kind) == kind
        assert all(room_kind(name) == kind for name in names)
    assert room_kind(" Lounge ") == "living room" and room_kind("study") == "office"
    assert room_kind("plant") is None and room_kind("toilet") is None


def test_the_house_rooms_and_the_writer_use_this_table() -> None:
    assert all(room_kind(kind) == kind for kind in ROOM_KINDS)  # what the house env reports
    assert writer.ROOM_NAMES is ROOM_NAMES
