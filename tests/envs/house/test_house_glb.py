"""glb export: loads back with trimesh, faces and instance ids recoverable."""

from __future__ import annotations

import json

import numpy as np
import trimesh

from himemvln.envs.house.mesh import build_mesh, export_glb, load_glb


def test_glb_round_trip(house3, tmp_path) -> None:
    path = export_glb(house3, tmp_path / "house.glb")
    mesh = build_mesh(house3)
    scene = trimesh.load(path, force="scene")
    assert sum(len(g.faces) for g in scene.geometry.values()) == mesh.num_faces
    combined, ids, labels = load_glb(path)
    assert len(combined.faces) == mesh.num_faces == len(ids)
    assert labels == mesh.labels
    # every instance keeps its faces, and its geometry
    counts = np.bincount(ids, minlength=len(labels))
    assert np.array_equal(counts, np.bincount(mesh.instance_ids, minlength=len(labels)))
    for inst in np.unique(mesh.instance_ids)[:20]:
        a = np.sort(mesh.triangles[mesh.instance_ids == inst].reshape(-1, 3), axis=0)
        b = np.sort(np.asarray(combined.triangles)[ids == inst].reshape(-1, 3), axis=0)
        assert np.allclose(a, b, atol=1e-5)
    bounds = np.asarray(combined.bounds)
    x0, z0, x1, z1 = house3.bounds()
    assert bounds[0][1] == 0.0 and abs(bounds[1][1] - house3.wall_height) < 1e-5
    assert bounds[0][0] <= x0 and bounds[1][0] >= x1
    sidecar = json.loads((tmp_path / "house.labels.json").read_text())
    assert sidecar["house_id"] == house3.house_id
    assert len(sidecar["labels"]) == len(labels)
