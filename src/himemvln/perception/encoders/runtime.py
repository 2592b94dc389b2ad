"""Compiled CPU runtimes for an image encoder: the torch model exported once to ONNX, then run
by onnxruntime or OpenVINO.

The export is made from the packaged weights at first use and cached under
``$HIMEMVLN_CACHE/encoders/`` (nothing is downloaded). Its file name carries a content hash
of the weights and of everything that shapes the graph (torch and onnx versions, opset, the
wrapper's version), so new weights or a new exporter give a new file; a manifest beside it
holds the export's own SHA-256, so a truncated or edited file is exported again instead of
failing in the runtime. Writes go to a per-process temporary name first: two workers starting
together both export, and the second rename wins with the same bytes.

The exporter is torch's TorchScript one (``dynamo=False``): with torch 2.13 it needs only the
``onnx`` package, while the dynamo exporter also needs ``onnxscript``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import threading
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from himemvln.errors import ConfigError, MissingExtraError

logger = logging.getLogger(__name__)

BACKENDS = ("torch", "onnxruntime", "openvino")
RUNTIMES = ("onnxruntime", "openvino")
INSTALL = {
    "onnxruntime": "pip install onnxruntime onnx",
    "openvino": "pip install 'himemvln[openvino]'",
}
OPSET = 17  # onnxruntime >= 1.14 and OpenVINO >= 2023.0 read it
CACHE_ENV = "HIMEMVLN_CACHE"  # the one datasets.splits.cache_root reads (core imports no os)
HASH_CHUNK = 1 << 20


class CompiledModel(Protocol):
    """``run(float32 [N, H, W, 3]) -> float32 [N, D]`` on one compiled CPU model."""

    backend: str
    threads: int

    def run(self, images: np.ndarray) -> np.ndarray: ...


def check_backend(backend: str) -> str:
    if backend not in BACKENDS:
        raise ConfigError(
            f"encoder backend {backend!r} is unknown; choose one of {', '.join(BACKENDS)}"
        )
    return backend


def backend_installed(backend: str) -> bool:
    """Whether ``backend`` can run here (the runtimes also need ``onnx`` for the export)."""
    import importlib.util

    check_backend(backend)
    needed = ["torch"] if backend == "torch" else [backend, "onnx"]
    return all(importlib.util.find_spec(name) is not None for name in needed)


def export_dir() -> Path:
    """``$HIMEMVLN_CACHE/encoders``, else ``~/.cache/himemvln/encoders``."""
    env = os.environ.get(CACHE_ENV)
    root = Path(env).expanduser() if env else Path.home() / ".cache" / "himemvln"
    return root / "encoders"


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(HASH_CHUNK), b""):
            digest.update(chunk)
    return digest.hexdigest()


def export_identity(weights: Path, graph: str) -> dict[str, str]:
    """What the exported graph depends on; its hash names the cached file."""
    import onnx
    import torch

    return {
        "weights_sha256": file_sha256(weights),
        "graph": graph,
        "torch": torch.__version__,
        "onnx": onnx.__version__,
        "exporter": "torchscript",
        "opset": str(OPSET),
    }


def _manifest_ok(onnx_path: Path, manifest_path: Path, identity: dict[str, str]) -> bool:
    if not (onnx_path.is_file() and manifest_path.is_file()):
        return False
    try:
        manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    if manifest.get("identity") != identity:
        return False
    return bool(manifest.get("onnx_sha256") == file_sha256(onnx_path))


def cached_export(
    name: str,
    weights: Path,
    graph: str,
    build: Callable[[], Any],
    sample: np.ndarray,
    cache_dir: Path | None = None,
) -> Path:
    """The ONNX file of ``build()`` (a torch module taking ``sample``-shaped float32 input
    with a free batch axis), exported now unless a valid export of the same identity exists.

    ``graph`` names the wrapper's version: change it whenever the module's inputs,
    preprocessing or outputs change, so older exports are not reused.
    """
    identity = export_identity(weights, graph)
    key = hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:16]
    folder = Path(cache_dir) if cache_dir is not None else export_dir()
    onnx_path = folder / f"{name}-{key}.onnx"
    manifest_path = onnx_path.with_suffix(".json")
    if _manifest_ok(onnx_path, manifest_path, identity):
        return onnx_path
    import torch

    folder.mkdir(parents=True, exist_ok=True)
    logger.info("exporting %s to %s (once per weights and exporter version)", name, onnx_path)
    tmp = onnx_path.with_name(f"{onnx_path.stem}.{os.getpid()}.tmp.onnx")
    module = build().eval()
    with torch.inference_mode(False), torch.no_grad(), warnings.catch_warnings():
        # the legacy exporter's deprecation and constant-folding notes are not the user's
        warnings.simplefilter("ignore")
        torch.onnx.export(
            module,
            (torch.from_numpy(sample),),
            str(tmp),
            dynamo=False,
            input_names=["images"],
            output_names=["features"],
            dynamic_axes={"images": {0: "batch"}, "features": {0: "batch"}},
            opset_version=OPSET,
        )
    manifest = {"identity": identity, "onnx_sha256": file_sha256(tmp)}
    tmp_manifest = manifest_path.with_name(f"{manifest_path.stem}.{os.getpid()}.tmp.json")
    tmp_manifest.write_text(json.dumps(manifest, indent=2), encoding="utf-8")
    tmp.replace(onnx_path)
    tmp_manifest.replace(manifest_path)
    return onnx_path


class OnnxRuntimeModel:
    """onnxruntime's CPU provider with every graph optimisation (its NCHWc layout pass made a
    panorama 2-3x faster than ORT_ENABLE_EXTENDED here), one intra-op pool, no spinning."""

    backend = "onnxruntime"

    def __init__(self, path: Path, threads: int) -> None:
        try:
            import onnxruntime as ort
        except ImportError as exc:
            raise MissingExtraError("encoder backend onnxruntime", INSTALL["onnxruntime"]) from exc
        options = ort.SessionOptions()
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        # Spinning threads burn a core while they wait: on shared cores they slow everyone
        # (2 threads, interleaved at load 3.7: 213 ms without spinning, 241 ms with).
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        self.threads = threads
        self._session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])

    def run(self, images: np.ndarray) -> np.ndarray:
        out = self._session.run(["features"], {"images": images})[0]
        return np.asarray(out, dtype=np.float32)


class OpenVinoModel:
    """OpenVINO's CPU plugin in f32, one stream, threads not pinned.

    f32 is forced: on CPUs with bf16 units OpenVINO defaults to bf16, 2x faster here but
    cosine 0.991 to torch's views, below the 0.999 the Localer's feature space needs.
    Unpinned, because W worker processes would each pin their thread to the same first core.
    """

    backend = "openvino"

    def __init__(self, path: Path, threads: int) -> None:
        try:
            import openvino as ov
        except ImportError as exc:
            raise MissingExtraError("encoder backend openvino", INSTALL["openvino"]) from exc
        core = ov.Core()
        config = {
            "INFERENCE_NUM_THREADS": threads,
            "INFERENCE_PRECISION_HINT": "f32",
            "PERFORMANCE_HINT": "LATENCY",
            "NUM_STREAMS": 1,
            "ENABLE_CPU_PINNING": False,
        }
        self.threads = threads
        self._compiled = core.compile_model(core.read_model(str(path)), "CPU", config)
        self._request = self._compiled.create_infer_request()
        self._lock = threading.Lock()  # one infer request: one call at a time

    def run(self, images: np.ndarray) -> np.ndarray:
        with self._lock:
            out = self._request.infer({0: images})[0]
            return np.array(out, dtype=np.float32)  # a copy: the request reuses its buffer


def load_compiled(backend: str, path: Path, threads: int) -> CompiledModel:
    if backend == "onnxruntime":
        return OnnxRuntimeModel(path, threads)
    if backend == "openvino":
        return OpenVinoModel(path, threads)
    raise ConfigError(f"{backend!r} is not a compiled runtime; choose one of {', '.join(RUNTIMES)}")
