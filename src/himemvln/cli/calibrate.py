"""``himemvln calibrate-localer``: measure revisit detection on rendered house walks.

For each episode of a house split: the gt path (sampled every ``--gt-spacing`` metres, facing
the way it goes) and a wandering path (a random walk of ``--wander-steps`` moves on the
navigable grid from the start; with probability ``--back-prob`` a move heads back, which is
how agents revisit). Each pose is rendered and its 12 views encoded; a step is a true revisit
when it is within 0.5 m of an earlier step of the same path.

Prints the same-place vs different-place similarity distributions of the location embedding,
the threshold that separates them best for the encoder, and the Localer's revisit precision,
recall and F1 at the configured schedule (and at the best constant threshold). Encoded walks
are cached under ``$HIMEMVLN_CACHE/calibration/`` (keyed by the house spec file's content, the
encoder and the poses; pass ``--no-cache`` after changing the renderer), so retuning weights or
thresholds re-renders nothing.

Episodes are taken round-robin over houses, so ``--limit 20`` (the default) covers the 20
houses of house-val once each, not 4 houses 5 times.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

Pose2 = tuple[float, float, float]  # x, z, heading

WEIGHT_PRESETS: dict[str, tuple[tuple[int, ...], tuple[float, ...]]] = {
    "front": ((0,), (1.0,)),
    "front3": ((0, 1, -1), (1.0, 0.5, 0.5)),
    "forward5": ((0, 1, -1, 2, -2), (1.0, 0.7, 0.7, 0.35, 0.35)),
    "wide": (
        tuple(range(-5, 7)),
        tuple(
            round(0.25 + 0.75 * (1 + math.cos(math.radians(30 * k))) / 2, 3) for k in range(-5, 7)
        ),
    ),
    "uniform": (tuple(range(12)), (1.0,) * 12),
}


def register(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "calibrate-localer",
        help="revisit detection of the Localer on rendered house walks: distributions, "
        "best threshold, precision/recall/F1",
        description=(__doc__ or "").split("\n\n")[0],
    )
    parser.add_argument("--split", default="house-val", help="house split (default house-val)")
    parser.add_argument("--limit", type=int, default=20, help="episodes, round-robin over houses")
    parser.add_argument("--encoder", default=None, help="image encoder (default: the default)")
    parser.add_argument("--checkpoint", default=None,
                        help="openclip: local checkpoint file or directory")  # fmt: skip
    parser.add_argument("--model", default=None, help="openclip: architecture, e.g. ViT-B-16")
    parser.add_argument("--encoder-backend", choices=("torch", "onnxruntime", "openvino"),
                        default=None, help="efficientnet-lite0: where it runs (default: "
                        "onnxruntime)")  # fmt: skip
    parser.add_argument("--wander-steps", type=int, default=30, help="moves of a wandering path")
    parser.add_argument("--gt-spacing", type=float, default=1.0, help="metres between gt poses")
    parser.add_argument("--back-prob", type=float, default=0.3, help="chance a move heads back")
    parser.add_argument("--wander-mode", choices=("agent", "uniform"), default="agent",
                        help="agent: forward moves and backtracking; uniform: any direction")  # fmt: skip
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--weights", choices=sorted(WEIGHT_PRESETS), default=None,
                        help="view-weight preset to score instead of the configured one")  # fmt: skip
    parser.add_argument("--feature-space", metavar="FILE|none", default=None,
                        help="space the views are compared in (default: the one the package "
                             "ships for the encoder; none: raw features)")  # fmt: skip
    parser.add_argument("--save-feature-space", metavar="FILE.npz", default=None,
                        help="fit the space (mean, principal directions) on these walks and "
                             "write it: for a new encoder or domain; use house-train, not the "
                             "split you report on")  # fmt: skip
    parser.add_argument("--basis-dim", type=int, default=256,
                        help="principal directions kept by --save-feature-space (0: none)")
    parser.add_argument("--compare", action="store_true", help="score every weight preset too")
    parser.add_argument("--no-cache", action="store_true", help="render and encode afresh")
    parser.add_argument("--plot", metavar="FILE.png", help="histogram plot (matplotlib)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.set_defaults(func=run)


# -- walks ------------------------------------------------------------------------------------
def gt_poses(locations: Sequence[Sequence[float]], spacing: float) -> list[Pose2]:
    """Poses every ``spacing`` metres of path length, each facing the next one."""
    pts = [(float(p[0]), float(p[2])) for p in locations]
    if not pts:
        return []
    kept = [pts[0]]
    run = 0.0
    for a, b in zip(pts, pts[1:], strict=False):
        run += math.dist(a, b)
        if run >= spacing - 1e-6:
            kept.append(b)
            run = 0.0
    if kept[-1] != pts[-1] and math.dist(kept[-1], pts[-1]) > 0.25:
        kept.append(pts[-1])
    poses: list[Pose2] = []
    heading = 0.0
    for i, (x, z) in enumerate(kept):
        if i + 1 < len(kept):
            nx, nz = kept[i + 1]
            heading = math.atan2(-(nx - x), -(nz - z))  # heading_towards(dx, dz)
        poses.append((x, z, heading))
    return poses


def _moves(
    free: Callable[[tuple[float, float], tuple[float, float]], bool],
    x: float,
    z: float,
    h: float,
    sectors: Sequence[int],
) -> list[tuple[float, float, float]]:
    out = []
    for k in sectors:
        nh = h + k * math.pi / 6
        for d in (1.0, 1.5, 2.0):
            nx, nz = x - d * math.sin(nh), z - d * math.cos(nh)
            if free((x, z), (nx, nz)):
                out.append((nx, nz, nh))
    return out


FORWARD_SECTORS = (0, 1, 2, 3, 9, 10, 11)  # -90..+90 deg: where waypoint candidates mostly are


def wander_poses(
    free: Callable[[tuple[float, float], tuple[float, float]], bool],
    start: Pose2,
    steps: int,
    rng: np.random.Generator,
    back_prob: float,
    mode: str = "agent",
) -> list[Pose2]:
    """A random walk of ``steps`` moves of 1.0 / 1.5 / 2.0 m where ``free`` says a straight
    move is possible.

    ``agent`` (default), shaped like a VLN agent that forgets: with ``back_prob`` it walks back
    to the previous position (and faces the other way: the A-B-A-B oscillation the Localer must
    catch), otherwise a move within +-90 deg of its heading (all around when boxed in).
    ``uniform``: any of the 12 directions, and with ``back_prob`` the one nearest straight back.
    """
    x, z, h = start
    poses = [start]
    prev: tuple[float, float] | None = None
    for _ in range(steps):
        back = rng.random() < back_prob
        if mode == "agent" and back and prev is not None and free((x, z), prev):
            nh = math.atan2(-(prev[0] - x), -(prev[1] - z))
            prev, (x, z, h) = (x, z), (prev[0], prev[1], nh)
        else:
            sectors = FORWARD_SECTORS if mode == "agent" else range(12)
            options = _moves(free, x, z, h, sectors) or _moves(free, x, z, h, range(12))
            if not options:
                h += math.pi  # boxed in: turn around where it stands
            else:
                if mode != "agent" and back:
                    pick = min(
                        options,
                        key=lambda o: (-abs(math.remainder(o[2] - h, 2 * math.pi)), rng.random()),
                    )
                else:
                    pick = options[int(rng.integers(len(options)))]
                prev, (x, z, h) = (x, z), pick
        poses.append((x, z, math.remainder(h, 2 * math.pi)))
    return poses


def round_robin(episodes: Sequence[Any], limit: int) -> list[Any]:
    """Episodes interleaved over scenes (first of each house, then second, ...)."""
    by_scene: dict[str, list[Any]] = {}
    for ep in episodes:
        by_scene.setdefault(ep.scene_id, []).append(ep)
    out: list[Any] = []
    queues = list(by_scene.values())
    while len(out) < limit and any(queues):
        for q in queues:
            if q and len(out) < limit:
                out.append(q.pop(0))
    return out


# -- rendering and encoding, cached -----------------------------------------------------------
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
        raw = json.dumps([house, *encoder, scene_id,
                          [[round(v, 4) for v in p] for p in poses]])  # fmt: skip
        return hashlib.sha1(raw.encode()).hexdigest()[:16]

    def encoder(self) -> Any:
        if self._encoder is None:
            from himemvln.perception.registry import make_encoder

            self._encoder = make_encoder(self.encoder_name, **self.encoder_options)
        return self._encoder

    def encode(
        self, scene_id: str, poses: Sequence[Pose2], advance: Callable[[], None]
    ) -> np.ndarray:
        path = None
        if self.cache_dir is not None:
            path = self.cache_dir / f"{self._key(scene_id, poses)}.npz"
            if path.is_file():
                for _ in poses:
                    advance()
                return np.load(path)["views"].astype(np.float32)
        scene = self.env.scene(scene_id)
        views = []
        for x, z, h in poses:
            pano = scene.renderer.render((x, 0.0, z), h)
            views.append(self.encoder().encode(pano.rgb))
            advance()
        out = np.stack(views).astype(np.float32)
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            # a name of this process's own: two runs filling one cache must not share it
            tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")
            np.savez_compressed(tmp, views=out.astype(np.float16), poses=np.array(poses))
            tmp.replace(path)
        return out


def _backend_option(encoder_name: str, backend: str | None) -> dict[str, str]:
    """The encoder's ``backend`` option; torch's is left out, so that walks cached before
    there were backends (all torch) keep their key and the runtimes' get their own."""
    from himemvln.errors import ConfigError
    from himemvln.perception.encoders.efficientnet import DEFAULT_BACKEND

    if encoder_name != "efficientnet-lite0":
        if backend not in (None, "torch"):
            raise ConfigError(f"--encoder-backend {backend}: {encoder_name} runs on torch only")
        return {}
    backend = backend or DEFAULT_BACKEND
    return {} if backend == "torch" else {"backend": backend}


