"""``provenance.json``: what a run's numbers came from, beyond its configuration.

Two installs with the same ``config.yaml`` can run different agents: a wheel that lost a data
file, an edited prompt template, another checkpoint behind the same path, another model
behind the same URL. So a run records the package version, a SHA-256 of every data file it
loads, and the model id the LLM server reports; resuming a folder whose finished episodes
ran with other ones is refused, listing the differences.

Scene files (house specs, Habitat/mesh scenes) are not hashed: a Matterport scene is
hundreds of megabytes, and the episodes file that names them is.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

from himemvln import __version__
from himemvln.errors import ConfigError
from himemvln.eval.config import CwpWaypointSettings, EfficientNetSettings, EvalConfig
from himemvln.eval.dataset import EvalDataset

HASH_CHUNK = 1 << 20


@cache
def _sha256(path: str, size: int, mtime_ns: int) -> str:
    del size, mtime_ns  # part of the cache key only: a rewritten file is hashed again
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(HASH_CHUNK), b""):
            digest.update(chunk)
    return digest.hexdigest()


def file_hash(path: str | Path) -> str:
    """``sha256:<hex>`` of a file's bytes (cached per process while the file is unchanged)."""
    p = Path(path)
    stat = p.stat()
    return "sha256:" + _sha256(str(p.resolve()), stat.st_size, stat.st_mtime_ns)


def _package_files(package: str, folder: str, pattern: str) -> list[Path]:
    root = resources.files(package).joinpath(folder)
    return sorted(Path(str(root)).glob(pattern))


def data_files(config: EvalConfig, dataset: EvalDataset) -> dict[str, Path]:
    """Every data file a run of ``config`` loads, by role (a stable name for the diff)."""
    files: dict[str, Path] = {"episodes": dataset.episodes_path}
    if dataset.gt:
        files["gt"] = dataset.gt_path
    if config.localer.enabled:
        files.update(_encoder_files(config))
        space = _feature_space_file(config)
        if space is not None:
            files["localer.feature_space"] = space
    if isinstance(config.waypoints, CwpWaypointSettings):
        files["waypoints.checkpoint"] = Path(config.waypoints.checkpoint)
    if config.navigator.kind == "llm":
        for path in _package_files("himemvln.navigator", "prompts", "*.txt"):
            files[f"navigator.prompts/{path.name}"] = path
    else:
        files.update(_heuristic_files())
    if config.globaler.enabled and config.globaler.extractor == "llm":
        for path in _package_files("himemvln.memory", "prompts", "*.txt"):
            files[f"globaler.prompts/{path.name}"] = path
    return files


def _feature_space_file(config: EvalConfig) -> Path | None:
    from himemvln.memory.feature_space import shipped_feature_space_path

    option = config.localer.feature_space
    if option is None:
        return shipped_feature_space_path(config.encoder.name)
    if option.lower() == "none":
        return None
    return Path(option)


def _encoder_files(config: EvalConfig) -> dict[str, Path]:
    encoder = config.encoder
    if isinstance(encoder, EfficientNetSettings):
        from himemvln.perception.encoders.efficientnet import default_weights_path

        return {"encoder.weights": default_weights_path()}
    if encoder.checkpoint is None:
        return {}
    from himemvln.perception.encoders.openclip import resolve_checkpoint

    return {"encoder.weights": resolve_checkpoint(encoder.model, encoder.checkpoint)}


def _heuristic_files() -> dict[str, Path]:
    """The heuristic navigator's MiniLM text model (it ranks candidates by landmark text)."""
    from himemvln.navigator.text_similarity import model_dir

    folder = model_dir()
    return {
        f"navigator.text_model/{name}": folder / name for name in ("model.safetensors", "vocab.txt")
    }


def build_provenance(
    config: EvalConfig, dataset: EvalDataset, llm_model_id: str | None = None
) -> dict[str, Any]:
    """``{"himemvln": version, "files": {role: {"path", "sha256"}}, "llm_model_id"}``."""
    files = {}
    for role, path in sorted(data_files(config, dataset).items()):
        if not Path(path).is_file():
            raise ConfigError(f"{role}: {path} not found (the run reads it): fix the path")
        files[role] = {"path": str(path), "sha256": file_hash(path)}
    return {"himemvln": __version__, "files": files, "llm_model_id": llm_model_id}


def provenance_differences(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    """``provenance.<key>: old -> new`` lines; a moved file with the same bytes is no
    difference (the content is what counts)."""
    diffs = []
    for key in ("himemvln", "llm_model_id"):
        if old.get(key) != new.get(key):
            diffs.append(f"provenance.{key}: {old.get(key)!r} -> {new.get(key)!r}")
    old_files = old.get("files") or {}
    new_files = new.get("files") or {}
    for role in sorted(set(old_files) | set(new_files)):
        a, b = old_files.get(role), new_files.get(role)
        if a is None or b is None:
            diffs.append(f"provenance.files.{role}: {_file_text(a)} -> {_file_text(b)}")
        elif a.get("sha256") != b.get("sha256"):
            diffs.append(
                f"provenance.files.{role}: {_file_text(a)} -> {_file_text(b)} (content differs)"
            )
    return diffs


def _file_text(entry: Mapping[str, Any] | None) -> str:
    if entry is None:
        return "not loaded"
    return f"{entry.get('path')} ({str(entry.get('sha256', ''))[:19]})"
