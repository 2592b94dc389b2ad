"""Panoramas stay bit-identical across renderer refactors: hashes of rgb, depth and semantic
at the start poses of real house-val episodes (houses h1000000, h1000001), rendered by the
house world and by the mesh env's renderer from the same house exported to .glb, plus a
textured mesh under flat shading.

The hashes were taken before the house renderer was folded into ``envs/raycast.py``. A change
that is meant to alter pixels (a new generator, new lighting) updates them and says so in its
commit; any other change must leave them as they are.
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from himemvln.core import Panorama, heading_from_quaternion
from himemvln.datasets.house_episodes import house_episodes
from himemvln.envs.house.generate import generate_house
from himemvln.envs.house.mesh import build_mesh, export_glb
from himemvln.envs.house.surfaces import house_renderer
from himemvln.envs.mesh import load_surface_mesh
from himemvln.envs.raycast import CameraConfig, MeshRenderer, SurfaceMesh

CAMERAS = {
    "default": CameraConfig(),  # 224 RGB, 256 depth, two render threads
    "small": CameraConfig(rgb_size=48, depth_size=64, threads=1),
}
# (house seed, camera) -> [house world, mesh env] hashes at the first two episodes' starts
EXPECTED = {
    (1_000_000, "default"): [["a9954af82f60e691", "36001a0e5d351772"],
                             ["3d431f0ff1db2e1a", "c62ac9b36d070f93"]],
    (1_000_000, "small"): [["31bf809db15dcbae", "ec3f9fb14a7b806c"],
                           ["f3f7fb04209b2c8f", "01f46d6325cdb93a"]],
    (1_000_001, "default"): [["9a8bc5a1ccb07634", "b3b680f6595c6283"],
                             ["a4bc3e5dbc70d551", "051b8ef929168498"]],
    (1_000_001, "small"): [["1852ff2a04f00de6", "4e98f5d492f6681e"],
                           ["94bc8194d7e01b45", "35f642d2e38eaa21"]],
}  # fmt: skip
TEXTURED = {
    "default": ["0e1fa15df82a71a1", "4141f27bf2e81ca4"],
    "small": ["3693f2c5db9f60ce", "3f23568fb469ba92"],
}


def digest(pano: Panorama) -> str:
    h = hashlib.sha256()
    for a in (pano.rgb, pano.depth, pano.semantic):
        if a is not None:
            h.update(str((a.shape, a.dtype.str)).encode())
            h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


@pytest.fixture(scope="module", params=[1_000_000, 1_000_001])
def house(request, tmp_path_factory):
    spec = generate_house(request.param)
    starts = [g.episode for g in house_episodes(spec, 2)]
    poses = [(e.start_position, heading_from_quaternion(e.start_rotation)) for e in starts]
    glb = export_glb(spec, tmp_path_factory.mktemp("glb") / f"{spec.house_id}.glb")
    return request.param, build_mesh(spec), load_surface_mesh(glb), poses


@pytest.mark.parametrize("camera", sorted(CAMERAS))
def test_house_and_mesh_panoramas_are_unchanged(house, camera) -> None:
    seed, house_mesh, surface_mesh, poses = house
    cfg = CAMERAS[camera]
    with house_renderer(house_mesh, cfg) as r:
        from_house = [digest(r.render(p, h)) for p, h in poses]
    with MeshRenderer(surface_mesh, cfg) as r:
        assert r.lighting == "lambert"
        from_mesh = [digest(r.render(p, h)) for p, h in poses]
    assert [from_house, from_mesh] == EXPECTED[seed, camera]


def textured_room() -> SurfaceMesh:
    """A floor and four walls; the walls carry a 4 x 4 texture tiled twice (REPEAT)."""
    v, f, uv, tex = [], [], [], []
    quads = [  # four corners each, counter-clockwise seen from inside
        [(-3, 0, -3), (3, 0, -3), (3, 0, 3), (-3, 0, 3)],
        [(-3, 0, -3), (3, 0, -3), (3, 2.5, -3), (-3, 2.5, -3)],
        [(3, 0, -3), (3, 0, 3), (3, 2.5, 3), (3, 2.5, -3)],
        [(3, 0, 3), (-3, 0, 3), (-3, 2.5, 3), (3, 2.5, 3)],
        [(-3, 0, 3), (-3, 0, -3), (-3, 2.5, -3), (-3, 2.5, 3)],
    ]
    for k, q in enumerate(quads):
        base = len(v)
        v += q
        uv += [(0, 0), (2, 0), (2, 1), (0, 1)] if k else [(np.nan, np.nan)] * 4
        f += [(base, base + 1, base + 2), (base, base + 2, base + 3)]
        tex += [0 if k else -1] * 2
    texture = np.arange(4 * 4 * 3, dtype=np.uint8).reshape(4, 4, 3) * 5
    n = len(f)
    colours = np.tile([0.8, 0.7, 0.6], (n, 1)).astype(np.float32)
    return SurfaceMesh(
        np.array(v, np.float32),
        np.array(f, np.int32),
        colours,
        np.repeat(np.arange(1, n // 2 + 1, dtype=np.int32), 2),
        uvs=np.array(uv, np.float32),
        texture_ids=np.array(tex, np.int32),
        textures=(texture,),
    )


@pytest.mark.parametrize("camera", sorted(CAMERAS))
def test_textured_mesh_panoramas_are_unchanged(camera) -> None:
    with MeshRenderer(textured_room(), CAMERAS[camera]) as r:
        assert r.lighting == "flat"
        got = [digest(r.render((0.5, 0.0, -0.7), h)) for h in (0.0, 2.0)]
    assert got == TEXTURED[camera]
