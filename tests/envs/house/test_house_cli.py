"""``himemvln render`` and ``himemvln bench render``."""

from __future__ import annotations

import dataclasses
import json

import pytest
from house_fixtures import make_episode
from PIL import Image

from himemvln.cli.main import main
from himemvln.datasets.r2r import save_episodes


def test_render_a_house_spec(house3, tmp_path, capsys) -> None:
    spec_path = house3.save(tmp_path / f"{house3.house_id}.json")
    out = tmp_path / "pano.png"
    assert main(["render", "--house", str(spec_path), "--size", "24", "--out", str(out)]) == 0
    img = Image.open(out)
    assert img.size == (12 * 24, 3 * 24)  # 12 views; rows RGB, depth, semantics
    assert "wrote" in capsys.readouterr().out


def test_render_an_episode_from_an_episodes_file(house3, grid3, tmp_path, capsys) -> None:
    houses = tmp_path / "houses"
    house3.save(houses / f"{house3.house_id}.json")
    start = grid3.nearest_navigable(house3.rooms[0].center, main_only=True)
    goal = grid3.nearest_navigable(house3.rooms[-1].center, main_only=True)
    episodes = tmp_path / "mine.json.gz"
    ep = make_episode(house3, start, goal, episode_id="42")
    ep = dataclasses.replace(ep, reference_path=(ep.start_position, ep.goal_position))
    save_episodes(episodes, [ep])
    out = tmp_path / "ep.png"
    assert (
        main(
            [
                "render",
                "--split",
                str(episodes),
                "--episode",
                "42",
                "--size",
                "16",
                "--heading",
                "90",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert Image.open(out).size == (12 * 16, 3 * 16)
    assert "heading 90.0 deg" in capsys.readouterr().out
    assert main(["render", "--split", str(episodes), "--episode", "7", "--out", str(out)]) == 2
    assert "no episode '7'" in capsys.readouterr().err


def test_render_bad_position(house3, tmp_path, capsys) -> None:
    spec_path = house3.save(tmp_path / "h.json")
    assert (
        main(
            [
                "render",
                "--house",
                str(spec_path),
                "--position",
                "1,2",
                "--size",
                "8",
                "--out",
                str(tmp_path / "a.png"),
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "render",
                "--house",
                str(spec_path),
                "--position",
                "x",
                "--out",
                str(tmp_path / "a.png"),
            ]
        )
        == 2
    )
    assert "--position" in capsys.readouterr().err


@pytest.mark.slow
def test_bench_render_json(capsys) -> None:
    assert main(["bench", "render", "--repeats", "1", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    figures = {r["figure"]: r for r in data["results"]}
    assert set(figures) == {"panorama", "step", "geodesic_field", "fmm_floor"}
    assert figures["panorama"]["target_ms"] == 150.0
    assert figures["geodesic_field"]["target_ms"] == 30.0
    assert figures["fmm_floor"]["target_ms"] is None and figures["fmm_floor"]["median_ms"] > 0
    assert data["house"]["size_m"] == [20.0, 20.0]
