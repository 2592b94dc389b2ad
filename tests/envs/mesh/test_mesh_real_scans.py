"""What a real scan brings: UVs without an image, a z-up file, an open side, heights from a
navmesh, two storeys; the render and top-down commands (issue #22)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from mesh_scenes import (
    open_sided_room,
    platform_room,
    stairs_scene,
    two_storey_house,
    uv_room,
    write_glb,
)
from PIL import Image

from himemvln.bench.render_mesh import measure
from himemvln.cli.main import main
from himemvln.core import (
    Episode,
    Goal,
    GroundTruthPath,
    Instruction,
    MoveTo,
    Waypoint,
    quaternion_from_heading,
)
from himemvln.datasets.r2r import save_episodes, save_ground_truth
from himemvln.envs.base import NavigabilityQuery
from himemvln.envs.mesh import MeshEnv, MeshEnvConfig, floor_layers, load_surface_mesh
from himemvln.envs.mesh.axis import choose_up_axis
from himemvln.envs.mesh.env import MeshScene, scene_renderer
from himemvln.envs.mesh.floors import start_node
from himemvln.envs.mesh.topdown import episode_floor_map
from himemvln.envs.raycast import CameraConfig
from himemvln.errors import EnvError
from himemvln.eval.plots import image_outline, plot_episode
from himemvln.perception.describe import describe_candidates
from himemvln.perception.waypoints.depth import DepthWaypointConfig, DepthWaypointPredictor
from himemvln.perception.waypoints.freespace import FreeSpaceConfig

CAMERA = CameraConfig(rgb_size=64, depth_size=64, semantic=False)
TEXTURE = np.random.default_rng(0).integers(0, 256, (16, 16, 3)).astype(np.uint8)


def _episode(start, goal, heading=0.0, scene_id="scene"):
    return Episode(
        "1",
        1,
        scene_id,
        start,
        quaternion_from_heading(heading),
        (Goal(goal, 3.0),),
        Instruction("go"),
        0.0,
    )


def _view_std(mesh, lighting):
    with scene_renderer(mesh, CAMERA, lighting) as r:
        pano = r.render((1.2, 0.0, 1.2), 0.7)
    return float(pano.rgb.reshape(-1, 3).astype(np.float64).std(axis=0).mean())


# -- textures that aren't --------------------------------------------------------------------


def test_uvs_without_an_image_are_no_texture_and_render_with_structure(tmp_path):
    path = tmp_path / "room.ply"
    path.write_bytes(uv_room().export(file_type="ply"))
    mesh = load_surface_mesh(path)
    assert not mesh.textured  # trimesh's 2 x 2 grey placeholder is not a texture
    with scene_renderer(mesh, CAMERA, "auto") as r:
        assert r.lighting == "lambert"
    assert _view_std(mesh, "auto") > 8.0  # walls, floor and table tell apart
    assert _view_std(mesh, "flat") < 1.0  # what the placeholder gave: one flat grey
    with pytest.raises(EnvError, match="no texture image"):
        scene_renderer(mesh, CAMERA, "textured")


def test_the_same_geometry_with_a_real_texture_renders_textured(tmp_path):
    mesh = load_surface_mesh(write_glb([uv_room(TEXTURE)], tmp_path / "room.glb"))
    assert mesh.textured and len(mesh.textures) == 1
    with scene_renderer(mesh, CAMERA, "auto") as r:
        assert r.lighting == "flat"
        pano = r.render((1.2, 0.0, 1.2), 0.7)
    colours = {tuple(c) for c in pano.rgb.reshape(-1, 3).tolist()}
    assert len(colours) > 100  # the texture's random texels (times glTF's colour factor)
    assert _view_std(mesh, "auto") > 20.0
    assert _view_std(mesh, "flat") < 1.0  # flat: per-face colours, the texture dropped


def test_env_lighting_is_checked():
    with pytest.raises(ValueError, match="lighting must be one of"):
        MeshEnvConfig(lighting="shiny")  # type: ignore[arg-type]


# -- up axes ---------------------------------------------------------------------------------


def _z_up(parts):
    """The y-up parts as a z-up file stores them: (x, y, z) -> (x, -z, y)."""
    out = []
    for p in parts:
        q = p.copy()
        v = np.asarray(q.vertices)
        q.vertices = np.stack([v[:, 0], -v[:, 2], v[:, 1]], axis=1)
        out.append(q)
    return out


def _bench_render_mesh(capsys, scene, *flags):
    assert (
        main(["bench", "render-mesh", "--scene", str(scene), "--repeats", "1", "--json", *flags])
        == 0
    )
    return json.loads(capsys.readouterr().out)


def test_a_z_up_scene_in_bench_render_mesh_is_detected(tmp_path, capsys):
    parts = open_sided_room(backdrop=False)
    zup = write_glb(_z_up(parts), tmp_path / "zup.glb")
    auto = _bench_render_mesh(capsys, zup)  # the command, as the issue ran it
    forced = _bench_render_mesh(capsys, zup, "--up-axis", "z")
    assert auto["up_axis"]["axis"] == "z" and auto["up_axis"]["plausible"]
    assert auto["scene"]["navigable_m2"] == forced["scene"]["navigable_m2"]
    yup = measure(write_glb(parts, tmp_path / "yup.glb"), repeats=1)
    assert yup["scene"]["navigable_m2"] == auto["scene"]["navigable_m2"]
    wrong = measure(zup, repeats=1, up_axis="y")  # the agent on a wall: flagged
    assert not wrong["up_axis"]["plausible"]


def test_the_env_reads_a_z_up_scene_from_its_start_and_warns_on_a_forced_wrong_axis(
    tmp_path, caplog
):
    zup = write_glb(_z_up(open_sided_room(backdrop=False)), tmp_path / "zup.glb")
    env = MeshEnv(zup, MeshEnvConfig(rgb_size=16, depth_size=16, semantic=False))
    env.reset(_episode((1.0, 0.0, 1.0), (5.0, 0.0, 1.0)))
    assert env.scene("scene").up_axis == "z"
    env.close()
    raw = load_surface_mesh(zup)
    with caplog.at_level("WARNING"):
        choice = choose_up_axis(raw, "y", where="zup.glb")
    assert not choice.plausible and "probably a wall" in caplog.text


# -- open edges ------------------------------------------------------------------------------


LURE = (3.0, 7.0)  # beyond the open side: a route that heads out of the opening


def _walk_towards_the_opening(env, predictor, starts, steps=8):
    """Take, at each step, the candidate landing nearest LURE; (collisions per episode,
    candidates off the navigable floor, candidates)."""
    collisions, off, total = [], 0, 0
    for sx, sz, heading in starts:
        obs = env.reset(_episode((sx, 0.0, sz), (3.0, 0.0, 2.8), heading))
        came = None
        for _ in range(steps):
            x, _, z = obs.pose.position
            best, best_d = None, math.inf
            for w in predictor.predict(obs.panorama, came_from=came):
                a = obs.pose.heading + w.angle
                p = (x - math.sin(a) * w.distance, z - math.cos(a) * w.distance)
                total += 1
                off += not env.is_navigable(p)
                d = math.dist(p, LURE)
                if d < best_d:
                    best, best_d = w, d
            if best is None:
                break
            obs = env.step(MoveTo(best.angle, best.distance)).observation
            came = math.pi
        collisions.append(env.trajectory().collisions)
    return float(np.mean(collisions)), off, total


def test_an_open_side_gets_no_candidate_beyond_the_edge_and_collisions_fall(tmp_path):
    env = MeshEnv(
        write_glb(open_sided_room(), tmp_path / "open.glb"),
        MeshEnvConfig(rgb_size=16, semantic=False),
    )
    assert isinstance(env, NavigabilityQuery)
    with pytest.raises(EnvError, match="before reset"):
        env.is_navigable((1.0, 0.0, 1.0))
    starts = [(1.0, 1.0, 0.0), (4.5, 2.8, 3.0)]
    with_drops = _walk_towards_the_opening(env, DepthWaypointPredictor(), starts)
    blind = DepthWaypointPredictor(
        DepthWaypointConfig(free_space=FreeSpaceConfig(no_return_drops=False))
    )
    without = _walk_towards_the_opening(env, blind, starts)
    env.close()
    assert with_drops[1] == 0 and with_drops[2] > 40  # no candidate off the floor
    assert without[1] > 10  # before: candidates over the edge
    assert with_drops[0] < 0.25 * without[0]  # and the agent no longer slides along it


# -- heights ---------------------------------------------------------------------------------


def test_positions_follow_the_episode_height_convention(tmp_path):
    path = write_glb(open_sided_room(backdrop=False), tmp_path / "open.glb")
    env = MeshEnv(path, MeshEnvConfig(rgb_size=16, depth_size=16, semantic=False))
    obs_floor = env.reset(_episode((1.0, 0.0, 1.0), (5.0, 0.0, 1.0)))
    obs_navmesh = env.reset(_episode((1.0, 0.18, 1.0), (5.0, 0.18, 1.0)))  # a navmesh's height
    assert env.height_offset == pytest.approx(0.18, abs=1e-4)
    # the camera stands on the mesh either way
    assert np.array_equal(obs_floor.panorama.depth, obs_navmesh.panorama.depth)
    env.step(MoveTo(-math.pi / 2, 1.0))
    ys = [p[1] for p in env.trajectory().positions]
    assert len(ys) == 5 and ys == pytest.approx([0.18] * 5, abs=1e-4)
    env.close()


# -- render and top-down commands ------------------------------------------------------------


def test_render_and_topdown_commands_write_images_of_the_documented_size(tmp_path, capsys):
    path = write_glb(open_sided_room(backdrop=False), tmp_path / "open.glb")
    pano, top = tmp_path / "pano.png", tmp_path / "top.png"
    args = [
        "render",
        "--scene",
        str(path),
        "--position",
        "2,0,2",
        "--heading",
        "90",
        "--size",
        "32",
        "--out",
        str(pano),
        "--topdown",
        str(top),
        "--cell-px",
        "3",
    ]
    assert main(args) == 0
    assert Image.open(pano).size == (12 * 32, 3 * 32)  # RGB, depth, semantics rows
    grid = MeshScene(path, MeshEnvConfig()).level((2.0, 0.0, 2.0))
    rows, cols = grid.navigable.shape
    assert Image.open(top).size == (3 * cols, 3 * rows)
    image = np.asarray(Image.open(top))
    assert len({tuple(c) for c in image.reshape(-1, 3).tolist()}) >= 3  # floor, rim, no floor
    assert "y-up" in capsys.readouterr().out
    assert main(["render", "--scene", str(path)]) != 0  # nothing to write
    assert "nothing to write" in capsys.readouterr().err


# -- two storeys -----------------------------------------------------------------------------


def test_two_storeys_joined_by_stairs(tmp_path):
    top = 18 * 0.17
    path = write_glb(two_storey_house(), tmp_path / "house.glb")
    layers = floor_layers(load_surface_mesh(path))
    ground = start_node(layers, (2.5, 0.0, 0.7))
    balcony = start_node(layers, (2.5, top, 0.7))  # right above it
    assert layers.heights[ground] == pytest.approx(0.0, abs=1e-3)
    assert layers.heights[balcony] == pytest.approx(top, abs=1e-3)  # the start's floor
    assert layers.component[ground] == layers.component[balcony]  # the stairs join them
    scene = MeshScene(path, MeshEnvConfig(semantic=False))
    for y in (0.0, top):  # the level grid under each start holds that start's floor
        assert scene.level((2.5, y, 0.7)).floor_height((2.5, 0.7)) == pytest.approx(y, abs=1e-3)
    env = MeshEnv(path, MeshEnvConfig(rgb_size=16, depth_size=16, semantic=False))
    env.reset(_episode((2.0, 0.0, 2.2), (7.5, top, 2.0)))  # up the stairs to the wing
    d0 = env.trajectory().geodesic_distances[0]
    assert math.isfinite(d0) and d0 > math.dist((2.0, 2.2), (7.5, 2.0)) + 1.0  # via the flight
    env.close()


# -- descriptions without labels -------------------------------------------------------------


def test_without_labels_candidates_are_described_by_geometry(tmp_path):
    scene = MeshScene(write_glb(stairs_scene(), tmp_path / "stairs.glb"), MeshEnvConfig())
    ahead, back = Waypoint(0.0, 1.5, 1.0), Waypoint(math.pi, 1.5, 1.0)
    foot = scene.renderer.render((0.5, 0.0, 0.6), -math.pi / 2)  # facing the flight (+x)
    assert set(foot.labels) == {0}  # no annotation files: only "nothing"
    up, away = describe_candidates(foot, [ahead, back])
    assert up.geometry[0] == "stairs up" and "stairs" not in " ".join(away.geometry)
    assert up.text().startswith("[0] front 0°, 1.50 m: stairs up; open floor")
    top = scene.renderer.render((5.8, 1.7, 0.6), math.pi / 2)  # at the top, facing down
    assert describe_candidates(top, [ahead])[0].geometry[0] == "stairs or a step down"
    edge = MeshScene(write_glb(open_sided_room(), tmp_path / "open.glb"), MeshEnvConfig())
    pano = edge.renderer.render((3.0, 0.0, 3.2), math.pi)  # 0.8 m from the open side
    assert describe_candidates(pano, [Waypoint(0.0, 0.5, 1.0)])[0].geometry[0] == "drop-off"


def test_eval_maps_of_a_mesh_scene_draw_its_floor(tmp_path):
    path = write_glb(open_sided_room(backdrop=False), tmp_path / "open.glb")
    env = MeshEnv(path, MeshEnvConfig(rgb_size=16, depth_size=16, semantic=False))
    episode = _episode((1.0, 0.0, 1.0), (5.0, 0.0, 3.0))
    env.reset(episode)
    env.step(MoveTo(-math.pi / 2, 2.0))
    rec = env.trajectory()
    line = {"positions": [list(p) for p in rec.positions], "decision_indices": [0, 8]}
    image, extent = episode_floor_map(env, episode)
    assert image.shape[:2] == env.grid.navigable.shape and extent[0] < 0.0 < 6.0 < extent[1]
    out = plot_episode(tmp_path / "map.png", line, episode, None, image_outline(image, extent))
    pixels = np.asarray(Image.open(out).convert("RGB")).reshape(-1, 3)
    floor = (pixels == image[env.grid.navigable][0]).all(axis=1)  # a navigable floor's colour
    assert floor.mean() > 0.05
    blank = plot_episode(tmp_path / "blank.png", line, episode, None, None)
    assert (
        np.asarray(Image.open(blank).convert("RGB")).reshape(-1, 3) == image[env.grid.navigable][0]
    ).all(axis=1).mean() == 0.0
    env.close()


def test_with_navigable_only_the_agent_keeps_candidates_on_the_floor(tmp_path):
    """waypoints.navigable_only: the runner hands the env's is_navigable to the agent, which
    drops candidates landing off the floor (here: the predictor blind to drops, so some do)."""
    from himemvln.agent import AgentConfig, HiMemVLNAgent
    from himemvln.eval.episode_loop import run_episode
    from himemvln.navigator import make_navigator

    env = MeshEnv(
        write_glb(open_sided_room(), tmp_path / "open.glb"),
        MeshEnvConfig(rgb_size=16, semantic=False, max_decision_steps=6),
    )
    blind = DepthWaypointPredictor(
        DepthWaypointConfig(free_space=FreeSpaceConfig(no_return_drops=False))
    )
    episode = _episode((3.0, 0.0, 2.6), (3.0, 0.0, 3.5), heading=math.pi)  # facing the edge
    off_floor = {}
    for on in (False, True):
        agent = HiMemVLNAgent(
            blind,
            None,
            None,
            None,
            None,
            make_navigator("heuristic"),
            AgentConfig(navigable_candidates=on, max_decision_steps=6),
        )
        outcome = run_episode(env, agent, episode, seed=0)
        assert outcome.error is None
        env.reset(episode)  # the floor test of the episode's level
        off_floor[on] = sum(
            not env.is_navigable(_landing(step.pose, c.angle, c.distance))
            for step in outcome.log.steps
            for c in step.candidates
        )
    env.close()
    assert off_floor[False] > 0 and off_floor[True] == 0


def _platform_split(tmp_path):
    """platform_room as an R2R-CE split: starts and goals on the platform (x < 4), each start
    facing the lower half (+x)."""
    scenes = tmp_path / "scenes"
    scenes.mkdir()
    write_glb(platform_room(), scenes / "platform.glb")
    episodes, gt = [], {}
    for i, (start, goal) in enumerate(
        [
            ((2.0, 0.0, 3.0), (3.2, 0.0, 5.0)),
            ((1.0, 0.0, 1.5), (3.3, 0.0, 1.0)),
            ((3.0, 0.0, 4.5), (0.8, 0.0, 0.8)),
        ],
        1,
    ):
        eid = str(i)
        episodes.append(
            Episode(
                eid,
                i,
                "platform",
                start,
                quaternion_from_heading(-math.pi / 2),
                (Goal(goal, 3.0),),
                Instruction("Walk to the edge of the platform and stop there."),
                math.dist(start, goal),
                reference_path=(start, goal),
            )
        )
        gt[eid] = GroundTruthPath(eid, (start, goal), (1, 0), 1)
    save_episodes(tmp_path / "ep.json.gz", episodes)
    save_ground_truth(tmp_path / "ep_gt.json.gz", gt)
    return {e.episode_id: e for e in episodes}, scenes


def test_eval_env_mesh_with_navigable_candidates_keeps_them_on_the_start_level(tmp_path):
    """End to end (himemvln eval --env mesh): from a platform 0.3 m above the rest of the room,
    with no steps, the depth predictor offers candidates on the lower floor (it is seen, so no
    drop); agent.navigable_candidates=true, through the config and the runner, drops them."""
    episodes, scenes = _platform_split(tmp_path)
    env = MeshEnv(scenes, MeshEnvConfig(rgb_size=16, depth_size=16, semantic=False))
    off_floor = {}
    for on in (False, True):
        out = tmp_path / f"run-{on}"
        argv = [
            "eval",
            "--env",
            "mesh",
            "--episodes",
            str(tmp_path / "ep.json.gz"),
            "--gt",
            str(tmp_path / "ep_gt.json.gz"),
            "--scenes-dir",
            str(scenes),
            "--out",
            str(out),
            "--quiet",
            "--no-plots",
            "--no-localer",
            "--set",
            "env.rgb_size=32",
            "--set",
            "env.depth_size=32",
            "--set",
            "env.max_decision_steps=5",
            "--set",
            f"agent.navigable_candidates={str(on).lower()}",
        ]
        assert main(argv) == 0
        lines = [json.loads(x) for x in (out / "episodes.jsonl").read_text().splitlines()]
        assert len(lines) == 3 and all(line["error"] is None for line in lines)
        off_floor[on] = 0
        for line in lines:
            env.reset(episodes[line["episode_id"]])  # the floor test of the episode's level
            for step in line["log"]["steps"]:
                pose = step["pose"]
                for c in step["candidates"]:
                    point = _landing_xyz(
                        pose["position"], pose["heading"] + c["angle"], c["distance"]
                    )
                    off_floor[on] += not env.is_navigable(point)
    env.close()
    assert off_floor[False] > 0 and off_floor[True] == 0


def _landing_xyz(position, heading, distance):
    x, y, z = position
    return (x - math.sin(heading) * distance, y, z - math.cos(heading) * distance)


def _landing(pose, angle, distance):
    x, y, z = pose.position
    a = pose.heading + angle
    return (x - math.sin(a) * distance, y, z - math.cos(a) * distance)
