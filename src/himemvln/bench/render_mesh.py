"""``himemvln bench render --env mesh``: speed of the mesh scenes — panorama and navigable grid.

- load: reading the scene file into the renderer's mesh (trimesh), textures included;
- floors: the navigable space from the mesh (downward rays through every 5 cm cell, steep-face
  samples, step connectivity) — once per scene;
- level: the height map and erosion of the start's level — once per level;
- panorama: one full panorama (12 x 224 RGB, 12 x 256 depth, ids) from random navigable
  poses; target <= 170 ms on a 1.3 M triangle mesh (what Embree gives on two cores);
- geodesic field: fast marching over the level to a fresh goal.

The up axis is the mesh env's detection (:func:`~himemvln.envs.mesh.axis.choose_up_axis`: the
larger up-facing area; ``--up-axis`` forces it), printed with the up-facing area of both
readings and a warning when the one used puts the agent on a wall. ``--lighting`` is the mesh
env's ``env.lighting``.

With ``--scene FILE`` the scene is that mesh; without it a large synthetic one is made: a
house of the house world exported to .glb and its triangles subdivided to the nearest
multiple of four of ``--faces`` there is (a Matterport3D scene has 0.5-1.5 M). Times are medians of
``--repeats`` runs after two warm-up runs, wall clock, with the CPU time of all threads and
the load average beside them (a shared machine reads slower).
"""

from __future__ import annotations

import argparse
import logging
import os
import random
import statistics
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from himemvln.envs.mesh.axis import AxisRequest
    from himemvln.envs.mesh.env import SceneLighting

logger = logging.getLogger(__name__)

