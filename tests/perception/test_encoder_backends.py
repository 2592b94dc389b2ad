"""Compiled encoder backends: agreement with torch on real rendered house panoramas, the
cached ONNX export (reused, rebuilt when stale or damaged), threads, and the error paths."""

from __future__ import annotations

import importlib.util
import os
import random
import typing
from pathlib import Path

import numpy as np
import pytest

from himemvln.errors import ConfigError, MissingExtraError
from himemvln.eval.config import EfficientNetSettings, load_config
from himemvln.perception.encoders.efficientnet import DEFAULT_BACKEND, EfficientNetLiteEncoder
from himemvln.perception.encoders.openclip import OpenClipEncoder
from himemvln.perception.encoders.runtime import BACKENDS, RUNTIMES, cached_export

INSTALLED = [b for b in RUNTIMES if importlib.util.find_spec(b) is not None]
runtimes = pytest.mark.parametrize(
    "backend",
    [
        pytest.param(b, marks=pytest.mark.skipif(b not in INSTALLED, reason=f"{b} not installed"))
        for b in RUNTIMES
    ],
)


@pytest.fixture(scope="module")
def house_views() -> np.ndarray:
    """Three panoramas of a generated house from the real renderer: [3, 12, 224, 224, 3]."""
    from himemvln.envs.house.env import HouseEnvConfig, HouseScene
    from himemvln.envs.house.generate import generate_house

    scene = HouseScene(generate_house(8), HouseEnvConfig())
    rng = random.Random(8)
    try:
        return np.stack(
            [
                scene.renderer.render(scene.grid.sample_point(rng), rng.uniform(0, 6.28)).rgb
                for _ in range(3)
            ]
        )
    finally:
        scene.close()


@pytest.fixture(scope="module")
def torch_encoder() -> EfficientNetLiteEncoder:
    return EfficientNetLiteEncoder(backend="torch", threads=1)


def _cosines(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sum(a * b, axis=1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))


@runtimes
def test_runtime_embeddings_agree_with_torch_per_view(backend, house_views, torch_encoder):
    from himemvln.memory.feature_space import shipped_feature_space

    enc = EfficientNetLiteEncoder(backend=backend, threads=1)
    space = shipped_feature_space("efficientnet-lite0")
    assert space is not None
    for views in house_views:
        ref, out = torch_encoder.encode(views), enc.encode(views)
        assert out.shape == (12, 1280) and out.dtype == np.float32
        assert _cosines(out, ref).min() >= 0.999
        # the Localer compares centred views, where a small error weighs more: still agrees
        assert _cosines(space.apply(out), space.apply(ref)).min() >= 0.999
    # distinct places stay distinct: the runtime is not a constant map
    assert float(enc.encode(house_views[0])[0] @ enc.encode(house_views[1])[6]) < 0.99


@runtimes
def test_batches_and_resizing_match_one_call(backend, house_views, torch_encoder):
    whole = EfficientNetLiteEncoder(backend=backend, threads=1)
    chunked = EfficientNetLiteEncoder(backend=backend, threads=1, batch=5)  # 5 + 5 + 2 views
    np.testing.assert_allclose(
        chunked.features(house_views[0]), whole.features(house_views[0]), rtol=1e-4, atol=1e-4
    )
    small = house_views[1][:, ::2, ::2]  # 112 px views are resized as the torch backend does
    assert _cosines(whole.encode(small), torch_encoder.encode(small)).min() >= 0.999


@runtimes
def test_threads_follow_the_setting(backend):
    assert EfficientNetLiteEncoder(backend=backend, threads=1).threads == 1
    if backend == "onnxruntime":
        enc = EfficientNetLiteEncoder(backend=backend, threads=2)
        assert enc._compiled._session.get_session_options().intra_op_num_threads == 2


