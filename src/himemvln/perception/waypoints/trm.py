"""``BinaryDistPredictor_TRM`` of Discrete-Continuous-VLN, in plain PyTorch.

The candidate waypoint predictor (CWP) that ETPNav, Open-Nav and HiMemVLN reuse. Module and
parameter names follow the original (``waypoint_prediction/TRM_net.py`` and its
``transformer/waypoint_bert.py`` on top of ``pytorch_transformers``' BERT), so the published
``state_dict`` loads with ``strict=True``:

    visual_fc_rgb.1      Linear(2048*7*7 -> 768)       (RGB-D variant only)
    visual_fc_depth.1    Linear(128*4*4 -> 768)
    visual_merge.0       Linear(1536 -> 768)           (present, unused, in the depth variant)
    mergefeats_LayerNorm (depth variant only, unused by its forward, as in ETPNav)
    waypoint_TRM.bert.encoder.layer.{0,1}.{attention.self.{query,key,value},
        attention.output.{dense,LayerNorm}, intermediate.dense, output.{dense,LayerNorm}}
    vis_classifier.0 / .2  Linear(768 -> 768), Linear(768 -> 120)

Inputs are the 12 views in *clockwise* order (index j looks ``j * 30`` degrees to the right),
the order the original policies feed; output logits are [B, 120, 12], angle rows clockwise
from the heading, already rolled by ``HEATMAP_OFFSET``.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

HIDDEN = 768
HEADS = 12
INTERMEDIATE = 3072
LAYERS = 2
NEIGHBOR = 1  # each view attends to itself and one neighbour on each side
HEATMAP_OFFSET = 5
NUM_IMGS = 12
NUM_ANGLES = 120
NUM_CLASSES = 12
LAYER_NORM_EPS = 1e-12  # BertConfig's default
RGB_FEATURE_SHAPE = (2048, 7, 7)
DEPTH_FEATURE_SHAPE = (128, 4, 4)
VARIANTS = ("rgbd", "depth")


def attention_mask(num_imgs: int = NUM_IMGS, neighbor: int = NEIGHBOR) -> torch.Tensor:
    """[1, 1, N, N] 0/1 mask: view i sees views i-neighbor..i+neighbor, wrapping around."""
    idx = torch.arange(num_imgs)
    offset = (idx[None, :] - idx[:, None]) % num_imgs
    allowed = (offset <= neighbor) | (offset >= num_imgs - neighbor)
    return allowed.long().reshape(1, 1, num_imgs, num_imgs)


class BertSelfAttention(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.num_heads = HEADS
        self.head_size = HIDDEN // HEADS
        self.query = nn.Linear(HIDDEN, HIDDEN)
        self.key = nn.Linear(HIDDEN, HIDDEN)
        self.value = nn.Linear(HIDDEN, HIDDEN)
        self.dropout = nn.Dropout(0.1)  # BertConfig.attention_probs_dropout_prob

    def _split(self, x: torch.Tensor) -> torch.Tensor:
        b, n, _ = x.shape
        return x.view(b, n, self.num_heads, self.head_size).permute(0, 2, 1, 3)

    def forward(self, x: torch.Tensor, additive_mask: torch.Tensor) -> torch.Tensor:
        q, k, v = self._split(self.query(x)), self._split(self.key(x)), self._split(self.value(x))
        scores = q @ k.transpose(-1, -2) / math.sqrt(self.head_size) + additive_mask
        probs = self.dropout(torch.softmax(scores, dim=-1))
        ctx = (probs @ v).permute(0, 2, 1, 3).contiguous()
        return ctx.view(x.shape[0], x.shape[1], HIDDEN)


class BertSelfOutput(nn.Module):
    def __init__(self, hidden_dropout: float) -> None:
        super().__init__()
        self.dense = nn.Linear(HIDDEN, HIDDEN)
        self.LayerNorm = nn.LayerNorm(HIDDEN, eps=LAYER_NORM_EPS)  # noqa: N815 (original name)
        self.dropout = nn.Dropout(hidden_dropout)

    def forward(self, hidden: torch.Tensor, residual: torch.Tensor) -> torch.Tensor:
        return self.LayerNorm(self.dropout(self.dense(hidden)) + residual)


class BertAttention(nn.Module):
    def __init__(self, hidden_dropout: float) -> None:
        super().__init__()
        self.self = BertSelfAttention()
        self.output = BertSelfOutput(hidden_dropout)

    def forward(self, x: torch.Tensor, additive_mask: torch.Tensor) -> torch.Tensor:
        return self.output(self.self(x, additive_mask), x)


class BertIntermediate(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.dense = nn.Linear(HIDDEN, INTERMEDIATE)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.gelu(self.dense(x))  # pytorch_transformers' erf gelu


class BertOutput(nn.Module):
    def __init__(self, hidden_dropout: float) -> None:
        super().__init__()
        self.dense = nn.Linear(INTERMEDIATE, HIDDEN)
        self.LayerNorm = nn.LayerNorm(HIDDEN, eps=LAYER_NORM_EPS)  # noqa: N815
        self.dropout = nn.Dropout(hidden_dropout)

    def forward(self, hidden: torch.Tensor, residual: torch.Tensor) -> torch.Tensor:
        return self.LayerNorm(self.dropout(self.dense(hidden)) + residual)


class BertLayer(nn.Module):
    def __init__(self, hidden_dropout: float) -> None:
        super().__init__()
        self.attention = BertAttention(hidden_dropout)
        self.intermediate = BertIntermediate()
        self.output = BertOutput(hidden_dropout)

    def forward(self, x: torch.Tensor, additive_mask: torch.Tensor) -> torch.Tensor:
        attended = self.attention(x, additive_mask)
        return self.output(self.intermediate(attended), attended)


class BertEncoder(nn.Module):
    def __init__(self, layers: int, hidden_dropout: float) -> None:
        super().__init__()
        self.layer = nn.ModuleList([BertLayer(hidden_dropout) for _ in range(layers)])

    def forward(self, x: torch.Tensor, additive_mask: torch.Tensor) -> torch.Tensor:
        for layer in self.layer:
            x = layer(x, additive_mask)
        return x


class BertImgModel(nn.Module):
    """No embeddings, no positional encoding: views are told apart only by the mask."""

    def __init__(self, layers: int, hidden_dropout: float) -> None:
        super().__init__()
        self.encoder = BertEncoder(layers, hidden_dropout)

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        additive = (1.0 - mask.to(x.dtype)) * -10000.0
        return self.encoder(x, additive)


class WaypointBert(nn.Module):
    def __init__(self, layers: int = LAYERS, hidden_dropout: float = 0.3) -> None:
        super().__init__()
        self.bert = BertImgModel(layers, hidden_dropout)
        self.dropout = nn.Dropout(hidden_dropout)

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return self.dropout(self.bert(x, mask))


class BinaryDistPredictorTRM(nn.Module):
    """The CWP head: per-view features -> heatmap logits [B, 120, 12] (see module doc)."""

    mask: torch.Tensor  # a registered buffer

    def __init__(self, variant: str = "rgbd") -> None:
        super().__init__()
        if variant not in VARIANTS:
            raise ValueError(f"BinaryDistPredictorTRM variant {variant!r}: use one of {VARIANTS}")
        self.variant = variant
        self.num_angles, self.num_imgs, self.n_classes = NUM_ANGLES, NUM_IMGS, NUM_CLASSES
        self.HEATMAP_OFFSET = HEATMAP_OFFSET
        if variant == "rgbd":
            self.visual_fc_rgb = nn.Sequential(
                nn.Flatten(), nn.Linear(math.prod(RGB_FEATURE_SHAPE), HIDDEN), nn.ReLU(True)
            )
        self.visual_fc_depth = nn.Sequential(
            nn.Flatten(), nn.Linear(math.prod(DEPTH_FEATURE_SHAPE), HIDDEN), nn.ReLU(True)
        )
        self.visual_merge = nn.Sequential(nn.Linear(HIDDEN * 2, HIDDEN), nn.ReLU(True))
        self.waypoint_TRM = WaypointBert()  # noqa: N815 (original name)
        if variant == "depth":
            self.mergefeats_LayerNorm = nn.LayerNorm(HIDDEN, eps=LAYER_NORM_EPS)  # noqa: N815
        self.vis_classifier = nn.Sequential(
            nn.Linear(HIDDEN, HIDDEN),
            nn.ReLU(),
            nn.Linear(HIDDEN, NUM_CLASSES * NUM_ANGLES // NUM_IMGS),
        )
        self.register_buffer("mask", attention_mask(), persistent=False)

    def forward(self, rgb_feats: torch.Tensor | None, depth_feats: torch.Tensor) -> torch.Tensor:
        """``rgb_feats`` [B*12, 2048, 7, 7] (ignored by the depth variant), ``depth_feats``
        [B*12, 128, 4, 4], views clockwise; returns logits [B, 120, 12]."""
        bsi = depth_feats.shape[0] // self.num_imgs
        depth_x = self.visual_fc_depth(depth_feats).reshape(bsi, self.num_imgs, -1)
        if self.variant == "rgbd":
            if rgb_feats is None:
                raise ValueError("the RGB-D CWP needs rgb_feats [B*12, 2048, 7, 7]")
            rgb_x = self.visual_fc_rgb(rgb_feats).reshape(bsi, self.num_imgs, -1)
            vis_x = self.visual_merge(torch.cat((rgb_x, depth_x), dim=-1))
        else:
            vis_x = depth_x
        mask = self.mask.repeat(bsi, 1, 1, 1)
        logits = self.vis_classifier(self.waypoint_TRM(vis_x, mask))
        logits = logits.reshape(bsi, self.num_angles, self.n_classes)
        # Each view's 10 angle rows start 15 degrees left of its centre: roll so row 0 is the
        # heading.
        off = self.HEATMAP_OFFSET
        return torch.cat((logits[:, off:, :], logits[:, :off, :]), dim=1)
