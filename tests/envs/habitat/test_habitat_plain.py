"""The Habitat adapter's plain parts: sensor specs, depth, panorama assembly, labels."""

from __future__ import annotations

import math

import numpy as np
import pytest

from himemvln.core import ObjectLabel
from himemvln.envs.habitat.labels import (
    labels_from_records,
    labels_from_semantic_objects,
    mp3d_room_from_code,
    room_from_region_name,
    semantic_instance_id,
)
from himemvln.envs.habitat.sensors import (
    RigConfig,
    assemble_panorama,
    depth_to_metres,
    sensor_specs,
)
from himemvln.errors import EnvError


def test_rig_is_twelve_cameras_thirty_degrees_apart_left_turning():
    specs = sensor_specs(RigConfig())
    assert [s.uuid for s in specs[:2]] == ["rgb_0", "rgb_1"]
    assert len(specs) == 24  # no semantic cameras by default
    rgb = [s for s in specs if s.kind == "rgb"]
    depth = [s for s in specs if s.kind == "depth"]
    assert {s.resolution for s in rgb} == {(224, 224)}
    assert {s.resolution for s in depth} == {(256, 256)}
    for s in specs:
        # camera k is rotated k*30deg about +y (positive yaw turns left, as in VLN-CE)
        assert s.orientation == pytest.approx((0.0, s.view * math.pi / 6, 0.0))
        assert s.position == (0.0, 1.25, 0.0)
        assert s.hfov_deg == 90.0


def test_semantic_cameras_share_the_depth_resolution():
    specs = sensor_specs(RigConfig(rgb_size=32, depth_size=20, semantic=True))
    sem = [s for s in specs if s.kind == "semantic"]
    assert len(specs) == 36 and len(sem) == 12
    assert {s.resolution for s in sem} == {(20, 20)}


def test_depth_to_metres_clips_and_keeps_missing_readings_zero():
    rig = RigConfig(min_depth=0.5, max_depth=10.0)
    raw = np.array([[0.0, 0.2, 3.0, 12.0]], np.float32)
    out = depth_to_metres(raw, rig)
    assert out.dtype == np.float32
    np.testing.assert_allclose(out, [[0.0, 0.5, 3.0, 10.0]])


def test_depth_to_metres_undoes_habitat_lab_normalisation():
    rig = RigConfig(min_depth=0.5, max_depth=5.0)
    metres = np.array([0.5, 2.75, 5.0], np.float32)
    normalised = (metres - 0.5) / 4.5
    normalised[0] = 0.0  # a normalised 0 is "nothing hit" as well
    out = depth_to_metres(normalised[None, :, None], rig, normalised=True)
    np.testing.assert_allclose(out[0], [0.0, 2.75, 5.0], rtol=1e-6)


def _obs(rig: RigConfig) -> dict[str, np.ndarray]:
    out = {}
    for s in sensor_specs(rig):
        h, w = s.resolution
        if s.kind == "rgb":
            out[s.uuid] = np.full((h, w, 4), s.view, np.uint8)
        elif s.kind == "depth":
            out[s.uuid] = np.full((h, w, 1), 1.0 + s.view, np.float32)
        else:
            out[s.uuid] = np.full((h, w), 100 + s.view, np.uint32)
    return out


def test_assemble_panorama_orders_views_and_converts_types():
    rig = RigConfig(rgb_size=4, depth_size=3, semantic=True)
    labels = {105: ObjectLabel("chair", "kitchen", 105)}
    pano = assemble_panorama(_obs(rig), rig, labels)
    assert pano.rgb.shape == (12, 4, 4, 3) and pano.rgb.dtype == np.uint8
    assert pano.depth.shape == (12, 3, 3) and pano.depth.dtype == np.float32
    assert pano.semantic is not None and pano.semantic.dtype == np.int32
    assert [int(pano.rgb[k, 0, 0, 0]) for k in range(12)] == list(range(12))
    assert [float(pano.depth[k, 0, 0]) for k in range(12)] == [
        min(1.0 + k, 10.0) for k in range(12)
    ]
    assert int(pano.semantic[5, 0, 0]) == 105 and pano.labels[105].category == "chair"


def test_assemble_panorama_names_a_missing_camera():
    rig = RigConfig(rgb_size=4, depth_size=3)
    obs = _obs(rig)
    del obs["depth_4"]
    with pytest.raises(EnvError, match="depth_4"):
        assemble_panorama(obs, rig)


class _Category:
    def __init__(self, mp: str, raw: str) -> None:
        self.mp, self.raw = mp, raw

    def name(self, mapping: str = "") -> str:
        return self.raw if mapping == "raw" else self.mp


class _Region:
    def __init__(self, label: str) -> None:
        self.category = _Category(label, label)


class _Object:  # 0.1.7's binding: an id string, no semantic_id
    def __init__(self, oid: str, mp: str, raw: str, room: str) -> None:
        self.id, self.category, self.region = oid, _Category(mp, raw), _Region(room)


OBJECTS = [
    _Object("0_0_0", "floor", "floor", "kitchen"),
    None,
    _Object("0_0_7", "chair", "kitchen chair", "kitchen"),
    _Object("0_1_9", "tv_monitor", "tv", "familyroom/lounge"),
]


def test_labels_from_the_semantic_scene_map_ids_to_category_and_room():
    labels = labels_from_semantic_objects(OBJECTS, background_id=None)
    assert labels == {
        0: ObjectLabel("floor", "kitchen", 0),
        7: ObjectLabel("chair", "kitchen", 7),
        9: ObjectLabel("tv monitor", "family room", 9),
    }
    raw = labels_from_semantic_objects(OBJECTS, mapping="raw")
    assert raw[7].category == "kitchen chair" and raw[9].category == "tv"


def test_the_background_id_has_no_label_so_its_pixels_read_unknown():
    labels = labels_from_semantic_objects(OBJECTS)  # background 0 by default
    assert 0 not in labels and set(labels) == {7, 9}
    rig = RigConfig(rgb_size=4, depth_size=3, semantic=True)
    obs = _obs(rig)
    obs["semantic_2"][:] = 0
    pano = assemble_panorama(obs, rig, labels)
    assert pano.labels[0].category == "unknown"


def test_semantic_id_field_wins_over_the_id_string():
    assert semantic_instance_id({"id": "0_3_12", "semantic_id": 40}) == 40
    assert semantic_instance_id({"id": "0_3_12", "semantic_id": None}) == 12
    assert semantic_instance_id({"id": "wall", "semantic_id": None}) is None
    assert labels_from_records([{"id": "0_0_5", "category": None, "region": None}]) == {}


def test_matterport_room_names():
    assert mp3d_room_from_code("k") == "kitchen"
    assert mp3d_room_from_code("Z") is None and mp3d_room_from_code("-") is None
    assert room_from_region_name("entryway/foyer/lobby") == "entryway"
    assert room_from_region_name("") is None