def _walks(args: argparse.Namespace, encoder_name: str) -> list[Any]:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from himemvln.core.geometry import heading_from_quaternion
    from himemvln.datasets.r2r import load_episodes, load_ground_truth
    from himemvln.datasets.splits import cache_root, resolve_split
    from himemvln.envs.house.env import HouseEnv, house_spec_provider
    from himemvln.errors import DatasetError
    from himemvln.memory.calibration import Walk

    files = resolve_split(args.split)
    episodes = round_robin(load_episodes(files.episodes_path), args.limit)
    gt = load_ground_truth(files.gt_path)
    cache = None if args.no_cache else cache_root() / "calibration" / args.split / encoder_name
    env = HouseEnv(house_spec_provider(files.houses_dir))
    options = {k: v for k, v in (("checkpoint", args.checkpoint), ("model", args.model)) if v}
    options.update(_backend_option(encoder_name, args.encoder_backend))
    enc = WalkEncoder(env, encoder_name, cache, files.houses_dir, options)
    plans: list[tuple[str, str, list[Pose2]]] = []
    for k, ep in enumerate(episodes):
        if ep.episode_id not in gt:
            raise DatasetError(f"{files.gt_path}: no gt path for episode {ep.episode_id}")
        grid = env.scene(ep.scene_id).grid

        def free(a: tuple[float, float], b: tuple[float, float], grid: Any = grid) -> bool:
            return bool(grid.segment_free(a, b) and grid.component_of(b) == grid.component_of(a))

        x, _, z = ep.start_position
        start = (float(x), float(z), heading_from_quaternion(ep.start_rotation))
        rng = np.random.default_rng([args.seed, k])
        route = gt_poses(gt[ep.episode_id].locations, args.gt_spacing)
        wander = wander_poses(free, start, args.wander_steps, rng, args.back_prob, args.wander_mode)
        plans += [(f"{ep.episode_id}/gt", ep.scene_id, route),
                  (f"{ep.episode_id}/wander", ep.scene_id, wander)]  # fmt: skip
    walks = []
    columns = ("[progress.description]{task.description}", BarColumn(), MofNCompleteColumn(),
               TimeElapsedColumn())  # fmt: skip
    with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task("render + encode", total=sum(len(p) for _, _, p in plans))
        for name, scene_id, poses in plans:
            views = enc.encode(scene_id, poses, lambda: bar.advance(task))
            positions = np.array([[p[0], p[1]] for p in poses], dtype=np.float64)
            walks.append(Walk(name, views, positions))
    env.close()
    return walks


