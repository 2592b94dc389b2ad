"""``himemvln render``: look at a scene — one panorama tiled into a PNG, or a mesh scene's
navigable floor from above.

``--house``/``--split``: the house world. ``--scene FILE``: any scene mesh (.glb, .ply, .obj)
through the mesh env (its up-axis detection, ``--up-axis`` to force it; ``--lighting`` is
``env.lighting``); ``--topdown MAP.png`` writes the level under the position from above
(:func:`himemvln.envs.mesh.topdown.floor_map`, ``--cell-px`` pixels per 5 cm grid cell).

A panorama PNG is ``12 * size`` pixels wide and ``3 * size`` high (2 rows without semantics).

Rows: the 12 RGB views, depth colour-mapped (turbo: near red, far blue, no reading black),
semantics colour-coded by instance id. Columns: view 0 (straight ahead) to view 11; view k looks
k * 30 degrees to the LEFT of the heading, so the strip reads like turning left on the spot.
"""

from __future__ import annotations

import argparse
import logging
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from himemvln.envs.mesh.loader import UpAxis

log = logging.getLogger(__name__)


def register(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "render",
        help="render a panorama of a house into a PNG (RGB, depth, semantics)",
        description="Render the 12-view panorama at an episode's start (--split/--episodes "
        "with --episode) or at any pose in a house spec (--house with --position/--heading), "
        "and write the views tiled: RGB, depth and semantics rows.",
    )
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--house", metavar="SPEC.json", help="a house spec file")
    src.add_argument("--scene", metavar="FILE", help="a scene mesh (.glb, .gltf, .ply, .obj)")
    src.add_argument(
        "--split",
        metavar="NAME|FILE",
        help="a built-in split (house-train, house-val, house-test) or an "
        "episodes .json.gz whose house specs are in houses/ beside it",
    )
    parser.add_argument(
        "--episode", metavar="ID", help="episode id (with --split): render at its start pose"
    )
    parser.add_argument(
        "--position",
        metavar="X,Y,Z",
        help="agent floor position (default: the episode start, or the centre of the largest room)",
    )
    parser.add_argument(
        "--heading",
        type=float,
        metavar="DEG",
        help="heading in degrees, counter-clockwise, 0 = looking along -z",
    )
    parser.add_argument(
        "--size",
        type=int,
        default=224,
        metavar="N",
        help="view size in pixels for all three rows (default 224)",
    )
    parser.add_argument("--out", metavar="PANO.png", help="output PNG of the panorama")
    parser.add_argument(
        "--topdown",
        metavar="MAP.png",
        help="with --scene: the navigable floor of the level from above",
    )
    parser.add_argument(
        "--cell-px",
        type=int,
        default=2,
        metavar="N",
        help="--topdown: pixels per 5 cm grid cell (default 2)",
    )
    parser.add_argument(
        "--up-axis",
        choices=("auto", "y", "z"),
        default="auto",
        help="with --scene: the mesh's up axis (default auto: detected)",
    )
    parser.add_argument(
        "--lighting",
        choices=("auto", "lambert", "textured", "flat"),
        default="auto",
        help="with --scene: env.lighting (docs/mesh.md)",
    )
    parser.set_defaults(func=run)


def _parse_position(text: str) -> tuple[float, float, float]:
    from himemvln.errors import ConfigError

    try:
        parts = [float(v) for v in text.split(",")]
    except ValueError:
        parts = []
    if len(parts) == 2:
        return (parts[0], 0.0, parts[1])
    if len(parts) != 3:
        raise ConfigError(f"--position must be X,Y,Z (or X,Z) in metres, got {text!r}")
    return (parts[0], parts[1], parts[2])


def _episode_source(split: str) -> tuple[Path, Path]:
    """(episodes file, houses folder) of a split name or an episodes file path."""
    path = Path(split)
    if path.suffix in (".gz", ".json") or path.is_file():
        if not path.is_file():
            from himemvln.errors import DatasetError

            raise DatasetError(f"{path}: episodes file not found")
        return path, path.parent / "houses"
    from himemvln.datasets.splits import resolve_split

    files = resolve_split(split)
    return files.episodes_path, files.houses_dir


