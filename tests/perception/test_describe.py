"""Candidate descriptions: view bucketing, the text line, and taggers on hand-made panoramas."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from himemvln.core import ObjectLabel, Panorama, Waypoint
from himemvln.errors import ConfigError, MissingExtraError
from himemvln.perception.describe import (
    CandidateDescription,
    SimSemanticsTagger,
    SpatialDescriber,
    Tagger,
    VisibleObject,
    VLMTagger,
    candidates_text,
    describe_candidates,
)
from himemvln.perception.describe.taggers import RAMTagger, parse_vlm_objects
from himemvln.perception.synthetic import render_panorama

from ._scenes import room_with_door

H = W = 32


def hand_made_panorama() -> Panorama:
    """View 0: a fridge filling the left third at 3 m and a counter in the right third at 2 m,
    wall behind at 4 m, kitchen floor in the bottom rows. Other views: wall only."""
    depth = np.full((12, H, W), 4.0, np.float32)
    sem = np.full((12, H, W), 5, np.int32)  # wall
    sem[:, 24:, :] = 6  # floor
    sem[0, 4:24, 0:10] = 7  # fridge, left
    depth[0, 4:24, 0:10] = 3.0
    sem[0, 12:24, 24:32] = 8  # counter, right
    depth[0, 12:24, 24:32] = 2.0
    sem[0, 0:2, 14:18] = 9  # a 0.8 % speck: below min_share
    labels = {
        5: ObjectLabel("wall", "kitchen"),
        6: ObjectLabel("floor", "kitchen"),
        7: ObjectLabel("fridge", "kitchen", 7),
        8: ObjectLabel("counter", "kitchen", 8),
        9: ObjectLabel("magnet", "kitchen", 9),
    }
    rgb = np.broadcast_to(np.arange(12, dtype=np.uint8)[:, None, None, None], (12, H, W, 3))
    return Panorama(rgb=rgb, depth=depth, semantic=sem, labels=labels)


@pytest.mark.parametrize(
    ("degrees", "view"),
    [
        (0, 0),
        (3, 0),
        (357, 0),
        (14, 0),
        (16, 1),
        (27, 1),
        (33, 1),
        (44, 1),
        (46, 2),
        (180, 6),
        (269, 9),
        (316, 11),
    ],
)
def test_view_is_the_nearest_30_degree_view(degrees: float, view: int) -> None:
    pano = hand_made_panorama()
    [desc] = describe_candidates(pano, [Waypoint(math.radians(degrees), 1.0)])
    assert desc.view == view
    assert (desc.image == view).all()  # view k's pixels hold k


def test_text_line() -> None:
    desc = CandidateDescription(
        id=2,
        angle=math.radians(30),
        distance=2.25,
        direction="front-left",
        view=1,
        image=np.zeros((4, 4, 3), np.uint8),
        room="kitchen",
        objects=(VisibleObject("fridge", 3.14, "ahead"), VisibleObject("counter", 2.4, "left")),
    )
    assert (
        desc.text() == "[2] front-left 30°, 2.25 m: kitchen; fridge 3.1 m ahead, counter 2.4 m left"
    )
    right = CandidateDescription(3, math.radians(300), 1.0, "front-right", 10, desc.image)
    assert right.text() == "[3] front-right 60°, 1.00 m"
    tags_only = CandidateDescription(
        4, 0.0, 0.5, "front", 0, desc.image, objects=(VisibleObject("lamp"),)
    )
    assert tags_only.text() == "[4] front 0°, 0.50 m: lamp"


def test_sim_tagger_on_hand_made_panorama() -> None:
    pano = hand_made_panorama()
    tagger = SimSemanticsTagger(min_share=0.01)
    assert isinstance(tagger, Tagger)
    tags = tagger.tag(pano, 0)
    names = [o.category for o in tags.objects]
    assert names == ["fridge", "counter"]  # by pixel share; wall/floor skipped; speck dropped
    fridge, counter = tags.objects
    assert fridge.relation == "left" and counter.relation == "right"
    # z-depth 3 m at the image's left third: the floor-plane range is a little longer.
    assert 3.0 < fridge.distance < 3.0 / math.cos(math.radians(45))
    assert 2.0 < counter.distance < 2.0 / math.cos(math.radians(45))
    assert fridge.share == pytest.approx(200 / 1024)
    assert tags.room == "kitchen"
    assert tagger.tag(pano, 5).objects == ()


def test_descriptions_end_to_end_render_prompt_lines() -> None:
    pano = hand_made_panorama()
    descs = describe_candidates(
        pano,
        [Waypoint(math.radians(3), 2.25), Waypoint(math.radians(90), 1.0)],
        SimSemanticsTagger(min_share=0.01),
        first_id=1,
    )
    text = candidates_text(descs)
    lines = text.splitlines()
    assert lines[0].startswith("[1] front 3°, 2.25 m: kitchen; fridge 3.")
    assert "m left, counter 2." in lines[0] and lines[0].endswith("m right")
    assert lines[1] == "[2] left 90°, 1.00 m: kitchen"


def test_room_is_where_the_waypoint_lands() -> None:
    # From the bedroom, the candidate through the door lands in the living room; a short
    # one in the same direction stays in the bedroom.
    pano = render_panorama(room_with_door(), (0.5, 0.5), 0.0, depth_size=64, rgb_size=16)
    tagger = SimSemanticsTagger()
    far = tagger.tag(pano, 3, Waypoint(math.pi / 2, 3.0))
    near = tagger.tag(pano, 3, Waypoint(math.pi / 2, 1.0))
    assert far.room == "living room"
    assert near.room == "bedroom"
    assert "sofa" in [o.category for o in far.objects]


def test_sim_tagger_needs_semantics() -> None:
    pano = hand_made_panorama()
    bare = Panorama(rgb=pano.rgb, depth=pano.depth)
    with pytest.raises(ConfigError, match="semantic"):
        SimSemanticsTagger().tag(bare, 0)


def test_spatial_describer_relations_and_regions() -> None:
    spatial = SpatialDescriber()
    depth = np.full((H, W), 2.0, np.float32)
    mask = np.zeros((64, 64), bool)  # a mask at twice the depth resolution
    mask[20:40, 28:36] = True
    fact = spatial.locate(depth, mask, 90.0)
    assert fact.relation == "ahead" and fact.distance == pytest.approx(2.0, abs=0.02)
    left = spatial.locate_region(depth, "left", 90.0)
    assert left.relation == "left" and left.distance > 2.0 and left.bearing > 0
    with pytest.raises(ValueError, match="relation"):
        spatial.locate_region(depth, "up", 90.0)


def test_vlm_tagger_asks_with_the_image_and_places_objects() -> None:
    pano = hand_made_panorama()
    seen: list[list[dict]] = []

    def chat(messages: list[dict]) -> str:
        seen.append(messages)
        answer = {
            "room": "Kitchen",
            "objects": [
                {"name": "Fridge", "position": "left"},
                {"name": "wall", "position": "ahead"},
                {"name": "counter", "position": "right"},
                {"name": "kettle"},
            ],
        }
        return "Sure! " + json.dumps(answer)

    tagger = VLMTagger(chat)
    tags = tagger.tag(pano, 0)
    assert [o.category for o in tags.objects] == ["fridge", "counter", "kettle"]
    assert tags.objects[0].relation == "left" and tags.objects[0].distance > 3.0
    assert tags.objects[2].distance is None
    assert tags.room == "kitchen"
    image_part = seen[0][1]["content"][1]
    assert image_part["type"] == "image_url"
    assert image_part["image_url"]["url"].startswith("data:image/png;base64,")
    tagger.tag(pano, 0)
    assert len(seen) == 1  # cached per (panorama, view)


def test_vlm_tagger_asks_again_for_each_new_panorama() -> None:
    # Each panorama is freed before the next is made, so CPython reuses its id(): a cache keyed
    # by id() would answer 19 of them with the first one's objects.
    calls: list[int] = []

    def chat(messages: list[dict]) -> str:
        calls.append(len(calls))
        return json.dumps({"room": None, "objects": [{"name": f"thing {len(calls)}"}]})

    tagger = VLMTagger(chat)
    for k in range(20):
        pano = hand_made_panorama()
        assert [o.category for o in tagger.tag(pano, 0).objects] == [f"thing {k + 1}"]
        assert tagger.tag(pano, 0).objects[0].category == f"thing {k + 1}"  # a cache hit
        assert len(calls) == k + 1
        del pano
    assert len(calls) == 20


def test_vlm_tagger_caches_each_view_of_the_same_panorama() -> None:
    calls: list[str] = []

    def chat(messages: list[dict]) -> str:
        calls.append(messages[1]["content"][1]["image_url"]["url"])
        return json.dumps({"objects": [{"name": f"thing {len(calls)}"}]})

    tagger = VLMTagger(chat)
    pano = hand_made_panorama()
    first = [tagger.tag(pano, v) for v in (0, 3, 0, 3, 0)]
    assert len(calls) == 2 and calls[0] != calls[1]  # one call per view, with that view's image
    assert first[0] == first[2] == first[4] and first[1] == first[3] and first[0] != first[1]


def test_parse_vlm_objects_falls_back_to_a_list() -> None:
    assert parse_vlm_objects("chair, table\n- lamp") == (
        None,
        [("chair", None), ("table", None), ("lamp", None)],
    )
    room, items = parse_vlm_objects('{"objects": ["sofa", {"name": "tv", "position": "up"}]}')
    assert room is None and items == [("sofa", None), ("tv", None)]


def test_ram_tagger_without_the_package_names_the_install() -> None:
    try:
        import ram  # noqa: F401
    except ImportError:
        with pytest.raises(MissingExtraError, match="recognize-anything"):
            RAMTagger("ram_plus_swin_large_14m.pth")
    else:
        pytest.skip("recognize-anything is installed")
