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
from typing import Any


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
    parser.add_argument(
        "--checkpoint", default=None, help="openclip: local checkpoint file or directory"
    )
    parser.add_argument("--model", default=None, help="openclip: architecture, e.g. ViT-B-16")
    parser.add_argument(
        "--encoder-backend",
        choices=("torch", "onnxruntime", "openvino"),
        default=None,
        help="efficientnet-lite0: where it runs (default: onnxruntime)",
    )
    parser.add_argument("--wander-steps", type=int, default=30, help="moves of a wandering path")
    parser.add_argument("--gt-spacing", type=float, default=1.0, help="metres between gt poses")
    parser.add_argument("--back-prob", type=float, default=0.3, help="chance a move heads back")
    parser.add_argument(
        "--wander-mode",
        choices=("agent", "uniform"),
        default="agent",
        help="agent: forward moves and backtracking; uniform: any direction",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--weights",
        metavar="PRESET",
        default=None,
        help="view-weight preset to score instead of the configured one (an "
        "unknown name lists them)",
    )
    parser.add_argument(
        "--feature-space",
        metavar="FILE|none",
        default=None,
        help="space the views are compared in (default: the one the package "
        "ships for the encoder; none: raw features)",
    )
    parser.add_argument(
        "--save-feature-space",
        metavar="FILE.npz",
        default=None,
        help="fit the space (mean, principal directions) on these walks and "
        "write it: for a new encoder or domain; use house-train, not the "
        "split you report on",
    )
    parser.add_argument(
        "--basis-dim",
        type=int,
        default=256,
        help="principal directions kept by --save-feature-space (0: none)",
    )
    parser.add_argument(
        "--paper",
        action="store_true",
        help="score the paper's Localer (one location embedding, the 0.85 "
        "schedule) instead of the ring",
    )
    parser.add_argument(
        "--no-shifts",
        action="store_true",
        help="ring: compare view k with view k only (the ablation)",
    )
    parser.add_argument(
        "--depth-weight",
        type=float,
        default=None,
        metavar="W",
        help="ring: share of the depth signature (default: the Localer's)",
    )
    parser.add_argument(
        "--house-centring",
        type=float,
        default=None,
        metavar="G",
        help="ring: share of the episode's mean view removed (default: the Localer's)",
    )
    parser.add_argument(
        "--compare",
        action="store_true",
        help="score every weight preset of the paper's Localer too",
    )
    parser.add_argument("--no-cache", action="store_true", help="render and encode afresh")
    parser.add_argument("--plot", metavar="FILE.png", help="histogram plot (matplotlib)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.set_defaults(func=run)


# -- figures ----------------------------------------------------------------------------------
def _print_report(
    result: dict[str, Any], compare: list[dict[str, Any]], meta: dict[str, Any]
) -> None:
    from rich.console import Console
    from rich.table import Table

    from himemvln.memory.calibration import hist_edges, histogram

    console = Console()
    same, near, diff = result["_arrays"]
    edges = hist_edges(same, diff)
    hs, hn, hd = (histogram(v, edges) for v in (same, near, diff))
    width = 18
    table = Table(
        title=f"similarity of pairs: same place (<= 0.5 m) vs different (> 2 m); "
        f"{meta['encoder']}, {result['match']}, feature space "
        f"{meta['feature_space']}"
    )
    for col in ("bin", "same", "", "different", ""):
        table.add_column(col)
    top_s, top_d = max(hs) or 1, max(hd) or 1
    for i in range(len(edges) - 1):
        table.add_row(
            f"{edges[i]:.3f}",
            str(hs[i]),
            "[green]" + "#" * round(width * hs[i] / top_s),
            str(hd[i]),
            "[red]" + "#" * round(width * hd[i] / top_d),
        )
    console.print(table)
    lo = edges[0]
    console.print(
        f"pairs below {lo}: same {int((same < lo).sum())}, different "
        f"{int((diff < lo).sum())}; near band (0.5-2 m): {near.size} pairs, median "
        f"{result['pairs']['near'].get('p50', float('nan'))}"
    )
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
            t.add_row(
                r["preset"],
                f"{r['best_pair_threshold']:.3f}",
                f"{r['best_pair_f1']:.3f}",
                f"{r['best_constant_threshold']:.2f}",
                f"{r['best_constant']['f1']:.3f}",
                f"{r['localer']['f1']:.3f}",
            )
        console.print(t)


def _plot(path: str, result: dict[str, Any], meta: dict[str, Any]) -> None:
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    same, near, diff = result["_arrays"]
    fig, ax = plt.subplots(figsize=(7, 4))
    low = min(0.4, float(np.min(np.concatenate([same, diff, [1.0]]))))
    bins = np.linspace(low, 1.0, 61).tolist()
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

    return Walk(walk.name, space.apply(walk.views), walk.positions, walk.depth)


def _localer_config(args: argparse.Namespace) -> Any:
    """The Localer scored: the default one with the ring options given, or the paper's."""
    from dataclasses import replace

    from himemvln.errors import ConfigError
    from himemvln.memory import PAPER_SCHEDULE, LocalerConfig

    config = LocalerConfig()  # the walks are in the feature space already: compare as given
    if args.paper or args.weights:  # a preset is a fan of the single location embedding
        return replace(config, ring_matching=False, schedule=PAPER_SCHEDULE)
    ring: dict[str, Any] = {"cyclic_shifts": not args.no_shifts}
    if args.depth_weight is not None:
        ring["depth_weight"] = args.depth_weight
    if args.house_centring is not None:
        ring["house_centring"] = args.house_centring
    try:
        return replace(config, **ring)
    except ValueError as exc:
        raise ConfigError(f"calibrate-localer: {exc}") from exc


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from threadpoolctl import threadpool_limits

    from himemvln.cli.common import print_json
    from himemvln.errors import ConfigError
    from himemvln.eval.localer_walks import backend_option, render_walks
    from himemvln.memory import PAPER_SCHEDULE, ViewWeights
    from himemvln.memory.calibration import WEIGHT_PRESETS, hist_edges, histogram, measure

    if args.basis_dim < 0:
        raise ConfigError("calibrate-localer: --basis-dim must be >= 0")
    if args.limit < 1 or args.wander_steps < 0 or args.gt_spacing <= 0:
        raise ConfigError("calibrate-localer: --limit >= 1, --wander-steps >= 0, --gt-spacing > 0")
    if not 0.0 <= args.back_prob <= 1.0:
        raise ConfigError(f"calibrate-localer: --back-prob {args.back_prob} must be in [0, 1]")
    if args.weights is not None and args.weights not in WEIGHT_PRESETS:
        raise ConfigError(
            f"calibrate-localer: unknown --weights {args.weights!r}. Available: "
            f"{', '.join(sorted(WEIGHT_PRESETS))}"
        )
    if args.encoder is None:
        from himemvln.perception.registry import DEFAULT_ENCODER

        args.encoder = DEFAULT_ENCODER
    options = {k: v for k, v in (("checkpoint", args.checkpoint), ("model", args.model)) if v}
    options.update(backend_option(args.encoder, args.encoder_backend))
    walks = render_walks(
        args.split,
        args.encoder,
        limit=args.limit,
        encoder_options=options,
        gt_spacing=args.gt_spacing,
        wander_steps=args.wander_steps,
        back_prob=args.back_prob,
        wander_mode=args.wander_mode,
        seed=args.seed,
        cache=not args.no_cache,
    )
    saved = None
    if args.save_feature_space:
        import numpy as np

        from himemvln.memory.feature_space import FeatureSpace

        fitted = FeatureSpace.fit(np.concatenate([w.views for w in walks]), args.basis_dim or None)
        saved = str(fitted.save(args.save_feature_space))
    space, space_source = _feature_space(args.feature_space, args.encoder)
    if space is not None:
        walks = [_in_space(w, space) for w in walks]
    config = _localer_config(args)
    weights = config.view_weights
    if args.weights:
        weights = ViewWeights(*WEIGHT_PRESETS[args.weights])
    compare = []
    # one BLAS thread: the Localer's products are small, and waking threads on a busy
    # machine costs more than they save (the eval workers run the same way)
    with threadpool_limits(limits=1, user_api="blas"):
        result = measure(walks, weights, config)
        if args.compare:  # the presets are fans of the paper's single location embedding
            fan = replace(config, ring_matching=False, schedule=PAPER_SCHEDULE)
            for name, (offsets, w) in WEIGHT_PRESETS.items():
                compare.append({"preset": name, **measure(walks, ViewWeights(offsets, w), fan)})
    meta = {
        "split": args.split,
        "encoder": args.encoder,
        "episodes": len(walks) // 2,
        "walks": len(walks),
        "steps": sum(len(w) for w in walks),
        "feature_space": space_source,
        "saved_feature_space": saved,
    }
    if args.plot:
        _plot(args.plot, result, meta)
    if args.json:
        same, near, diff = result.pop("_arrays")
        edges = hist_edges(same, diff)
        result["histogram"] = {
            "edges": edges.tolist(),
            "same": histogram(same, edges),
            "near": histogram(near, edges),
            "different": histogram(diff, edges),
        }
        for r in compare:
            r.pop("_arrays")
        print_json({**meta, **result, "compare": compare})
        return 0
    _print_report(result, compare, meta)
    return 0
