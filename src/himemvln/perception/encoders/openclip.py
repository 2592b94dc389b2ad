"""CLIP / SigLIP view embeddings through ``open_clip``, from a local checkpoint only.

The HiMemVLN paper's memory uses frozen SigLIP features. ``open_clip`` is the optional extra
``himemvln[clip]``; the weights must already be on disk (a robot or a cluster node often has
no network), so a hub name without a local file is refused with the steps to fetch one.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from himemvln.errors import ConfigError, MissingExtraError
from himemvln.perception.encoders.base import check_images, configure_threads, l2_normalise

logger = logging.getLogger(__name__)

HUB_PREFIX = "hf-hub:"
WEIGHT_FILES = (
    "open_clip_model.safetensors",
    "open_clip_pytorch_model.bin",
    "model.safetensors",
    "pytorch_model.bin",
)
DEFAULT_MODEL = "ViT-B-16-SigLIP"


def architecture_name(model: str) -> str:
    """``hf-hub:timm/ViT-B-16-SigLIP`` -> ``ViT-B-16-SigLIP`` (open_clip's config name)."""
    return model[len(HUB_PREFIX) :].rsplit("/", 1)[-1] if model.startswith(HUB_PREFIX) else model


def resolve_checkpoint(model: str, checkpoint: str | Path | None) -> Path:
    """The weights file to load: ``checkpoint`` itself, or the weights inside a directory."""
    how = (
        f"download it once, e.g. `huggingface-cli download timm/{architecture_name(model)} "
        f"--local-dir DIR`, then pass checkpoint=DIR (or the .bin/.safetensors file inside)"
    )
    if checkpoint is None:
        raise ConfigError(
            f"OpenClipEncoder({model!r}): no local checkpoint given and nothing is downloaded "
            f"at run time; {how}"
        )
    path = Path(checkpoint).expanduser()
    if path.is_dir():
        for name in WEIGHT_FILES:
            if (path / name).is_file():
                return path / name
        raise ConfigError(
            f"{path}: no open_clip weights inside (looked for {', '.join(WEIGHT_FILES)}); {how}"
        )
    if not path.is_file():
        raise ConfigError(f"{path}: checkpoint not found; {how}")
    return path


class OpenClipEncoder:
    """Image tower of an open_clip model; ``encode`` -> [N, embed_dim] unit vectors."""

    name = "openclip"

    def __init__(
        self,
        model: str = DEFAULT_MODEL,
        checkpoint: str | Path | None = None,
        *,
        threads: int | None = None,
        device: str = "cpu",
        backend: str = "torch",
    ) -> None:
        if backend != "torch":
            raise ConfigError(
                f"encoder backend {backend!r}: open_clip encoders run on torch only; drop the "
                "backend or set it to torch"
            )
        weights = resolve_checkpoint(model, checkpoint)  # fail on paths before importing
        try:
            import open_clip
        except ImportError as exc:
            raise MissingExtraError(
                "OpenClipEncoder (CLIP/SigLIP view embeddings)", "pip install 'himemvln[clip]'"
            ) from exc
        import torch

        self.threads = configure_threads(threads)
        self.device = torch.device(device)
        arch = architecture_name(model)
        clip, _, preprocess = open_clip.create_model_and_transforms(arch, pretrained=str(weights))
        self._model = clip.to(self.device).eval()
        self._preprocess = preprocess
        with torch.inference_mode():
            probe = self._embed(np.zeros((1, 32, 32, 3), np.uint8))
        self.dim = int(probe.shape[1])
        logger.info("open_clip %s from %s: %d-d embeddings", arch, weights, self.dim)

    def _embed(self, images: np.ndarray) -> np.ndarray:
        import torch
        from PIL import Image

        batch = torch.stack([self._preprocess(Image.fromarray(im)) for im in images])
        feats = self._model.encode_image(batch.to(self.device))
        return feats.float().cpu().numpy()

    def encode(self, images: np.ndarray) -> np.ndarray:
        import torch

        images = check_images(images, type(self).__name__)
        with torch.inference_mode():
            return l2_normalise(self._embed(images))