def _depth_colours(depth: Any, max_depth: float) -> Any:
    import matplotlib
    import numpy as np

    cmap = matplotlib.colormaps["turbo"]
    x = np.clip(depth / max_depth, 0.0, 1.0)
    rgb = (cmap(1.0 - x)[..., :3] * 255).astype(np.uint8)
    rgb[depth <= 0] = 0
    return rgb


def _semantic_colours(ids: Any) -> Any:
    import numpy as np

    h = (ids.astype(np.int64) * 2654435761) & 0xFFFFFF
    rgb = np.stack([(h >> 16) & 255, (h >> 8) & 255, h & 255], axis=-1).astype(np.uint8)
    rgb = (rgb // 2 + 96).astype(np.uint8)  # keep colours away from black
    rgb[ids == 0] = 0
    return rgb


def tile_panorama(pano: Any, size: int) -> Any:
    """A PIL image: 3 rows (RGB, depth, semantics) x 12 views, each ``size`` pixels."""
    from PIL import Image, ImageDraw

    def tile(views: Any, resample: int) -> Any:
        row = [Image.fromarray(v).resize((size, size), resample) for v in views]
        strip = Image.new("RGB", (size * len(row), size))
        for k, im in enumerate(row):
            strip.paste(im, (k * size, 0))
        return strip

    rows = [
        tile(pano.rgb, Image.Resampling.BILINEAR),
        tile(_depth_colours(pano.depth, pano.max_depth), Image.Resampling.NEAREST),
    ]
    if pano.semantic is not None:
        rows.append(tile(_semantic_colours(pano.semantic), Image.Resampling.NEAREST))
    out = Image.new("RGB", (rows[0].width, size * len(rows)))
    for r, strip in enumerate(rows):
        out.paste(strip, (0, r * size))
    draw = ImageDraw.Draw(out)
    for k in range(pano.rgb.shape[0]):
        draw.text((k * size + 4, 3), f"view {k}: +{30 * k} deg", fill=(255, 255, 0))
    return out


def render_scene(args: argparse.Namespace) -> int:
    """``--scene FILE``: a panorama and/or the top-down floor map of a mesh scene."""
    from PIL import Image

    from himemvln.envs.mesh.axis import choose_up_axis
    from himemvln.envs.mesh.env import MeshEnvConfig, MeshScene
    from himemvln.envs.mesh.loader import load_surface_mesh
    from himemvln.envs.mesh.topdown import floor_map
    from himemvln.errors import ConfigError

    if args.cell_px < 1:
        raise ConfigError(f"--cell-px must be at least 1, got {args.cell_px}")
    path = Path(args.scene)
    position = _parse_position(args.position) if args.position else None
    heading = math.radians(args.heading) if args.heading is not None else 0.0
    config = MeshEnvConfig(rgb_size=args.size, depth_size=args.size, lighting=args.lighting)
    raw = load_surface_mesh(path, up_axis="y")
    scenes: dict[UpAxis, MeshScene] = {}

    def read(axis: UpAxis) -> MeshScene:
        if axis not in scenes:
            scenes[axis] = MeshScene(path, config, axis, mesh=raw)
        return scenes[axis]

    start = position  # never reassigned, so the lambda sees it narrowed
    fits = None if start is None else (lambda axis: read(axis).has_floor(start))
    choice = choose_up_axis(raw, args.up_axis, floor_under_start=fits, where=path.name)
    scene = read(choice.axis)
    if position is None:
        position = scene.largest_level_point()
    grid = scene.level(position)
    x, _, z = position
    y = grid.floor_height((x, z))
    print(
        f"{path.name}: {choice.axis}-up ({choice.reason}; up-facing area y "
        f"{choice.up_area_m2['y']:.1f}, z {choice.up_area_m2['z']:.1f} m^2), lighting "
        f"{scene.renderer.lighting}, level navigable {grid.navigable_area():.2f} m^2"
    )
    if not choice.plausible:
        print(
            f"WARNING: {path.name} read {choice.axis}-up puts the agent on a wall? pass --up-axis"
        )
    if args.out:
        pano = scene.renderer.render((x, y, z), heading)
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        tile_panorama(pano, args.size).save(out)
        print(
            f"wrote {out}: ({x:.2f}, {y:.2f}, {z:.2f}), heading {math.degrees(heading):.1f} "
            "deg; rows RGB / depth / semantics, views 0-11 turning left"
        )
    if args.topdown:
        image, _ = floor_map(grid)
        k = args.cell_px
        im = Image.fromarray(image).resize(
            (image.shape[1] * k, image.shape[0] * k), Image.Resampling.NEAREST
        )
        out = Path(args.topdown)
        out.parent.mkdir(parents=True, exist_ok=True)
        im.save(out)
        print(
            f"wrote {out}: {im.width} x {im.height} px, {k} px per {grid.cell:.2f} m cell, "
            "x to the right, z down; green navigable (lighter higher), grey floor too close "
            "to a wall or ledge, dark no floor"
        )
    for s in scenes.values():
        s.close()
    return 0


def run(args: argparse.Namespace) -> int:
    from himemvln.core import NO_LABEL, heading_from_quaternion
    from himemvln.envs.house.env import house_id_of, house_spec_provider
    from himemvln.envs.house.mesh import build_mesh
    from himemvln.envs.house.navgrid import NavGrid
    from himemvln.envs.house.spec import HouseSpec
    from himemvln.envs.house.surfaces import house_renderer
    from himemvln.envs.raycast import CameraConfig
    from himemvln.errors import ConfigError, DatasetError

    if args.size < 8:
        raise ConfigError(f"--size must be at least 8 pixels, got {args.size}")
    if args.topdown and not args.scene:
        raise ConfigError("--topdown needs --scene FILE (a mesh scene); house maps come with eval")
    if not args.out and not args.topdown:
        raise ConfigError("nothing to write: pass --out PANO.png (and/or --topdown MAP.png)")
    if args.scene:
        return render_scene(args)
    position = _parse_position(args.position) if args.position else None
    heading = math.radians(args.heading) if args.heading is not None else None
    if args.house:
        spec = HouseSpec.load(args.house)
        where = f"{args.house}"
    else:
        if not args.episode:
            raise ConfigError("--split needs --episode ID (the episode to render)")
        from himemvln.datasets.r2r import load_episodes

        episodes_path, houses = _episode_source(args.split)
        episodes = {e.episode_id: e for e in load_episodes(episodes_path)}
        ep = episodes.get(str(args.episode))
        if ep is None:
            some = ", ".join(sorted(episodes, key=lambda s: (len(s), s))[:8])
            raise DatasetError(f"{episodes_path}: no episode {args.episode!r}; ids include {some}")
        spec = house_spec_provider(houses)(house_id_of(ep.scene_id, episode=ep.episode_id))
        if position is None:
            x, y, z = (float(v) for v in ep.start_position)
            position = (x, y, z)
        heading = heading if heading is not None else heading_from_quaternion(ep.start_rotation)
        where = f"{episodes_path} episode {ep.episode_id}"
    if position is None:
        grid = NavGrid(spec)
        biggest = max(spec.rooms, key=lambda r: r.area)
        cx, cz = grid.nearest_navigable(biggest.center, main_only=True) or biggest.center
        position = (cx, 0.0, cz)
    heading = heading if heading is not None else 0.0
    cam = CameraConfig(rgb_size=args.size, depth_size=args.size)
    with house_renderer(build_mesh(spec), cam) as renderer:
        pano = renderer.render(position, heading)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tile_panorama(pano, args.size).save(out)
    seen = (
        sorted(
            {pano.labels[int(i)].category for i in set(pano.semantic.ravel().tolist())} - {NO_LABEL}
        )
        if pano.semantic is not None
        else []
    )
    x, y, z = position
    print(
        f"wrote {out}: house {spec.house_id} ({where}) at ({x:.2f}, {y:.2f}, {z:.2f}), "
        f"heading {math.degrees(heading):.1f} deg; rows RGB / depth / semantics, "
        f"views 0-11 turning left"
    )
    print("visible: " + ", ".join(seen))
    return 0
