"""Semantic labels of mesh scenes from Matterport3D, HM3D and Replica annotation files."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from mesh_scenes import box, walls_around, write_glb

from himemvln.core import Episode, Goal, Instruction, ObjectLabel, quaternion_from_heading
from himemvln.envs.checker import check_panorama
from himemvln.envs.mesh import MeshEnv, MeshEnvConfig
from himemvln.envs.mesh.semantics import (
    find_semantic_sources,
    parse_hm3d_semantics,
    parse_house_file,
    parse_replica_info,
)
from himemvln.errors import EnvError

HOUSE = """ASCII 1.1
H scan  scan 0 0 0 0 0 3 3 2 0 1  0 0 0 0 0  -2 -2 0 2 2 2.6  0 0 0 0 0
L 0 2 -  0 0 0  -2 -2 0 2 2 2.6  0 0 0 0 0
R 0 0 0 0 k  0 0 0  -2 -2 0 0 2 2.6  2.6  0 0 0 0
R 1 0 0 0 l  1 0 0  0 -2 0 2 2 2.6  2.6  0 0 0 0
C 0 2 floor 2 floor 0 0 0 0 0
C 1 5 kitchen#chair 3 chair 0 0 0 0 0
C 2 9 couch 10 sofa 0 0 0 0 0
O 0 0 0  0 0 0  1 0 0  0 1 0  2 2 0.1 0 0 0 0 0 0 0 0
O 1 0 1  -1 0 0.4  1 0 0  0 1 0  0.3 0.3 0.4 0 0 0 0 0 0 0 0
O 2 1 2  1 0 0.4  1 0 0  0 1 0  0.5 0.3 0.4 0 0 0 0 0 0 0 0
"""


def test_house_file_categories_and_rooms(tmp_path):
    path = tmp_path / "scan.house"
    path.write_text(HOUSE)
    labels = parse_house_file(path)
    assert labels == {
        0: ObjectLabel("floor", "kitchen", 0),
        1: ObjectLabel("chair", "kitchen", 1),
        2: ObjectLabel("sofa", "living room", 2),
    }
    raw = parse_house_file(path, "raw")
    assert raw[1].category == "kitchen chair" and raw[2].category == "couch"


def test_a_malformed_house_file_names_the_line(tmp_path):
    path = tmp_path / "bad.house"
    path.write_text("ASCII 1.1\nO 0 zero 1\n")
    with pytest.raises(EnvError, match="bad.house:2"):
        parse_house_file(path)


def test_hm3d_semantics_table(tmp_path):
    path = tmp_path / "x.semantic.txt"
    path.write_text('HM3D Semantic Annotations\n1,FF0000,"wall",0\n2,00FF00,"office chair",1\n')
    colours, labels = parse_hm3d_semantics(path)
    assert colours == {0xFF0000: 1, 0x00FF00: 2}
    assert labels[2] == ObjectLabel("office chair", None, 2)


def test_replica_info(tmp_path):
    path = tmp_path / "info_semantic.json"
    path.write_text(json.dumps({"objects": [{"id": 4, "class_name": "book_shelf"}]}))
    assert parse_replica_info(path) == {4: ObjectLabel("book shelf", None, 4)}


def _scene_parts():
    """Floor, walls, a chair (x < 0) and a sofa (x > 0) in front of view 0."""
    return {
        0: [box((-2, -0.1, -2), (2, 0, 2)), *walls_around(-2, -2, 2, 2)],
        1: [box((-1.2, 0, -1.5), (-0.6, 0.9, -1.0))],
        2: [box((0.4, 0, -1.6), (1.6, 0.8, -1.0))],
    }


def _mp3d_scan(tmp_path):
    """A Habitat-style Matterport folder: y-up .glb, .house, and a z-up _semantic.ply with a
    different triangulation (subdivided) and an object_id per face."""
    scan = tmp_path / "mp3d" / "scan"
    scan.mkdir(parents=True)
    parts = _scene_parts()
    write_glb([m for ms in parts.values() for m in ms], scan / "scan.glb")
    sem = []
    for obj, meshes in parts.items():
        for m in meshes:
            v, f = trimesh.remesh.subdivide(m.vertices, m.faces)
            z_up = np.stack([v[:, 0], -v[:, 2], v[:, 1]], axis=1)
            t = trimesh.Trimesh(z_up, f, process=False)
            t.face_attributes["object_id"] = np.full(len(f), obj, np.int32)
            sem.append(t)
    merged = trimesh.util.concatenate(sem)
    merged.face_attributes["object_id"] = np.concatenate(
        [t.face_attributes["object_id"] for t in sem]
    )
    (scan / "scan_semantic.ply").write_bytes(
        trimesh.exchange.ply.export_ply(merged, encoding="binary", include_attributes=True)
    )
    (scan / "scan.house").write_text(HOUSE)
    return tmp_path


def test_matterport_scene_gets_labels_in_its_panoramas(tmp_path):
    root = _mp3d_scan(tmp_path)
    sources = find_semantic_sources(root / "mp3d" / "scan" / "scan.glb")
    assert sources is not None and sources.kind == "mp3d"
    env = MeshEnv(root, MeshEnvConfig(rgb_size=16, depth_size=32))
    ep = Episode(
        "1",
        1,
        "mp3d/scan/scan.glb",
        (0.0, 0.0, 0.5),
        quaternion_from_heading(0.0),
        (Goal((0.0, 0.0, 1.5), 3.0),),
        Instruction("go"),
        1.0,
    )
    pano = env.reset(ep).panorama
    check_panorama(pano)
    assert pano.semantic is not None
    seen = {pano.labels[int(i)].category for i in np.unique(pano.semantic[0]) if int(i)}
    assert {"chair", "sofa", "floor"} <= seen
    # the chair is on the left of view 0, the sofa on the right
    view = pano.semantic[0]
    chair = next(i for i, lab in pano.labels.items() if lab.category == "chair")
    sofa = next(i for i, lab in pano.labels.items() if lab.category == "sofa")
    cols_chair = np.nonzero(view == chair)[1]
    cols_sofa = np.nonzero(view == sofa)[1]
    assert cols_chair.mean() < 16 < cols_sofa.mean()
    assert pano.labels[sofa].room == "living room" and pano.labels[sofa].instance == 2
    env.close()


def test_hm3d_scene_labels_from_colours(tmp_path):
    parts = _scene_parts()
    colour = {0: (255, 0, 0), 1: (0, 255, 0), 2: (0, 0, 255)}
    write_glb([m for ms in parts.values() for m in ms], tmp_path / "00001-abc.glb")
    sem = []
    for obj, meshes in parts.items():
        for m in meshes:
            s = m.copy()
            s.visual = trimesh.visual.ColorVisuals(s, vertex_colors=[*colour[obj], 255])
            sem.append(s)
    write_glb(sem, tmp_path / "00001-abc.semantic.glb")
    (tmp_path / "00001-abc.semantic.txt").write_text(
        'HM3D Semantic Annotations\n1,FF0000,"floor",0\n2,00FF00,"chair",0\n3,0000FF,"couch",0\n'
    )
    env = MeshEnv(tmp_path / "00001-abc.glb", MeshEnvConfig(rgb_size=16, depth_size=32))
    ep = Episode(
        "1",
        1,
        "hm3d/00001-abc.glb",
        (0.0, 0.0, 0.5),
        quaternion_from_heading(0.0),
        (Goal((0.0, 0.0, 1.5), 3.0),),
        Instruction("go"),
        1.0,
    )
    pano = env.reset(ep).panorama
    seen = {pano.labels[int(i)].category for i in np.unique(pano.semantic[0]) if int(i)}
    assert {"chair", "couch", "floor"} <= seen
    env.close()


def test_a_scene_without_annotations_has_no_labels(tmp_path):
    parts = _scene_parts()
    path = write_glb([m for ms in parts.values() for m in ms], tmp_path / "plain.glb")
    assert find_semantic_sources(path) is None
    env = MeshEnv(path, MeshEnvConfig(rgb_size=8, depth_size=8))
    ep = Episode(
        "1",
        1,
        "x",
        (0.0, 0.0, 0.5),
        quaternion_from_heading(0.0),
        (Goal((0.0, 0.0, 1.5), 3.0),),
        Instruction("go"),
        1.0,
    )
    pano = env.reset(ep).panorama
    assert pano.labels == {0: ObjectLabel("nothing")}
    assert pano.semantic is not None and not pano.semantic.any()
    env.close()