# -- figures ----------------------------------------------------------------------------------
def hist_edges(same: np.ndarray, different: np.ndarray, bins: int = 20) -> np.ndarray:
    """Bins from just below the 2nd percentile of all pairs up to 1: raw pooled features live
    in 0.7-1, centred ones spread down to ~0."""
    both = np.concatenate([same, different, [1.0]])
    lo = math.floor(float(np.percentile(both, 2)) * 20) / 20
    return np.round(np.linspace(lo, 1.0, bins + 1), 3)


def _histogram(values: np.ndarray, edges: np.ndarray) -> list[int]:
    return np.histogram(values, bins=edges)[0].astype(int).tolist()


def measure(walks: Sequence[Any], weights: Any, config: Any) -> dict[str, Any]:
    """Every figure for one set of view weights: distributions, thresholds, scores."""
    from himemvln.memory.calibration import (
        best_pair_threshold,
        pair_similarities,
        score_walks,
        sweep_constant_threshold,
    )

    cfg = replace(config, view_weights=weights)
    same, near, diff = pair_similarities(walks, weights)
    theta_pairs, f1_pairs = best_pair_threshold(same, np.concatenate([near, diff]))
    sweep = sweep_constant_threshold(walks, cfg, np.round(np.arange(0.30, 0.995, 0.01), 3))
    best_t, best_s = max(sweep, key=lambda ts: (ts[1].f1, -abs(ts[0] - 0.85)))
    scores = score_walks(walks, cfg)

    def stats(v: np.ndarray) -> dict[str, float]:
        if v.size == 0:
            return {"n": 0}
        return {"n": int(v.size), "mean": round(float(v.mean()), 4),
                "p05": round(float(np.percentile(v, 5)), 4),
                "p50": round(float(np.median(v)), 4),
                "p95": round(float(np.percentile(v, 95)), 4)}  # fmt: skip

    return {
        "weights": weights.describe(),
        "pairs": {"same": stats(same), "near": stats(near), "different": stats(diff)},
        "best_pair_threshold": round(theta_pairs, 4),
        "best_pair_f1": round(f1_pairs, 4),
        "best_constant_threshold": best_t,
        "best_constant": best_s.to_json(),
        "schedule": {
            "thresholds": list(cfg.schedule.thresholds),
            "sizes": list(cfg.schedule.sizes),
        },
        "localer": scores.to_json(),
        "_arrays": (same, near, diff),
    }