TARGETS_MS = {"panorama": 170.0}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The mesh-only options (``--repeats``, ``--threads`` and ``--json`` are shared with the
    house bench, which ``bench render --env mesh`` extends)."""
    parser.add_argument(
        "--scene",
        metavar="FILE",
        help="a scene mesh (.glb, .ply, .obj); "
        "default: a synthetic house subdivided to --faces triangles",
    )
    parser.add_argument(
        "--up-axis",
        choices=("auto", "y", "z"),
        default="auto",
        help="the mesh's up axis (default auto: detected; Matterport's raw .obj/.ply are z-up)",
    )
    parser.add_argument(
        "--lighting",
        choices=("auto", "lambert", "textured", "flat"),
        default="auto",
        help="env.lighting of the mesh env (docs/mesh.md)",
    )
    parser.add_argument(
        "--faces",
        type=int,
        default=1_300_000,
        help="triangles of the synthetic scene (default 1.3 M)",
    )


def register(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "render-mesh",
        help="mesh scenes: panorama and navigable-grid times",
        description="Panorama time (target <= 170 ms on a 1.3 M triangle mesh) and the time "
        "to build the navigable grid of a scene mesh.",
    )
    add_arguments(parser)
    parser.add_argument("--repeats", type=int, default=10, help="timed panoramas")
    parser.add_argument(
        "--threads", type=int, default=0, help="render threads (default 0: min(2, cpu count))"
    )
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.set_defaults(func=run)


def synthetic_scene(out_dir: Path, faces: int, seed: int = 7) -> Path:
    """A house exported to .glb and subdivided to about ``faces`` triangles."""
    import numpy as np
    import trimesh

    from himemvln.envs.house.generate import generate_house
    from himemvln.envs.house.mesh import export_glb

    spec = generate_house(seed, num_rooms=9, footprint=(20.0, 20.0))
    src = export_glb(spec, out_dir / f"{spec.house_id}.glb")
    scene = trimesh.load(src, force="scene", process=False)
    assert isinstance(scene, trimesh.Scene)  # force="scene"
    out = trimesh.Scene()
    total = sum(len(g.faces) for g in scene.geometry.values())
    # each round of subdivision quadruples the triangles: take the count nearest the target
    rounds = min(range(8), key=lambda r: abs(total * 4**r - faces))
    for name, geom in scene.geometry.items():
        v, f = np.asarray(geom.vertices), np.asarray(geom.faces)
        colour = (
            np.asarray(geom.visual.vertex_colors)[0]
            if geom.visual.kind == "vertex"
            else np.array([180, 180, 180, 255], np.uint8)
        )
        for _ in range(rounds):
            v, f = trimesh.remesh.subdivide(v, f)
        part = trimesh.Trimesh(v, f, vertex_colors=np.tile(colour, (len(v), 1)), process=False)
        part.metadata.update(geom.metadata)
        out.add_geometry(part, geom_name=name, node_name=name)
    out.metadata.update(scene.metadata)
    path = out_dir / f"{spec.house_id}_x{4**rounds}.glb"
    path.write_bytes(out.export(file_type="glb"))
    return path


def _median_ms(fn: Any, repeats: int, warmup: int = 2) -> dict[str, float]:
    """Median and p90 wall milliseconds, and median CPU milliseconds (all threads)."""
    for _ in range(warmup):
        fn()
    wall, cpu = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        wall.append((time.perf_counter() - t0) * 1000.0)
        cpu.append((time.process_time() - c0) * 1000.0)
    wall.sort()
    return {
        "median_ms": statistics.median(wall),
        "p90_ms": wall[int(0.9 * (len(wall) - 1))],
        "cpu_ms": statistics.median(cpu),
    }


def _timed(fn: Any) -> tuple[Any, float]:
    t0 = time.perf_counter()
    out = fn()
    return out, (time.perf_counter() - t0) * 1000.0


def measure(
    scene: Path | None = None,
    *,
    faces: int = 1_300_000,
    repeats: int = 10,
    threads: int = 0,
    up_axis: AxisRequest = "auto",
    lighting: SceneLighting = "auto",
    seed: int = 7,
) -> dict[str, Any]:
    """The figures as a dict (see the module doc)."""
    from himemvln.envs.mesh.axis import choose_up_axis
    from himemvln.envs.mesh.env import scene_renderer
    from himemvln.envs.mesh.floors import FloorSettings, floor_layers, level_grid
    from himemvln.envs.mesh.loader import load_surface_mesh, turn_z_up
    from himemvln.envs.raycast import CameraConfig, RayCaster

    with tempfile.TemporaryDirectory() as tmp:
        made = scene is None
        path = synthetic_scene(Path(tmp), faces, seed) if scene is None else Path(scene)
        mesh, load_ms = _timed(lambda: load_surface_mesh(path, up_axis="y"))
    axis = choose_up_axis(mesh, up_axis, where=path.name)
    if axis.axis == "z":
        mesh = turn_z_up(mesh)
    caster, embree_ms = _timed(lambda: RayCaster(mesh.vertices, mesh.faces))
    settings = FloorSettings()
    layers, floors_ms = _timed(lambda: floor_layers(mesh, settings, caster=caster))
    if not len(layers.cells):
        from himemvln.errors import EnvError

        raise EnvError(f"{path}: no walkable floor found (is the up axis right? --up-axis z)")
    # the level of the largest component
    comp = int(max(set(layers.component.tolist()), key=layers.component.tolist().count))
    node = int((layers.component == comp).nonzero()[0][0])
    f = layers.frame
    row, col = divmod(int(layers.cells[node]), f.shape[1])
    x, z = f.to_world(row, col)
    start = (x, float(layers.heights[node]), z)
    grid, level_ms = _timed(lambda: level_grid(layers, start))
    rng = random.Random(seed)
    points = [grid.sample_point(rng) for _ in range(repeats + 2)]
    points = [p for p in points if p is not None] or [(x, z)]
    lo, hi = mesh.bounds()
    out: dict[str, Any] = {
        "scene": {
            "file": "synthetic" if made else str(path),
            "faces": mesh.num_faces,
            "textures": len(mesh.textures),
            "labels": len(mesh.labels),
            "size_m": [round(float(hi[0] - lo[0]), 2), round(float(hi[2] - lo[2]), 2)],
            "grid_cells": list(f.shape),
            "floor_nodes": int(len(layers.cells)),
            "navigable_m2": round(grid.navigable_area(), 2),
        },
        "up_axis": axis.to_json(),
        "cpu_count": os.cpu_count(),
        "load_average": [round(v, 2) for v in os.getloadavg()],
        "once_ms": {
            "load": round(load_ms, 1),
            "embree_scene": round(embree_ms, 1),
            "floors": round(floors_ms, 1),
            "level": round(level_ms, 1),
        },
    }
    results: list[dict[str, Any]] = []
    renderer = scene_renderer(
        mesh, CameraConfig(threads=threads), lighting, where=path.name, caster=caster
    )
    with renderer:
        out["render_threads"] = renderer.threads
        out["lighting"] = renderer.lighting
        k = iter(range(10**9))

        def pano() -> None:
            i = next(k)
            p = points[i % len(points)]
            renderer.render((p[0], grid.floor_height(p), p[1]), 0.7 * i)

        results.append({"figure": "panorama", **_median_ms(pano, repeats)})
    goals = iter(points * 3)

    def field() -> None:
        grid.clear_cache()
        grid.geodesic_field(next(goals))

    results.append({"figure": "geodesic_field", **_median_ms(field, max(3, repeats // 2))})
    for r in results:
        target = TARGETS_MS.get(str(r["figure"]))
        r["target_ms"] = target
        r["meets_target"] = None if target is None else r["median_ms"] <= target
    out["results"] = results
    return out


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from himemvln.bench.output import print_json
    from himemvln.errors import ConfigError

    repeats = args.repeats
    if repeats < 1:
        raise ConfigError("bench render-mesh: --repeats must be >= 1")
    scene = Path(args.scene) if args.scene else None
    if scene is not None and not scene.is_file():
        raise ConfigError(f"{scene}: no such scene mesh file (--scene)")
    with Console(stderr=True).status("timing the mesh scene"):
        data = measure(
            scene,
            faces=args.faces,
            repeats=repeats,
            threads=args.threads,
            up_axis=args.up_axis,
            lighting=args.lighting,
        )
    if getattr(args, "json", False):
        print_json({"bench": "render-mesh", **data})
        return 0
    s = data["scene"]
    once = data["once_ms"]
    load = ", ".join(f"{v:.1f}" for v in data["load_average"])
    title = (
        f"mesh scene: {s['file']}, {s['faces']:,} faces, {s['size_m'][0]} x "
        f"{s['size_m'][1]} m, {data['render_threads']} render threads, {data['lighting']}; "
        f"{data['cpu_count']} CPUs, load average {load}"
    )
    table = Table(title=title)
    for col in ("figure", "median ms", "p90 ms", "cpu ms", "target ms", "ok"):
        table.add_column(col, justify="right")
    for name in ("load", "embree_scene", "floors", "level"):
        table.add_row(f"{name} (once)", f"{once[name]:.0f}", "-", "-", "-", "-")
    for r in data["results"]:
        ok = {None: "-", True: "yes", False: "NO"}[r["meets_target"]]
        target = "-" if r["target_ms"] is None else f"{r['target_ms']:.0f}"
        table.add_row(
            r["figure"],
            f"{r['median_ms']:.1f}",
            f"{r['p90_ms']:.1f}",
            f"{r['cpu_ms']:.0f}",
            target,
            ok,
        )
    Console().print(table)
    axis = data["up_axis"]
    areas = axis["up_area_m2"]
    line = (
        f"up axis {axis['axis']} ({axis['reason']}; up-facing area y {areas['y']} m^2, "
        f"z {areas['z']} m^2); navigable {s['navigable_m2']} m^2"
    )
    if not axis["plausible"]:
        line = f"WARNING: {line}: the floor is probably a wall (try --up-axis)"
    Console(stderr=not axis["plausible"]).print(line)
    return 0
