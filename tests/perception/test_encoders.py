"""Image encoders: shapes, unit norms, determinism (on every backend), and the optional-extra
error paths."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from himemvln.errors import ConfigError, MissingExtraError
from himemvln.perception.encoders.base import ImageEncoder, orthogonal_projection
from himemvln.perception.encoders.openclip import OpenClipEncoder, architecture_name
from himemvln.perception.synthetic import demo_scene, render_panorama


@pytest.fixture(
    scope="module",
    params=[
        pytest.param(
            b,
            marks=pytest.mark.skipif(
                b != "torch" and importlib.util.find_spec(b) is None, reason=f"{b} not installed"
            ),
        )
        for b in ("torch", "onnxruntime", "openvino")
    ],
)
def encoder(request):
    """The contract below runs on every encoder backend."""
    from himemvln.perception.encoders.efficientnet import EfficientNetLiteEncoder

    return EfficientNetLiteEncoder(projection_dim=512, backend=request.param)


@pytest.fixture(scope="module")
def views() -> np.ndarray:
    return render_panorama(demo_scene(), (0.0, 0.0), 0.0, depth_size=8, rgb_size=112).rgb


def test_shape_norm_and_protocol(encoder, views) -> None:
    assert isinstance(encoder, ImageEncoder)
    out = encoder.encode(views)
    assert out.shape == (12, 512) and out.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-5)
    assert encoder.features(views[:2]).shape == (2, 1280)


def test_same_image_same_embedding_different_images_differ(encoder, views) -> None:
    batch = np.stack([views[0], views[0], views[6]])
    out = encoder.encode(batch)
    np.testing.assert_allclose(out[0], out[1], atol=1e-6)
    assert float(out[0] @ out[2]) < 0.99  # kitchen door view vs the back wall
    again = encoder.encode(views[0])  # a single [H, W, 3] image is a batch of one
    np.testing.assert_allclose(again[0], out[0], atol=1e-5)  # independent of the batch


def test_projection_is_fixed_and_orthonormal(encoder) -> None:
    p = orthogonal_projection(1280, 512, seed=0)  # the encoder's: cached by the fixture
    np.testing.assert_allclose(p.T @ p, np.eye(512), atol=1e-4)
    small = orthogonal_projection(64, 16, seed=3)
    np.testing.assert_array_equal(small, orthogonal_projection.__wrapped__(64, 16, seed=3))
    assert not np.allclose(small, orthogonal_projection(64, 16, seed=4))
    with pytest.raises(ConfigError):
        orthogonal_projection(512, 1280, seed=0)


def test_bad_images_are_refused(encoder) -> None:
    with pytest.raises(ConfigError, match="uint8"):
        encoder.encode(np.zeros((2, 32, 32, 3), np.float32))
    with pytest.raises(ConfigError, match=r"\[N, H, W, 3\]"):
        encoder.encode(np.zeros((2, 32, 32), np.uint8))


def test_fused_batchnorm_gives_the_same_features(encoder, views) -> None:
    from himemvln.perception.encoders.efficientnet import EfficientNetLiteEncoder

    plain = EfficientNetLiteEncoder(fuse=False, backend="torch")
    np.testing.assert_allclose(plain.features(views[:3]), encoder.features(views[:3]), atol=1e-3)


def test_openclip_hub_name_without_local_file_says_how(tmp_path) -> None:
    with pytest.raises(ConfigError, match="checkpoint=DIR") as err:
        OpenClipEncoder("hf-hub:timm/ViT-SO400M-14-SigLIP")
    assert "huggingface-cli download timm/ViT-SO400M-14-SigLIP" in str(err.value)
    with pytest.raises(ConfigError, match="no open_clip weights inside"):
        OpenClipEncoder("ViT-B-16-SigLIP", checkpoint=tmp_path)
    with pytest.raises(ConfigError, match="not found"):
        OpenClipEncoder("ViT-B-16-SigLIP", checkpoint=tmp_path / "nope.bin")
    assert architecture_name("hf-hub:timm/ViT-B-16-SigLIP") == "ViT-B-16-SigLIP"


@pytest.mark.skipif(
    importlib.util.find_spec("open_clip") is not None, reason="open_clip is installed"
)
def test_openclip_missing_extra_names_the_install(tmp_path) -> None:
    weights = tmp_path / "open_clip_pytorch_model.bin"
    weights.write_bytes(b"not really weights")
    with pytest.raises(MissingExtraError, match=r"pip install 'himemvln\[clip\]'"):
        OpenClipEncoder("ViT-B-16-SigLIP", checkpoint=tmp_path)
