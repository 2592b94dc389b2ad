"""``himemvln predictions RUN_DIR --out FILE``: the VLN-CE leaderboard file of a finished run."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def register(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "predictions",
        help="write the VLN-CE leaderboard predictions file of a finished run",
        description="Write the predictions file VLN-CE's 'inference' run type writes "
        "(INFERENCE.PREDICTIONS_FILE, format r2r): a JSON object mapping each episode id to "
        "the agent's states [{position, heading, stop}, ...], start first. Reads RUN_DIR's "
        "config.yaml (for the episodes) and episodes.jsonl; every selected episode must have "
        "finished. An eval on an unscored split writes RUN_DIR/predictions.json by itself.",
    )
    parser.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="an eval --out folder")
    parser.add_argument(
        "--out",
        type=Path,
        required=True,
        metavar="FILE",
        help="the predictions file to write (JSON)",
    )
    parser.set_defaults(func=_predictions)


def _predictions(args: argparse.Namespace) -> int:
    from himemvln.errors import ConfigError
    from himemvln.eval.config import load_config
    from himemvln.eval.factory import resolve_dataset
    from himemvln.eval.predictions import check_complete, write_predictions
    from himemvln.eval.results import RunLines, read_result_lines

    config_path = args.run_dir / "config.yaml"
    if not config_path.is_file():
        raise ConfigError(
            f"{config_path}: missing; expected the --out folder of a 'himemvln eval' run"
        )
    config = load_config(config_path)
    dataset = resolve_dataset(config.run, config.env.scenes_dir)
    episodes = dataset.episodes[: config.run.limit] if config.run.limit else dataset.episodes
    state = RunLines.of(read_result_lines(args.run_dir / "episodes.jsonl"))
    lines = list(state.finished.values())
    check_complete(args.run_dir, lines, episodes)
    path = write_predictions(args.out, lines, episodes)
    print(f"{path}: predictions of {len(episodes)} episodes (VLN-CE r2r inference format)")
    return 0
