"""The CWP (BinaryDistPredictor_TRM + trunks): names, shapes, strict loading, decoding.

No published weights exist here, so the checks are on the architecture: a state dict with the
original key names and shapes (written out below from Discrete-Continuous-VLN's TRM_net.py,
waypoint_bert.py and pytorch_transformers' BERT, and ETPNav's depth-only variant) must load
strictly, and anything else must be refused by name. Large modules are built on the meta
device, so no 77 M-parameter layer is allocated.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from himemvln.errors import CheckpointError
from himemvln.perception.synthetic import demo_scene, render_panorama
from himemvln.perception.waypoints.cwp import CWPWaypointPredictor, load_strict
from himemvln.perception.waypoints.resnets import (
    DDPPODepthEncoder,
    ResNet50Trunk,
    ddppo_visual_encoder_weights,
)
from himemvln.perception.waypoints.trm import BinaryDistPredictorTRM, attention_mask


def original_cwp_shapes(variant: str) -> dict[str, tuple[int, ...]]:
    """Key -> shape of the published ``['predictor']['state_dict']``."""
    shapes: dict[str, tuple[int, ...]] = {}
    if variant == "rgbd":
        shapes |= {"visual_fc_rgb.1.weight": (768, 2048 * 7 * 7), "visual_fc_rgb.1.bias": (768,)}
    shapes |= {
        "visual_fc_depth.1.weight": (768, 128 * 4 * 4),
        "visual_fc_depth.1.bias": (768,),
        "visual_merge.0.weight": (768, 1536),
        "visual_merge.0.bias": (768,),
    }
    for i in range(2):
        p = f"waypoint_TRM.bert.encoder.layer.{i}."
        for name in ("query", "key", "value"):
            shapes[p + f"attention.self.{name}.weight"] = (768, 768)
            shapes[p + f"attention.self.{name}.bias"] = (768,)
        shapes[p + "attention.output.dense.weight"] = (768, 768)
        shapes[p + "attention.output.dense.bias"] = (768,)
        shapes[p + "attention.output.LayerNorm.weight"] = (768,)
        shapes[p + "attention.output.LayerNorm.bias"] = (768,)
        shapes[p + "intermediate.dense.weight"] = (3072, 768)
        shapes[p + "intermediate.dense.bias"] = (3072,)
        shapes[p + "output.dense.weight"] = (768, 3072)
        shapes[p + "output.dense.bias"] = (768,)
        shapes[p + "output.LayerNorm.weight"] = (768,)
        shapes[p + "output.LayerNorm.bias"] = (768,)
    if variant == "depth":
        shapes |= {"mergefeats_LayerNorm.weight": (768,), "mergefeats_LayerNorm.bias": (768,)}
    shapes |= {
        "vis_classifier.0.weight": (768, 768),
        "vis_classifier.0.bias": (768,),
        "vis_classifier.2.weight": (120, 768),
        "vis_classifier.2.bias": (120,),
    }
    return shapes


def _state(shapes: dict[str, tuple[int, ...]], device: str = "cpu") -> dict[str, torch.Tensor]:
    gen = torch.Generator().manual_seed(0)
    if device == "meta":
        return {k: torch.empty(s, device="meta") for k, s in shapes.items()}
    return {k: torch.randn(s, generator=gen) * 0.02 for k, s in shapes.items()}


@pytest.mark.parametrize("variant", ["rgbd", "depth"])
def test_head_has_the_original_keys_and_shapes(variant: str) -> None:
    with torch.device("meta"):
        head = BinaryDistPredictorTRM(variant)
    got = {k: tuple(v.shape) for k, v in head.state_dict().items()}
    assert got == original_cwp_shapes(variant)
    load_strict(head, _state(original_cwp_shapes(variant), "meta"), "constructed")


def test_published_layout_loads_and_predicts(tmp_path) -> None:
    state = _state(original_cwp_shapes("depth"))
    path = tmp_path / "check_cwp_bestdist_hfov90"
    torch.save({"predictor": {"state_dict": state, "epoch": 7}}, path)
    cwp = CWPWaypointPredictor(path, require_weights=False)  # trunk weights are absent here
    assert cwp.variant == "depth"
    loaded = cwp.head.state_dict()["vis_classifier.2.weight"]
    assert torch.equal(loaded, state["vis_classifier.2.weight"])
    pano = render_panorama(demo_scene(), (0.0, 0.0), 0.0, depth_size=64, rgb_size=16)
    wps = cwp.predict(pano)
    assert 1 <= len(wps) <= 5
    for w in wps:
        assert 0.0 <= w.angle < 2 * math.pi
        assert w.distance in {0.25 * (j + 1) for j in range(12)}
        assert math.isclose(math.degrees(w.angle) % 3.0, 0.0, abs_tol=1e-6) or math.isclose(
            math.degrees(w.angle) % 3.0, 3.0, abs_tol=1e-6
        )
    assert [w.score for w in wps] == sorted((w.score for w in wps), reverse=True)


def test_mismatched_checkpoint_is_refused_by_name(tmp_path) -> None:
    state = _state(original_cwp_shapes("depth"))
    state.pop("vis_classifier.0.bias")
    state["vis_classifier.3.weight"] = torch.zeros(1)
    path = tmp_path / "bad.pth"
    torch.save({"predictor": {"state_dict": state}}, path)
    with pytest.raises(CheckpointError) as err:
        CWPWaypointPredictor(path, require_weights=False)
    assert "missing keys (1): vis_classifier.0.bias" in str(err.value)
    assert "unexpected keys (1): vis_classifier.3.weight" in str(err.value)


def test_wrong_shape_and_layout_are_refused(tmp_path) -> None:
    with torch.device("meta"):
        head = BinaryDistPredictorTRM("depth")
    shapes = original_cwp_shapes("depth") | {"vis_classifier.2.weight": (12, 768)}
    with pytest.raises(CheckpointError, match=r"vis_classifier.2.weight: checkpoint \(12, 768\)"):
        load_strict(head, _state(shapes, "meta"), "x")
    path = tmp_path / "other.pth"
    torch.save({"model": 1}, path)
    with pytest.raises(CheckpointError, match="predictor"):
        CWPWaypointPredictor(path, require_weights=False)
    with pytest.raises(CheckpointError, match="not found"):
        CWPWaypointPredictor(tmp_path / "missing.pth")


def test_weights_are_required_by_default() -> None:
    with pytest.raises(CheckpointError, match="depth_checkpoint"):
        CWPWaypointPredictor()


def test_attention_is_restricted_to_neighbours() -> None:
    mask = attention_mask()[0, 0]
    assert mask.shape == (12, 12)
    assert mask.sum(dim=1).tolist() == [3] * 12
    assert mask[0].tolist() == [1, 1] + [0] * 9 + [1]
    assert torch.equal(mask, mask.T)


def test_heatmap_is_rolled_by_the_offset() -> None:
    head = BinaryDistPredictorTRM("depth")

    class Raw(torch.nn.Module):  # heatmap row r (before the roll) holds the value r
        def forward(self, x: torch.Tensor) -> torch.Tensor:
            rows = torch.arange(120, dtype=x.dtype).repeat_interleave(12).reshape(12, 120)
            return rows.expand(x.shape[0], 12, 120)

    head.vis_classifier = Raw()
    with torch.inference_mode():
        out = head.eval()(None, torch.zeros(12, 128, 4, 4))
    assert out.shape == (1, 120, 12)
    raw_rows = out[0, :, 0].tolist()
    assert raw_rows[0] == 5  # the heading is the centre row of view 0's ten
    assert raw_rows[1] == 6 and raw_rows[-1] == 4  # rows then run clockwise, wrapping
    assert (out[0, 7] == 12).all()


def test_ddppo_depth_encoder_names_and_output() -> None:
    enc = DDPPODepthEncoder()
    shapes = {k: tuple(v.shape) for k, v in enc.state_dict().items()}
    assert shapes["backbone.conv1.0.weight"] == (32, 1, 7, 7)
    assert shapes["backbone.layer1.0.convs.0.weight"] == (32, 32, 1, 1)
    assert shapes["backbone.layer1.0.downsample.0.weight"] == (128, 32, 1, 1)
    assert shapes["backbone.layer4.2.convs.7.weight"] == (1024,)
    assert shapes["compression.0.weight"] == (128, 1024, 3, 3)
    assert shapes["compression.1.weight"] == (128,)
    assert not any("running" in k for k in shapes)  # GroupNorm throughout
    with torch.inference_mode():
        out = enc.eval()(torch.rand(2, 1, 256, 256))
    assert out.shape == (2, 128, 4, 4)
    policy = {f"actor_critic.net.visual_encoder.{k}": v for k, v in enc.state_dict().items()}
    policy["actor_critic.net.state_encoder.rnn.weight_ih_l0"] = torch.zeros(3)
    renamed = ddppo_visual_encoder_weights(policy)
    assert set(renamed) == set(enc.state_dict())


def test_rgb_trunk_matches_torchvision_names_and_shape() -> None:
    with torch.device("meta"):
        trunk = ResNet50Trunk()
        out = trunk(torch.empty(1, 3, 224, 224))
    assert out.shape == (1, 2048, 7, 7)
    shapes = {k: tuple(v.shape) for k, v in trunk.state_dict().items()}
    assert len(shapes) == 318  # torchvision's resnet50 has 320: these plus fc.weight, fc.bias
    assert shapes["conv1.weight"] == (64, 3, 7, 7)
    assert shapes["layer1.0.downsample.0.weight"] == (256, 64, 1, 1)
    assert shapes["layer2.0.conv2.weight"] == (128, 128, 3, 3)  # stride on the 3x3 (v1.5)
    assert shapes["layer4.2.bn3.running_var"] == (2048,)
    assert np.prod(shapes["layer3.5.conv3.weight"]) == 1024 * 256
