"""The CWP waypoint predictor end to end: panorama -> trunks -> TRM head -> NMS -> waypoints.

Weights come from three published files, none shipped here:

* ``checkpoint``: the predictor, ``{'predictor': {'state_dict': ...}}`` as saved by
  Discrete-Continuous-VLN (RGB-D, ``check_val_best_avg_wayscore``) or ETPNav (depth only,
  ``check_cwp_bestdist_hfov90``); the layout is detected from its keys unless ``variant`` is
  given.
* ``depth_checkpoint``: DD-PPO ``gibson-2plus-resnet50.pth`` (its ``visual_encoder``).
* ``rgb_checkpoint``: torchvision's ImageNet ``resnet50-*.pth`` (RGB-D variant only).

A checkpoint whose keys do not match the architecture is refused with the missing and
unexpected keys, never half-loaded.
"""

from __future__ import annotations

import logging
import math
import pickle
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from himemvln.core import NUM_VIEWS, Panorama, Waypoint
from himemvln.errors import CheckpointError, ConfigError
from himemvln.perception.encoders.base import configure_threads
from himemvln.perception.waypoints.base import MAX_CANDIDATES
from himemvln.perception.waypoints.nms import CWP_NMS_WINDOW, decode_cwp_logits
from himemvln.perception.waypoints.resnets import (
    DDPPODepthEncoder,
    ResNet50Trunk,
    ddppo_visual_encoder_weights,
)
from himemvln.perception.waypoints.trm import VARIANTS, BinaryDistPredictorTRM

logger = logging.getLogger(__name__)

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
RGB_INPUT = 224
DEPTH_INPUT = 256
DEPTH_RANGE = 10.0  # VLN-CE normalises depth over 0-10 m


def _torch_load(path: Path, trust: bool) -> Any:
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint file not found")
    try:
        return torch.load(path, map_location="cpu", weights_only=not trust)
    except pickle.UnpicklingError as exc:
        raise CheckpointError(
            f"{path}: holds more than tensors, so it was not unpickled ({exc}). If you trust "
            "the file, pass trust_checkpoint=True"
        ) from exc


