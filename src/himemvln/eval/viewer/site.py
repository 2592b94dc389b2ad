"""``himemvln view``: a run folder as a static site that opens from disk (no server).

Layout of the site (default ``RUN_DIR/viewer``)::

    index.html viewer.js viewer.css   the page (package data, copied as they are)
    data/index.js                     the episode list: metrics, amnesia, how it ended
    data/episode_<n>.js               one episode: steps, candidates, texts, prompt, answer
    maps/episode_<n>.png              its top-down map (eval.plots), with the map's frame
    frames/<episode>/step_<k>.jpg     the view strips eval recorded (eval.step_images)
    videos/episode_<n>.mp4            with --video

Data travel as ``<script>`` files calling ``HIMEM.index(...)`` / ``HIMEM.episode(...)``
because a page opened from ``file://`` may not ``fetch`` its neighbours.
"""

from __future__ import annotations

import json
import logging
import shutil
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from himemvln.core.jsonable import json_default
from himemvln.errors import ConfigError
from himemvln.eval.config import EvalConfig
from himemvln.eval.dataset import EvalDataset
from himemvln.eval.plots import MapFrame, draw_episode_map, house_outline
from himemvln.eval.report import how_it_ended, step_limit
from himemvln.eval.results import RunLines, read_result_lines
from himemvln.eval.step_images import FRAMES_DIR

log = logging.getLogger(__name__)

TEMPLATE_FILES = ("index.html", "viewer.js", "viewer.css")
METRIC_KEYS = ("SR", "NE", "SPL", "nDTW", "SDTW", "OSR", "TL", "steps", "collisions")
AMNESIA_KEYS = ("revisit_rate", "loop_count", "reversal_rate")


@dataclass(frozen=True)
class Site:
    out_dir: Path
    index: Path
    episodes: int
    videos: tuple[Path, ...] = ()


def load_run_config(run_dir: Path) -> EvalConfig:
    path = run_dir / "config.yaml"
    if not path.is_file():
        raise ConfigError(
            f"{path}: missing; expected an eval output folder (run 'himemvln eval --out "
            f"{run_dir}' first)"
        )
    data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    try:
        return EvalConfig.model_validate(data)
    except Exception as exc:  # noqa: BLE001 - any invalid config is the same refusal
        raise ConfigError(f"{path}: not a valid eval configuration ({exc})") from exc


def episode_slug(index: int) -> str:
    """File names by position in the run: episode ids may hold any character."""
    return f"episode_{index:04d}"


def build_site(
    run_dir: Path,
    out_dir: Path | None = None,
    *,
    dataset: EvalDataset | None = None,
    video: bool = False,
) -> Site:
    """Write the viewer of ``run_dir`` into ``out_dir``; returns where its index.html is."""
    from himemvln.eval.factory import resolve_dataset

    config = load_run_config(run_dir)
    lines_path = run_dir / "episodes.jsonl"
    state = RunLines.of(read_result_lines(lines_path))
    if not state.finished and not state.errored:
        raise ConfigError(f"{lines_path}: no episode has ended yet; nothing to show")
    out = out_dir or run_dir / "viewer"
    dataset = dataset or resolve_dataset(config.run, config.env.scenes_dir)
    by_id = {e.episode_id: e for e in dataset.episodes}
    order = [e.episode_id for e in dataset.episodes]
    ids = [eid for eid in order if eid in state.finished or eid in state.errored]
    unknown = sorted((set(state.finished) | set(state.errored)) - set(order))
    if unknown:
        raise ConfigError(
            f"{lines_path}: episodes {unknown[:5]} are not in the run's dataset "
            f"({dataset.name}); was config.yaml's run.split/run.episodes changed?"
        )
    for sub in ("data", "maps"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    _copy_templates(out)
    outline_of = outline_provider(config, dataset)
    limit = step_limit(config)
    entries: list[dict[str, Any]] = []
    videos: list[Path] = []
    for n, eid in enumerate(ids):
        line = state.finished.get(eid) or state.errored[eid]
        slug = episode_slug(n)
        episode = by_id[eid]
        map_png = out / "maps" / f"{slug}.png"
        frame = draw_episode_map(
            map_png, line, episode, dataset.gt.get(eid), outline_of(episode), _metrics(line)
        )
        steps = _copy_frames(run_dir, out, line)
        entry = index_entry(line, episode.instruction.text, slug, limit)
        data = episode_data(line, entry, frame, steps)
        if video:
            from himemvln.eval.video import write_episode_video

            mp4 = out / "videos" / f"{slug}.mp4"
            if write_episode_video(mp4, out, data, map_png, frame) is not None:
                data["video"] = f"videos/{slug}.mp4"
                videos.append(mp4)
        _write_js(out / "data" / f"{slug}.js", "episode", data)
        entries.append(entry)
    run_info = {"run_dir": str(run_dir), "split": dataset.name, "config": config.to_dict()}
    _write_js(out / "data" / "index.js", "index", {"run": run_info, "episodes": entries})
    return Site(out, out / "index.html", len(entries), tuple(videos))


def _copy_templates(out: Path) -> None:
    root = resources.files("himemvln.eval.viewer") / "templates"
    for name in TEMPLATE_FILES:
        (out / name).write_bytes((root / name).read_bytes())


def outline_provider(config: EvalConfig, dataset: EvalDataset) -> Any:
    if config.env.kind != "house" or dataset.scenes_dir is None:
        return lambda episode: None
    from himemvln.envs.house.env import house_id_of, house_spec_provider

    provider = house_spec_provider(dataset.scenes_dir)

    def outline(episode: Any) -> Any:
        try:
            return house_outline(provider(house_id_of(episode.scene_id)))
        except Exception as exc:  # noqa: BLE001 - a map without walls beats no map
            log.warning("episode %s: no house outline (%s)", episode.episode_id, exc)
            return None

    return outline


def _metrics(line: dict[str, Any]) -> dict[str, Any] | None:
    metrics = line.get("metrics") or {}
    protocol = "vlnce" if "vlnce" in metrics else next(iter(metrics), None)
    return metrics.get(protocol) if protocol else None


def _copy_frames(run_dir: Path, out: Path, line: dict[str, Any]) -> list[dict[str, Any]]:
    """The episode's step records, each ``view_strip`` copied into the site (or None)."""
    steps = list((line.get("log") or {}).get("steps") or [])
    for step in steps:
        name = step.get("view_strip")
        if not name:
            continue
        src = run_dir / name
        if not src.is_file():
            log.warning("%s: missing (a view strip named in episodes.jsonl)", src)
            step["view_strip"] = None
            continue
        if not name.startswith(f"{FRAMES_DIR}/"):
            raise ConfigError(
                f"{run_dir / 'episodes.jsonl'}: view_strip {name!r} is outside "
                f"{FRAMES_DIR}/; the line was edited by hand?"
            )
        dst = out / name
        if dst.resolve() != src.resolve():
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dst)
    return steps


