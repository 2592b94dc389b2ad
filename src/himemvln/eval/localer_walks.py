"""The Localer's calibration walks rendered in the house world and encoded, cached as .npz.

The poses come from :mod:`himemvln.memory.calibration_walks`; the scoring is
:mod:`himemvln.memory.calibration`. ``himemvln calibrate-localer`` prints the figures.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from himemvln.errors import ConfigError, DatasetError
from himemvln.memory.calibration import Walk
from himemvln.memory.calibration_walks import Pose2, gt_poses, round_robin, wander_poses
from himemvln.memory.depth_signature import depth_thumbnail


class WalkEncoder:
    """Renders poses in a house and encodes the 12 views; caches whole walks as .npz."""

    def __init__(
        self,
        env: Any,
        encoder_name: str,
        cache_dir: Path | None,
        houses_dir: Path,
        encoder_options: dict[str, Any] | None = None,
    ) -> None:
        self.env = env
        self.encoder_name = encoder_name
        self.encoder_options = encoder_options or {}
        self.cache_dir = cache_dir
        self.houses_dir = houses_dir
        self._encoder: Any = None

    def _key(self, scene_id: str, poses: Sequence[Pose2]) -> str:
        spec = self.houses_dir / f"{scene_id.rsplit('/', 1)[-1]}.json"
        house = hashlib.sha1(spec.read_bytes()).hexdigest() if spec.is_file() else scene_id
        # options (an open_clip checkpoint, a compiled backend) join the key only when given,
        # so walks cached before an option existed stay valid
        encoder = [self.encoder_name, *sorted(map(str, self.encoder_options.items()))]
        raw = json.dumps([house, *encoder, scene_id, [[round(v, 4) for v in p] for p in poses]])
        return hashlib.sha1(raw.encode()).hexdigest()[:16]

    def encoder(self) -> Any:
        if self._encoder is None:
            from himemvln.perception.registry import make_encoder

            self._encoder = make_encoder(self.encoder_name, **self.encoder_options)
        return self._encoder

    def encode(
        self, scene_id: str, poses: Sequence[Pose2], advance: Callable[[], None]
    ) -> tuple[np.ndarray, np.ndarray]:
        """``[T, 12, D]`` view embeddings and ``[T, 12, rows, cols]`` depth thumbnails.

        Both are cached under one key; a walk cached before the depth thumbnails is rendered
        again for its depth only (its embeddings are kept, nothing is encoded twice).
        """
        views_path = depth_path = None
        views: np.ndarray | None = None
        if self.cache_dir is not None:
            key = self._key(scene_id, poses)
            views_path = self.cache_dir / f"{key}.npz"
            depth_path = self.cache_dir / f"{key}.depth.npz"
            if views_path.is_file():
                views = np.load(views_path)["views"].astype(np.float32)
            if views is not None and depth_path.is_file():
                for _ in poses:
                    advance()
                return views, np.load(depth_path)["depth"].astype(np.float32)
        scene = self.env.scene(scene_id)
        encoded, thumbs = [], []
        for x, z, h in poses:
            pano = scene.renderer.render((x, 0.0, z), h)
            thumbs.append(depth_thumbnail(pano.depth, pano.max_depth))
            if views is None:
                encoded.append(self.encoder().encode(pano.rgb))
            advance()
        depth = np.stack(thumbs).astype(np.float32)
        if views is None:
            views = np.stack(encoded).astype(np.float32)
            if views_path is not None:
                _save(views_path, views=views.astype(np.float16), poses=np.array(poses))
        if depth_path is not None:
            _save(depth_path, depth=depth.astype(np.float16))
        return views, depth


def _save(path: Path, **arrays: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    # a name of this process's own: two runs filling one cache must not share it
    tmp = path.with_name(f"{path.name.removesuffix('.npz')}.{os.getpid()}.tmp.npz")
    np.savez_compressed(tmp, **arrays)  # type: ignore[arg-type]
    tmp.replace(path)


def backend_option(encoder_name: str, backend: str | None) -> dict[str, str]:
    """The encoder's ``backend`` option (``--encoder-backend``); torch's is left out, so that
    walks cached before there were backends (all torch) keep their key and the runtimes' get
    their own."""
    from himemvln.perception.encoders.efficientnet import DEFAULT_BACKEND

    if encoder_name != "efficientnet-lite0":
        if backend not in (None, "torch"):
            raise ConfigError(f"--encoder-backend {backend}: {encoder_name} runs on torch only")
        return {}
    backend = backend or DEFAULT_BACKEND
    return {} if backend == "torch" else {"backend": backend}


def render_walks(
    split: str,
    encoder_name: str,
    *,
    limit: int = 20,
    encoder_options: dict[str, Any] | None = None,
    gt_spacing: float = 1.0,
    wander_steps: int = 30,
    back_prob: float = 0.3,
    wander_mode: str = "agent",
    seed: int = 0,
    cache: bool = True,
) -> list[Walk]:
    """The gt and wandering walk of each of ``limit`` episodes of a house split (round-robin
    over houses), rendered and encoded; walks are cached under
    ``$HIMEMVLN_CACHE/calibration/<split>/<encoder>/``."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from himemvln.core.geometry import heading_from_quaternion
    from himemvln.datasets.r2r import load_episodes, load_ground_truth
    from himemvln.datasets.splits import cache_root, resolve_split
    from himemvln.envs.house.env import HouseEnv, house_spec_provider

    files = resolve_split(split)
    episodes = round_robin(load_episodes(files.episodes_path), limit)
    gt = load_ground_truth(files.gt_path)
    cache_dir = cache_root() / "calibration" / split / encoder_name if cache else None
    env = HouseEnv(house_spec_provider(files.houses_dir))
    enc = WalkEncoder(env, encoder_name, cache_dir, files.houses_dir, encoder_options)
    plans: list[tuple[str, str, list[Pose2]]] = []
    for k, ep in enumerate(episodes):
        if ep.episode_id not in gt:
            raise DatasetError(f"{files.gt_path}: no gt path for episode {ep.episode_id}")
        grid = env.scene(ep.scene_id).grid

        def free(a: tuple[float, float], b: tuple[float, float], grid: Any = grid) -> bool:
            return bool(grid.segment_free(a, b) and grid.component_of(b) == grid.component_of(a))

        x, _, z = ep.start_position
        start = (float(x), float(z), heading_from_quaternion(ep.start_rotation))
        rng = np.random.default_rng([seed, k])
        route = gt_poses(gt[ep.episode_id].locations, gt_spacing)
        wander = wander_poses(free, start, wander_steps, rng, back_prob, wander_mode)
        plans += [
            (f"{ep.episode_id}/gt", ep.scene_id, route),
            (f"{ep.episode_id}/wander", ep.scene_id, wander),
        ]
    walks = []
    columns = (
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
    )
    with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task("render + encode", total=sum(len(p) for _, _, p in plans))
        for name, scene_id, poses in plans:
            views, depth = enc.encode(scene_id, poses, lambda: bar.advance(task))
            positions = np.array([[p[0], p[1]] for p in poses], dtype=np.float64)
            walks.append(Walk(name, views, positions, depth))
    env.close()
    return walks
