"""Loading scene meshes: axes, colours, textures (rendered), and the env's scene lookup."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from mesh_scenes import box, walls_around, write_glb
from PIL import Image

from himemvln.core import Episode, Goal, Instruction, quaternion_from_heading
from himemvln.envs.mesh import MeshEnv, MeshEnvConfig, load_surface_mesh, resolve_scene_file
from himemvln.envs.mesh.floors import FloorSettings, floor_layers, level_grid
from himemvln.envs.mesh.loader import z_up_to_y_up
from himemvln.envs.raycast import CameraConfig, MeshRenderer
from himemvln.errors import EnvError


def _room():
    return [box((-2, -0.1, -2), (2, 0, 2), (200, 40, 40)), *walls_around(-2, -2, 2, 2)]


def _z_up(meshes):
    """The same scene in a z-up frame: y-up (x, y, z) is z-up (x, -z, y)."""
    out = []
    for m in meshes:
        v = m.vertices
        z = trimesh.Trimesh(
            np.stack([v[:, 0], -v[:, 2], v[:, 1]], axis=1),
            m.faces.copy(),
            face_colors=m.visual.face_colors,
            process=False,
        )
        out.append(z)
    return trimesh.util.concatenate(out)


def test_z_up_to_y_up_is_a_rotation():
    v = np.array([[1.0, 2.0, 3.0]])
    np.testing.assert_allclose(z_up_to_y_up(v), [[1.0, 3.0, -2.0]])


def test_a_z_up_ply_loads_y_up_when_told(tmp_path):
    path = tmp_path / "room.ply"
    path.write_bytes(_z_up(_room()).export(file_type="ply"))
    mesh = load_surface_mesh(path, up_axis="z")
    lo, hi = mesh.bounds()
    np.testing.assert_allclose(lo, [-2.1, -0.1, -2.1], atol=1e-5)
    np.testing.assert_allclose(hi, [2.1, 2.6, 2.1], atol=1e-5)
    grid = level_grid(floor_layers(mesh, FloorSettings()), (0.0, 0.0, 0.0))
    assert grid.is_navigable((1.0, 1.0))
    # read as y-up, the floor is a wall: no floor under the start
    wrong = load_surface_mesh(path, up_axis="y")
    with pytest.raises(EnvError, match="up_axis"):
        level_grid(floor_layers(wrong, FloorSettings()), (0.0, 0.0, 0.0))


def test_face_colours_survive_the_glb_round_trip(tmp_path):
    mesh = load_surface_mesh(write_glb(_room(), tmp_path / "room.glb"))
    assert not mesh.textured
    floor = mesh.face_normals()[:, 1] > 0.99
    low = mesh.triangles()[:, :, 1].max(axis=1) < 0.01
    np.testing.assert_allclose(
        mesh.face_colours[floor & low][0], [200 / 255, 40 / 255, 40 / 255], atol=1e-6
    )


def _textured_wall(path):
    """A 2 m x 2 m wall at z = -1 facing +z, centred at the camera height, with a 2 x 2 texture:
    red | green over blue | white (row 0 is the image's top)."""
    img = Image.fromarray(
        np.array([[[255, 0, 0], [0, 255, 0]], [[0, 0, 255], [255, 255, 255]]], np.uint8)
    )
    v = np.array([[-1, 0.25, -1], [1, 0.25, -1], [1, 2.25, -1], [-1, 2.25, -1]], float)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)  # trimesh's: origin bottom-left
    f = np.array([[0, 1, 2], [0, 2, 3]])
    material = trimesh.visual.material.PBRMaterial(baseColorTexture=img)
    wall = trimesh.Trimesh(
        v, f, visual=trimesh.visual.TextureVisuals(uv=uv, material=material), process=False
    )
    floor = box((-3, -0.1, -3), (3, 0, 3))
    return write_glb([wall, floor], path)


def test_textures_are_sampled_where_the_rays_hit(tmp_path):
    mesh = load_surface_mesh(_textured_wall(tmp_path / "tex.glb"))
    assert mesh.textured and len(mesh.textures) == 1
    cfg = CameraConfig(rgb_size=16, depth_size=16, semantic=False, threads=1)
    with MeshRenderer(mesh, cfg) as r:
        assert r.lighting == "flat"
        view = r.render((0.0, 0.0, 0.0), 0.0).rgb[0]  # view 0 looks along -z at the wall
    np.testing.assert_array_equal(view[3, 3], [255, 0, 0])  # top left
    np.testing.assert_array_equal(view[3, 12], [0, 255, 0])  # top right
    np.testing.assert_array_equal(view[12, 3], [0, 0, 255])  # bottom left
    np.testing.assert_array_equal(view[12, 12], [255, 255, 255])


def test_scene_ids_resolve_under_a_folder(tmp_path):
    scan = tmp_path / "mp3d" / "abc"
    scan.mkdir(parents=True)
    write_glb(_room(), scan / "abc.glb")
    assert resolve_scene_file(tmp_path, "mp3d/abc/abc.glb") == scan / "abc.glb"
    assert resolve_scene_file(tmp_path, "abc/abc.glb") == scan / "abc.glb"
    assert resolve_scene_file(tmp_path, "mp3d/abc/abc") == scan / "abc.glb"
    with pytest.raises(EnvError, match="no mesh file"):
        resolve_scene_file(tmp_path, "mp3d/zzz/zzz.glb")


def _episode(start, goal, scene_id="mp3d/abc/abc.glb"):
    return Episode(
        "1",
        1,
        scene_id,
        start,
        quaternion_from_heading(0.0),
        (Goal(goal, 3.0),),
        Instruction("go"),
        0.0,
    )


def test_a_start_just_off_the_navigable_area_is_moved_onto_it(tmp_path):
    path = write_glb(_room(), tmp_path / "room.glb")
    env = MeshEnv(path, MeshEnvConfig(rgb_size=8, depth_size=8))
    env.reset(_episode((1.95, 0.0, 0.0), (-1.0, 0.0, 0.0)))  # 5 cm from the wall
    start = env.trajectory().positions[0]
    assert env.grid is not None and env.grid.is_navigable((start[0], start[2]))
    assert abs(start[0] - 1.95) < 0.3
    with pytest.raises(EnvError, match="start"):
        env.reset(_episode((5.0, 0.0, 0.0), (-1.0, 0.0, 0.0)))
    env.close()


def test_auto_up_axis_turns_a_z_up_glb_when_the_start_needs_it(tmp_path):
    path = tmp_path / "zup.glb"
    path.write_bytes(trimesh.Scene(_z_up(_room())).export(file_type="glb"))
    ep = _episode((0.5, 0.0, 0.5), (-1.0, 0.0, -1.0), scene_id="zup.glb")
    env = MeshEnv(path, MeshEnvConfig(rgb_size=8, depth_size=8))  # up_axis="auto"
    obs = env.reset(ep)
    assert env.scene("zup.glb").up_axis == "z"
    assert float(obs.panorama.depth[0].max()) > 1.0  # it sees the room, not the void
    env.close()
    forced = MeshEnv(path, MeshEnvConfig(rgb_size=8, depth_size=8, up_axis="y"))
    with pytest.raises(EnvError, match="walkable floor"):
        forced.reset(ep)
    forced.close()
