"""``himemvln eval --env habitat``: in-process and with a sidecar per worker, same episodes."""

from __future__ import annotations

import dataclasses
import json
import math
import sys

import pytest
from habitat_double import DOUBLE_DIR, PYTHON, habitat_sim_double, make_episode

from himemvln.cli.main import main
from himemvln.core import GroundTruthPath
from himemvln.datasets.r2r import save_episodes, save_ground_truth
from himemvln.eval.config import load_config


@pytest.fixture
def habitat_split(tmp_path, scenes_dir):
    episodes = [
        make_episode(start=(0.0, 0.0, 1.0), heading=0.3, goal=(3.0, 0.0, -1.0), episode_id="1"),
        make_episode(
            start=(-1.0, 0.0, -1.0),
            heading=2.0,
            goal=(2.5, 0.0, 1.5),
            episode_id="2",
            scene_id="mp3d/otherScan/otherScan.glb",
        ),
    ]
    episodes = [
        dataclasses.replace(e, reference_path=(e.start_position, e.goal_position)) for e in episodes
    ]
    save_episodes(tmp_path / "ep.json.gz", episodes)
    gt = {
        e.episode_id: GroundTruthPath(e.episode_id, (e.start_position, e.goal_position), (1, 0), 1)
        for e in episodes
    }
    save_ground_truth(tmp_path / "ep_gt.json.gz", gt)
    return tmp_path


def _eval(split, out, *extra):
    argv = [
        "eval",
        "--env",
        "habitat",
        "--episodes",
        str(split / "ep.json.gz"),
        "--gt",
        str(split / "ep_gt.json.gz"),
        "--scenes-dir",
        str(split),
        "--out",
        str(out),
        "--quiet",
        "--set",
        "env.rgb_size=32",
        "--set",
        "env.depth_size=32",
        "--set",
        "env.max_decision_steps=4",
        "--set",
        "localer.enabled=false",
        *extra,
    ]
    assert main(argv) == 0
    lines = [json.loads(x) for x in (out / "episodes.jsonl").read_text().splitlines()]
    assert all(line["error"] is None for line in lines), lines
    return {line["episode_id"]: line for line in lines}


def test_eval_in_process_and_through_sidecars_give_the_same_episodes(
    habitat_split, tmp_path, monkeypatch
):
    fields = ("positions", "geodesic_distances", "decision_indices", "collisions", "stopped")
    monkeypatch.setitem(sys.modules, "habitat_sim", habitat_sim_double("0.3.4"))
    local = _eval(habitat_split, tmp_path / "local")
    monkeypatch.delitem(sys.modules, "habitat_sim")
    monkeypatch.setenv("PYTHONPATH", str(DOUBLE_DIR))
    monkeypatch.setenv("HABITAT_SIM_DOUBLE_VERSION", "0.3.4")
    remote = _eval(
        habitat_split,
        tmp_path / "sidecar",
        "--set",
        f"env.habitat_python={PYTHON}",
        "--set",
        "run.workers=2",
    )
    assert set(local) == set(remote) == {"1", "2"}
    for eid in local:
        assert len(local[eid]["positions"]) > 1
        for field in fields:
            assert local[eid][field] == remote[eid][field], (eid, field)
    assert all(math.isfinite(d) for line in local.values() for d in line["geodesic_distances"])


def test_habitat_keys_and_their_checks(habitat_split, tmp_path):
    cfg = load_config(
        None,
        [
            "env.kind=habitat",
            "env.scene_dataset_config=/d/mp3d.json",
            "env.habitat_server=unix:///tmp/h.sock",
        ],
    )
    assert cfg.env.scene_dataset_config == "/d/mp3d.json"
    from himemvln.errors import ConfigError, EnvError
    from himemvln.eval.factory import build_env, resolve_dataset

    dataset = resolve_dataset(
        cfg.run.model_copy(
            update={
                "episodes": str(habitat_split / "ep.json.gz"),
                "gt": str(habitat_split / "ep_gt.json.gz"),
            }
        )
    )
    with pytest.raises(EnvError, match="cannot connect to the habitat sidecar at unix:///tmp/h"):
        build_env(cfg, dataset)
    two = load_config(
        None, ["env.habitat_server=unix:///tmp/h.sock", "run.workers=2", "env.kind=habitat"]
    )
    with pytest.raises(ConfigError, match="one client at a time.*env.habitat_python"):
        build_env(two, dataset)
    both = load_config(
        None,
        [
            "env.kind=habitat",
            "env.habitat_server=unix:///tmp/h.sock",
            "env.habitat_python=/usr/bin/python3",
        ],
    )
    with pytest.raises(ConfigError, match="set one of them"):
        build_env(both, dataset)


@pytest.mark.parametrize(("tagger", "cameras"), [("sim", 36), ("none", 24), ("ram", 24)])
def test_semantic_cameras_only_for_the_tagger_that_reads_them(
    habitat_split, monkeypatch, tagger, cameras
):
    from himemvln.eval.factory import build_env, resolve_dataset

    monkeypatch.setitem(sys.modules, "habitat_sim", habitat_sim_double("0.3.4"))
    cfg = load_config(
        None,
        [
            "env.kind=habitat",
            f"describer.tagger={tagger}",
            f"run.episodes={habitat_split / 'ep.json.gz'}",
            f"run.gt={habitat_split / 'ep_gt.json.gz'}",
            f"env.scenes_dir={habitat_split}",
        ],
    )
    env = build_env(cfg, resolve_dataset(cfg.run))
    env.reset(resolve_dataset(cfg.run).episodes[0])
    assert len(env.backend.session.sim.config.agents[0].sensor_specifications) == cameras
    env.close()