def index_entry(
    line: dict[str, Any], instruction: str, slug: str, limit: int | None = None
) -> dict[str, Any]:
    metrics = _metrics(line) or {}
    return {
        "id": str(line["episode_id"]),
        "slug": slug,
        "instruction": instruction,
        "ended": how_it_ended(line, limit),
        "metrics": {k: metrics.get(k) for k in METRIC_KEYS},
        "amnesia": {k: metrics.get(k) for k in AMNESIA_KEYS},
        "error": (line.get("error") or {}).get("message") if line.get("error") else None,
    }


def episode_data(
    line: dict[str, Any],
    entry: dict[str, Any],
    frame: MapFrame,
    steps: list[dict[str, Any]],
) -> dict[str, Any]:
    """What the episode page shows; positions come from the record (or what was walked)."""
    log_data = line.get("log") or {}
    record = line if line.get("positions") else (line.get("walked") or {})
    positions = record.get("positions") or []
    decision_ends = record.get("decision_indices") or []
    localer = log_data.get("localer") or {}
    return {
        **entry,
        "map": {"image": f"maps/{entry['slug']}.png", **frame.to_json()},
        "path": [[p[0], p[2]] for p in positions],
        "decision_ends": decision_ends,
        "steps": [_step_data(s) for s in steps],
        "graph": localer.get("graph"),
        "localizations": localer.get("steps") or [],
        "schema": (log_data.get("globaler") or {}).get("schema"),
        "llm_usage": log_data.get("llm_usage"),
        "traceback": (line.get("error") or {}).get("traceback") if line.get("error") else None,
    }


def _step_data(step: dict[str, Any]) -> dict[str, Any]:
    decision = step.get("decision") or {}
    record = decision.get("record") or {}
    return {
        "step": step.get("step"),
        "pose": step.get("pose"),
        "view_strip": step.get("view_strip"),
        "candidates": step.get("candidates") or [],
        "localization": step.get("localization"),
        "localer_text": step.get("localer_text"),
        "globaler_text": step.get("globaler_text"),
        "choice": decision.get("decision"),
        "reasoning": decision.get("reasoning"),
        "parse_status": record.get("parse_status"),
        "fallback_reason": record.get("fallback_reason"),
        "llm_error": record.get("error"),
        "messages": record.get("messages") or [],
        "raw_output": record.get("raw_output"),
        "repair_output": record.get("repair_output"),
        "action": step.get("action"),
        "executed": step.get("executed"),
    }


def _write_js(path: Path, call: str, data: Any) -> None:
    # a JS literal (NaN allowed); "</" escaped so no string can close the <script> element
    text = json.dumps(data, default=json_default).replace("</", "<\\/")
    path.write_text(f"HIMEM.{call}({text});\n", encoding="utf-8")


def write_run_videos(
    run_dir: Path, lines: list[dict[str, Any]], dataset: EvalDataset, config: EvalConfig
) -> list[Path]:
    """``eval --video``: ``videos/episode_<id>.mp4`` in the run folder for each finished
    episode that has none yet (a resumed run adds the new ones)."""
    import tempfile

    from himemvln.eval.step_images import episode_frames_dir
    from himemvln.eval.video import ffmpeg_module, write_episode_video

    ffmpeg_module()  # the missing extra is an error before any work
    by_id = {e.episode_id: e for e in dataset.episodes}
    outline_of = outline_provider(config, dataset)
    written = []
    with tempfile.TemporaryDirectory(prefix="himemvln-video-") as tmp:
        for line in lines:
            eid = str(line["episode_id"])
            path = run_dir / "videos" / f"{episode_frames_dir(Path(), eid).name}.mp4"
            if path.exists():
                continue
            episode = by_id[eid]
            png = Path(tmp) / "map.png"
            metrics = (line.get("metrics") or {}).get("vlnce")
            frame = draw_episode_map(
                png, line, episode, dataset.gt.get(eid), outline_of(episode), metrics
            )
            entry = index_entry(line, episode.instruction.text, eid, step_limit(config))
            steps = list((line.get("log") or {}).get("steps") or [])
            data = episode_data(line, entry, frame, steps)
            if write_episode_video(path, run_dir, data, png, frame) is not None:
                written.append(path)
    return written