def _strip_module_prefix(state: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Drop a DataParallel ``module.`` prefix present on every key."""
    if state and all(k.startswith("module.") for k in state):
        return {k[len("module.") :]: v for k, v in state.items()}
    return dict(state)


def load_strict(module: nn.Module, state: Mapping[str, torch.Tensor], source: str) -> None:
    """Load ``state`` into ``module`` only if keys and shapes match exactly."""
    own = module.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    bad_shapes = [
        f"{k}: checkpoint {tuple(state[k].shape)} vs model {tuple(own[k].shape)}"
        for k in sorted(set(own) & set(state))
        if tuple(state[k].shape) != tuple(own[k].shape)
    ]
    if missing or unexpected or bad_shapes:
        lines = [f"{source}: the checkpoint does not match {type(module).__name__}"]
        if missing:
            lines.append(f"missing keys ({len(missing)}): {', '.join(missing)}")
        if unexpected:
            lines.append(f"unexpected keys ({len(unexpected)}): {', '.join(unexpected)}")
        if bad_shapes:
            lines.append(f"shape mismatches: {'; '.join(bad_shapes)}")
        raise CheckpointError("\n".join(lines))
    module.load_state_dict(dict(state), strict=True)


def predictor_state_dict(checkpoint: Any, source: str) -> dict[str, torch.Tensor]:
    """The ``['predictor']['state_dict']`` of a CWP checkpoint (a bare state dict also works)."""
    if isinstance(checkpoint, Mapping) and "predictor" in checkpoint:
        inner = checkpoint["predictor"]
        if not isinstance(inner, Mapping) or "state_dict" not in inner:
            raise CheckpointError(f"{source}: field 'predictor' has no 'state_dict'")
        return _strip_module_prefix(inner["state_dict"])
    if isinstance(checkpoint, Mapping) and all(
        isinstance(v, torch.Tensor) for v in checkpoint.values()
    ):
        return _strip_module_prefix(checkpoint)
    raise CheckpointError(
        f"{source}: expected {{'predictor': {{'state_dict': ...}}}} (the CWP checkpoint layout)"
    )


def detect_variant(state: Mapping[str, torch.Tensor]) -> str:
    return "rgbd" if any(k.startswith("visual_fc_rgb.") for k in state) else "depth"


class CWPWaypointPredictor:
    """Discrete-Continuous-VLN's candidate waypoint predictor behind the WaypointPredictor
    protocol. ``require_weights=False`` builds it with random weights (tests only)."""

    name = "cwp"

    def __init__(
        self,
        checkpoint: str | Path | None = None,
        depth_checkpoint: str | Path | None = None,
        rgb_checkpoint: str | Path | None = None,
        *,
        variant: str | None = None,
        device: str = "cpu",
        max_candidates: int = MAX_CANDIDATES,
        require_weights: bool = True,
        trust_checkpoint: bool = False,
        threads: int | None = None,
    ) -> None:
        if variant is not None and variant not in VARIANTS:
            raise ConfigError(f"CWPWaypointPredictor variant {variant!r}: use one of {VARIANTS}")
        state = None
        if checkpoint is not None:
            path = Path(checkpoint)
            state = predictor_state_dict(_torch_load(path, trust_checkpoint), str(path))
            found = detect_variant(state)
            if variant is not None and variant != found:
                raise CheckpointError(f"{path}: holds the {found!r} CWP, not {variant!r}")
            variant = found
        elif require_weights:
            raise CheckpointError(
                "CWPWaypointPredictor needs its published weights: pass checkpoint=PATH "
                "(check_val_best_avg_wayscore or check_cwp_bestdist_hfov90) and "
                "depth_checkpoint=PATH (gibson-2plus-resnet50.pth); or use the weight-free "
                "'depth' waypoint predictor"
            )
        configure_threads(threads)
        self.variant = variant or "rgbd"
        self.max_candidates = max_candidates
        self.device = torch.device(device)
        self.head = BinaryDistPredictorTRM(self.variant)
        if state is not None:
            load_strict(self.head, state, str(checkpoint))
        self.depth_encoder = DDPPODepthEncoder()
        self._load_trunk(
            self.depth_encoder, depth_checkpoint, "depth", require_weights, trust_checkpoint
        )
        self.rgb_trunk: ResNet50Trunk | None = None
        if self.variant == "rgbd":
            self.rgb_trunk = ResNet50Trunk()
            self._load_trunk(
                self.rgb_trunk, rgb_checkpoint, "rgb", require_weights, trust_checkpoint
            )
        for module in self._modules():
            module.to(self.device).eval()

    def _modules(self) -> list[nn.Module]:
        return [m for m in (self.head, self.depth_encoder, self.rgb_trunk) if m is not None]

    @staticmethod
    def _load_trunk(
        module: nn.Module, path: str | Path | None, kind: str, required: bool, trust: bool
    ) -> None:
        if path is None:
            if required:
                what = "gibson-2plus-resnet50.pth" if kind == "depth" else "resnet50-*.pth"
                raise CheckpointError(f"CWPWaypointPredictor: pass {kind}_checkpoint=PATH ({what})")
            logger.warning("CWP %s trunk has random weights: its candidates mean nothing", kind)
            return
        raw = _torch_load(Path(path), trust)
        if kind == "depth":
            state = raw.get("state_dict", raw) if isinstance(raw, Mapping) else raw
            enc = ddppo_visual_encoder_weights(state)
            state = enc or _strip_module_prefix(state)
        else:
            state = {k: v for k, v in _strip_module_prefix(raw).items() if not k.startswith("fc.")}
        load_strict(module, state, str(path))

    def _features(self, panorama: Panorama) -> tuple[torch.Tensor | None, torch.Tensor]:
        # The original feeds the views clockwise: input j is panorama view (12 - j) % 12.
        order = [(NUM_VIEWS - j) % NUM_VIEWS for j in range(NUM_VIEWS)]
        depth = torch.from_numpy(np.ascontiguousarray(panorama.depth[order])).float()
        depth = (depth / DEPTH_RANGE).clamp(0.0, 1.0)[:, None].to(self.device)
        if depth.shape[-2:] != (DEPTH_INPUT, DEPTH_INPUT):
            depth = F.interpolate(depth, size=(DEPTH_INPUT, DEPTH_INPUT), mode="nearest")
        depth_feats = self.depth_encoder(depth)
        rgb_feats = None
        if self.rgb_trunk is not None:
            rgb = torch.from_numpy(np.ascontiguousarray(panorama.rgb[order])).to(self.device)
            rgb = rgb.permute(0, 3, 1, 2).float() / 255.0
            if rgb.shape[-2:] != (RGB_INPUT, RGB_INPUT):
                rgb = F.interpolate(
                    rgb,
                    size=(RGB_INPUT, RGB_INPUT),
                    mode="bilinear",
                    antialias=True,
                    align_corners=False,
                )
            mean = torch.tensor(IMAGENET_MEAN, device=self.device).view(1, 3, 1, 1)
            std = torch.tensor(IMAGENET_STD, device=self.device).view(1, 3, 1, 1)
            rgb_feats = self.rgb_trunk((rgb - mean) / std)
        return rgb_feats, depth_feats

    def logits(self, panorama: Panorama) -> np.ndarray:
        """Heatmap logits [120, 12]: row i is ``i * 3`` degrees clockwise of the heading."""
        if not math.isclose(panorama.hfov_deg, 90.0):
            logger.warning("CWP weights expect 90-degree views, got %.1f", panorama.hfov_deg)
        with torch.inference_mode():
            rgb_feats, depth_feats = self._features(panorama)
            return self.head(rgb_feats, depth_feats)[0].double().cpu().numpy()

    def predict(self, panorama: Panorama, came_from: float | None = None) -> list[Waypoint]:
        # came_from is unused: the published networks see the panorama alone.
        return decode_cwp_logits(self.logits(panorama), self.max_candidates, CWP_NMS_WINDOW)
