"""``himemvln bench render-mesh`` on a small synthetic scene."""

from __future__ import annotations

import json

import pytest
import trimesh

from himemvln.bench.render_mesh import synthetic_scene
from himemvln.cli.main import main


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return synthetic_scene(tmp_path_factory.mktemp("bench"), faces=30_000, seed=3)


def test_synthetic_scene_is_subdivided_towards_the_target(scene):
    faces = sum(len(g.faces) for g in trimesh.load(scene, force="scene").geometry.values())
    assert 15_000 < faces < 60_000  # the power-of-four multiple nearest 30 k


def test_cli_reports_every_figure_as_json(scene, capsys):
    assert main(["bench", "render-mesh", "--scene", str(scene), "--repeats", "1", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["bench"] == "render-mesh"
    figures = {r["figure"]: r for r in data["results"]}
    assert set(figures) == {"panorama", "geodesic_field"}
    assert figures["panorama"]["median_ms"] > 0 and figures["panorama"]["target_ms"] == 170.0
    assert set(data["once_ms"]) == {"load", "embree_scene", "floors", "level"}
    assert data["scene"]["navigable_m2"] > 10 and data["scene"]["labels"] > 3


def test_a_missing_scene_is_reported(tmp_path, capsys):
    assert main(["bench", "render-mesh", "--scene", str(tmp_path / "none.glb")]) != 0
    assert "no such scene mesh file" in capsys.readouterr().err


def test_bench_render_env_mesh_runs_the_mesh_bench(scene, capsys):
    args = ["bench", "render", "--env", "mesh", "--scene", str(scene), "--repeats", "1", "--json"]
    assert main(args) == 0
    assert json.loads(capsys.readouterr().out)["bench"] == "render-mesh"
