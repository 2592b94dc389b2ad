"""The shared pieces the mesh env is built from: the grid (fields, walking), the renderer's
geometry, and the episode recorder."""

from __future__ import annotations

import math

import numpy as np
import pytest

from himemvln.envs.grid import GridFrame, NavigableGrid, slope_speed, walk
from himemvln.envs.raycast import CameraConfig, MeshRenderer, SurfaceMesh, view_directions
from himemvln.envs.recording import EpisodeRecorder
from himemvln.errors import EnvError


def _open_grid(rows=80, cols=80, cell=0.05, wall_col=None, gap=None, heights=None):
    frame = GridFrame((0.0, 0.0), cell, (rows, cols))
    nav = np.ones((rows, cols), bool)
    nav[[0, -1], :] = False
    nav[:, [0, -1]] = False
    if wall_col is not None:
        nav[:, wall_col] = False
        if gap is not None:
            nav[gap[0] : gap[1], wall_col] = True
    return NavigableGrid(frame, nav, heights=heights)


def test_the_field_is_the_straight_distance_in_the_open():
    g = _open_grid()
    assert g.geodesic_distance((1.0, 1.0), (3.0, 2.5)) == pytest.approx(2.5, rel=0.01)


def test_the_field_goes_round_a_wall_through_its_gap():
    g = _open_grid(wall_col=40, gap=(60, 70))  # wall at x = 2.0, open for z in [3.0, 3.5]
    d = g.geodesic_distance((1.0, 1.0), (3.0, 1.0))
    via_gap = math.dist((1.0, 1.0), (2.0, 3.1)) + math.dist((2.0, 3.1), (3.0, 1.0))
    assert d == pytest.approx(via_gap, rel=0.03)
    assert d > 2.0 + 1.0


def test_a_goal_off_the_grid_snaps_or_raises():
    g = _open_grid()
    assert math.isfinite(g.geodesic_distance((1.0, 1.0), (0.01, 1.0)))  # in the border
    with pytest.raises(EnvError, match="off the navigable area"):
        g.geodesic_field((10.0, 10.0))


def test_a_ramp_is_longer_than_its_plan():
    rows, cols = 40, 120
    xs = (np.arange(cols) + 0.5) * 0.05
    heights = np.tile(np.clip((xs - 1.5) * 0.5, 0.0, 1.0), (rows, 1))  # 2 m ramp, 1 m rise
    g = _open_grid(rows, cols, heights=heights)
    d = g.geodesic_distance((0.5, 1.0), (5.5, 1.0))
    assert d == pytest.approx(3.0 + math.hypot(2.0, 1.0), rel=0.02)
    assert slope_speed(np.zeros((5, 5)), np.ones((5, 5), bool), 0.05) is None


def test_a_sloped_field_on_its_component_box_matches_the_whole_grid():
    import skfmm

    # a ramp in the left part, and a separate strip (its own component) on the right: the
    # field marches on the goal component's box alone, with that box's speeds
    rows, cols = 40, 120
    xs = (np.arange(cols) + 0.5) * 0.05
    heights = np.tile(np.clip((xs - 1.5) * 0.5, 0.0, 1.0), (rows, 1))
    g = _open_grid(rows, cols, wall_col=90, heights=heights)
    assert g.num_components == 2
    goal = (1.0, 1.0)
    got = g.geodesic_field(goal).distance
    fx, fz = g.frame.centres()
    euclid = np.hypot(fx - goal[0], fz - goal[1])
    r0 = 3 * g.cell
    phi = np.ma.MaskedArray(euclid - r0, mask=~g.navigable)
    d = skfmm.travel_time(phi, g.speed, dx=g.cell)
    want = np.where(np.ma.getmaskarray(d), np.inf, np.ma.getdata(d) + r0)
    inside = (euclid < r0) & g.navigable
    want[inside] = euclid[inside]
    want[g.labels != g.component_of(goal)] = np.inf
    assert np.array_equal(np.isfinite(got), np.isfinite(want))
    finite = np.isfinite(want)
    assert np.abs(got[finite] - want[finite]).max() <= 1e-9