def _print_report(
    result: dict[str, Any], compare: list[dict[str, Any]], meta: dict[str, Any]
) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    same, near, diff = result["_arrays"]
    edges = hist_edges(same, diff)
    hs, hn, hd = (_histogram(v, edges) for v in (same, near, diff))
    width = 18
    table = Table(title=f"cos(e_i, e_j) pairs: same place (<= 0.5 m) vs different (> 2 m); "
                  f"{meta['encoder']}, {result['weights']}, feature space "
                  f"{meta['feature_space']}")  # fmt: skip
    for col in ("bin", "same", "", "different", ""):
        table.add_column(col)
    top_s, top_d = max(hs) or 1, max(hd) or 1
    for i in range(len(edges) - 1):
        table.add_row(f"{edges[i]:.3f}", str(hs[i]), "[green]" + "#" * round(width * hs[i] / top_s),
                      str(hd[i]), "[red]" + "#" * round(width * hd[i] / top_d))  # fmt: skip
    console.print(table)
    lo = edges[0]
    console.print(f"pairs below {lo}: same {int((same < lo).sum())}, different "
                  f"{int((diff < lo).sum())}; near band (0.5-2 m): {near.size} pairs, median "
                  f"{result['pairs']['near'].get('p50', float('nan'))}")  # fmt: skip
    loc, best = result["localer"], result["best_constant"]
    console.print(
        f"walks {meta['walks']} ({meta['steps']} steps, {loc['true_revisits']} true revisits)\n"
        f"best pair threshold {result['best_pair_threshold']:.3f} (pair F1 {result['best_pair_f1']:.3f})\n"
        f"best constant Localer threshold {result['best_constant_threshold']:.2f}: "
        f"P {best['precision']:.3f} R {best['recall']:.3f} F1 {best['f1']:.3f}\n"
        f"configured schedule {result['schedule']['thresholds']} at sizes "
        f"{result['schedule']['sizes']}: P {loc['precision']:.3f} R {loc['recall']:.3f} "
        f"F1 {loc['f1']:.3f} (tp {loc['tp']}, fp {loc['fp']}, fn {loc['fn']}, wrong node "
        f"{loc['wrong_node']})"
    )
    if meta.get("saved_feature_space"):
        console.print(f"feature space of these walks written to {meta['saved_feature_space']}")
    if compare:
        t = Table(title="view-weight presets")
        for col in ("preset", "pair thr", "pair F1", "best thr", "F1 at best", "F1 schedule"):
            t.add_column(col, justify="right")
        for r in compare:
            t.add_row(r["preset"], f"{r['best_pair_threshold']:.3f}", f"{r['best_pair_f1']:.3f}",
                      f"{r['best_constant_threshold']:.2f}", f"{r['best_constant']['f1']:.3f}",
                      f"{r['localer']['f1']:.3f}")  # fmt: skip
        console.print(t)