def test_default_backend_is_a_runtime_and_config_lists_every_backend() -> None:
    assert DEFAULT_BACKEND in RUNTIMES
    field = EfficientNetSettings.model_fields["backend"].annotation
    literal = next(a for a in typing.get_args(field) if a is not type(None))
    assert set(typing.get_args(literal)) == set(BACKENDS)
    assert load_config(None, ["encoder.backend=torch"]).encoder.backend == "torch"
    # unset, it is resolved, so that a run's config.yaml names the backend it ran
    assert load_config(None, []).encoder.backend == DEFAULT_BACKEND
    assert load_config(None, ["encoder.name=openclip"]).encoder.backend == "torch"
    with pytest.raises(ConfigError):
        load_config(None, ["encoder.backend=tensorrt"])


def test_bad_backend_options_are_refused() -> None:
    with pytest.raises(ConfigError, match="torch, onnxruntime, openvino"):
        EfficientNetLiteEncoder(backend="tflite")
    with pytest.raises(ConfigError, match="use backend=torch"):
        EfficientNetLiteEncoder(backend="onnxruntime", device="cuda")
    with pytest.raises(ConfigError, match="torch-backend option"):
        EfficientNetLiteEncoder(backend="onnxruntime", fuse=False)
    with pytest.raises(ConfigError, match="batch must be >= 1"):
        EfficientNetLiteEncoder(batch=0)


def test_openclip_with_a_compiled_backend_is_refused() -> None:
    with pytest.raises(
        ConfigError, match=r"encoder.backend=onnxruntime: encoder.backend: .*'torch'"
    ):
        load_config(None, ["encoder.name=openclip", "encoder.backend=onnxruntime"])
    with pytest.raises(ConfigError, match="open_clip encoders run on torch only"):
        OpenClipEncoder(checkpoint="unused", backend="onnxruntime")


@pytest.mark.skipif("openvino" in INSTALLED, reason="openvino is installed")
def test_missing_openvino_names_the_install() -> None:
    with pytest.raises(MissingExtraError, match=r"himemvln\[openvino\]"):
        EfficientNetLiteEncoder(backend="openvino")


# -- the export cache, on a small real module ------------------------------------------------
def _tiny_module():
    import torch

    torch.manual_seed(0)
    return torch.nn.Sequential(torch.nn.Conv2d(3, 4, 3), torch.nn.Flatten(1)).eval()


def _export(weights, cache, graph="tiny:v1"):
    import torch

    class NHWC(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.net = _tiny_module()

        def forward(self, x):
            return self.net(x.permute(0, 3, 1, 2))

    return cached_export("tiny", weights, graph, NHWC, np.zeros((1, 5, 5, 3), np.float32), cache)


@pytest.mark.skipif("onnxruntime" not in INSTALLED, reason="onnxruntime not installed")
def test_export_is_cached_and_rebuilt_when_stale_or_damaged(tmp_path) -> None:
    import onnxruntime as ort

    weights = tmp_path / "w.bin"
    weights.write_bytes(b"weights v1")
    cache = tmp_path / "cache"
    first = _export(weights, cache)
    assert first.is_file() and first.with_suffix(".json").is_file()
    stamp = first.stat().st_mtime_ns
    os.utime(first, ns=(stamp - 10**9, stamp - 10**9))
    assert _export(weights, cache) == first  # reused: not written again
    assert first.stat().st_mtime_ns == stamp - 10**9

    first.write_bytes(first.read_bytes()[:100])  # a truncated file is exported again
    assert _export(weights, cache) == first
    session = ort.InferenceSession(str(first), providers=["CPUExecutionProvider"])
    assert session.run(None, {"images": np.ones((2, 5, 5, 3), np.float32)})[0].shape == (2, 36)

    weights.write_bytes(b"weights v2")  # other weights: another file
    assert _export(weights, cache) != first
    assert _export(weights, cache, graph="tiny:v2") not in (first, _export(weights, cache))
    assert not list(cache.glob("*.tmp.*"))  # temporaries renamed into place


def test_exports_live_under_the_cache_directory(tmp_path, monkeypatch) -> None:
    from himemvln.perception.encoders.runtime import export_dir

    monkeypatch.setenv("HIMEMVLN_CACHE", str(tmp_path))
    assert export_dir() == tmp_path / "encoders"
    monkeypatch.delenv("HIMEMVLN_CACHE")
    assert export_dir() == Path.home() / ".cache" / "himemvln" / "encoders"