def test_walk_takes_full_steps_slides_along_walls_and_stops_when_blocked():
    g = _open_grid(wall_col=40)  # a wall at x = 2.0 from z = 0 to 4
    res = walk(g, (1.0, 2.0), -math.pi / 2, 3)  # facing +x
    np.testing.assert_allclose(res.points, [(1.25, 2.0), (1.5, 2.0), (1.75, 2.0)], atol=1e-9)
    assert res.collisions == 0
    slide = walk(g, (1.8, 2.0), -math.pi / 2 - 0.4, 2)  # into the wall, a little towards +z
    assert slide.collisions >= 1 and slide.points
    assert all(p[0] < 2.0 for p in slide.points) and slide.points[-1][1] > 2.0
    head_on = walk(g, (1.85, 2.0), -math.pi / 2, 2, allow_sliding=False)
    assert head_on.points == () and head_on.collisions == 1  # blocked: the walk ends


def test_surface_mesh_normals_follow_the_winding():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 0, -1]], np.float32)  # counter-clockwise from above
    m = SurfaceMesh(
        v, np.array([[0, 1, 2]], np.int32), np.ones((1, 3), np.float32), np.zeros(1, np.int32)
    )
    np.testing.assert_allclose(m.face_normals(), [[0, 1, 0]], atol=1e-6)
    with pytest.raises(ValueError, match="one entry per face"):
        SurfaceMesh(
            v, np.array([[0, 1, 2]], np.int32), np.ones((2, 3), np.float32), np.zeros(1, np.int32)
        )


def test_view_k_looks_k_times_thirty_degrees_left():
    d = view_directions(3, 90.0)
    centre = d[:, 1, 1]
    for k in range(12):
        h = k * math.pi / 6
        np.testing.assert_allclose(centre[k], [-math.sin(h), 0.0, -math.cos(h)], atol=1e-6)


def test_depth_is_z_depth_to_a_wall():
    # a big wall at z = -2 facing +z: every pixel of view 0 reads 2 m (z-depth, not range)
    v = np.array([[-9, -9, -2], [9, -9, -2], [9, 9, -2], [-9, 9, -2]], np.float32)
    f = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    m = SurfaceMesh(v, f, np.ones((2, 3), np.float32), np.array([5, 5], np.int32))
    with MeshRenderer(m, CameraConfig(rgb_size=8, depth_size=8, threads=1)) as r:
        pano = r.render((0.0, 0.0, 0.0), 0.0)
    np.testing.assert_allclose(pano.depth[0], 2.0, atol=1e-5)
    assert (pano.semantic[0] == 5).all() and (pano.depth[6] == 0).all()  # view 6: behind


def test_recorder_counts_steps_and_truncates():
    rec = EpisodeRecorder("e", (0.0, 0.0, 0.0), 5.0, 0.0, max_decision_steps=2)
    rec.add_move([(0.25, 0.0, 0.0)], [4.75], collisions=1, heading=0.1)
    assert not rec.done
    rec.add_move([], [], collisions=0, heading=0.2)
    assert rec.truncated and not rec.stopped
    t = rec.record()
    assert t.decision_indices == (0, 1, 1) and t.collisions == 1 and t.headings == (0.1, 0.2)
    with pytest.raises(EnvError, match="reset"):
        rec.add_stop(0.0)


def test_the_field_gradient_points_away_from_the_goal():
    g = _open_grid()
    gx, gz = g.geodesic_field((3.0, 2.0)).gradient()
    r, c = g.frame.to_cell((1.0, 2.0))
    assert gx[r, c] == pytest.approx(-1.0, abs=0.05) and abs(gz[r, c]) < 0.05
    assert (gx[~g.navigable] == 0).all()