def _plot(path: str, result: dict[str, Any], meta: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    same, near, diff = result["_arrays"]
    fig, ax = plt.subplots(figsize=(7, 4))
    bins = np.linspace(min(0.4, float(np.min(np.concatenate([same, diff, [1.0]])))), 1.0, 61)
    ax.hist(diff, bins=bins, alpha=0.6, density=True, label=f"different place > 2 m ({diff.size})")
    ax.hist(near, bins=bins, alpha=0.4, density=True, label=f"0.5-2 m ({near.size})")
    ax.hist(same, bins=bins, alpha=0.6, density=True, label=f"same place <= 0.5 m ({same.size})")
    ax.axvline(result["best_pair_threshold"], color="k", ls="--", label="best pair threshold")
    ax.set_xlabel("cosine similarity of location embeddings")
    ax.set_ylabel("density")
    ax.set_title(f"{meta['split']}, {meta['encoder']}, {result['weights']}", fontsize=8)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _feature_space(option: str | None, encoder: str) -> tuple[Any, str]:
    """The space to score in, and how the report names it."""
    from himemvln.memory.feature_space import resolve_feature_space

    space = resolve_feature_space(option, encoder)
    if option is not None:
        return space, option
    if space is None:
        return None, "none (none shipped for this encoder)"
    return space, f"shipped: {space.describe()}"


def _in_space(walk: Any, space: Any) -> Any:
    from himemvln.memory.calibration import Walk

    return Walk(walk.name, space.apply(walk.views), walk.positions)


def run(args: argparse.Namespace) -> int:
    from himemvln.cli.common import print_json
    from himemvln.errors import ConfigError
    from himemvln.memory import LocalerConfig, ViewWeights

    if args.basis_dim < 0:
        raise ConfigError("calibrate-localer: --basis-dim must be >= 0")
    if args.limit < 1 or args.wander_steps < 0 or args.gt_spacing <= 0:
        raise ConfigError("calibrate-localer: --limit >= 1, --wander-steps >= 0, --gt-spacing > 0")
    if not 0.0 <= args.back_prob <= 1.0:
        raise ConfigError(f"calibrate-localer: --back-prob {args.back_prob} must be in [0, 1]")
    if args.encoder is None:
        from himemvln.perception.registry import DEFAULT_ENCODER

        args.encoder = DEFAULT_ENCODER
    walks = _walks(args, args.encoder)
    saved = None
    if args.save_feature_space:
        from himemvln.memory.feature_space import FeatureSpace

        fitted = FeatureSpace.fit(np.concatenate([w.views for w in walks]), args.basis_dim or None)
        saved = str(fitted.save(args.save_feature_space))
    space, space_source = _feature_space(args.feature_space, args.encoder)
    if space is not None:
        walks = [_in_space(w, space) for w in walks]
    config = LocalerConfig()  # the walks are in the feature space already: compare as given
    weights = config.view_weights
    if args.weights:
        weights = ViewWeights(*WEIGHT_PRESETS[args.weights])
    result = measure(walks, weights, config)
    compare = []
    if args.compare:
        for name, (offsets, w) in WEIGHT_PRESETS.items():
            compare.append({"preset": name, **measure(walks, ViewWeights(offsets, w), config)})
    meta = {"split": args.split, "encoder": args.encoder, "episodes": len(walks) // 2,
            "walks": len(walks), "steps": sum(len(w) for w in walks),
            "feature_space": space_source, "saved_feature_space": saved}  # fmt: skip
    if args.plot:
        _plot(args.plot, result, meta)
    if args.json:
        same, near, diff = result.pop("_arrays")
        edges = hist_edges(same, diff)
        result["histogram"] = {"edges": edges.tolist(), "same": _histogram(same, edges),
                               "near": _histogram(near, edges),
                               "different": _histogram(diff, edges)}  # fmt: skip
        for r in compare:
            r.pop("_arrays")
        print_json({**meta, **result, "compare": compare})
        return 0
    _print_report(result, compare, meta)
    return 0
