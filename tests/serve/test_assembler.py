"""The panorama assembler against a world whose views are known exactly.

The camera stands at the centre of a cylindrical room of radius R: a ray at angle a from the
optical axis has z-depth R cos(a), whatever its elevation, and the wall's colour encodes the
ray's world azimuth. So a view the assembler renders can be compared with the ideal 90-degree
view at its yaw, pixel by pixel.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from himemvln.serve.assembler import (
    D435I_COLOR_HFOV_DEG,
    Intrinsics,
    MissingViewsError,
    PanoramaAssembler,
)

R = 3.0


def _frame(yaw: float, w: int = 320, h: int = 240, hfov: float = D435I_COLOR_HFOV_DEG):
    k = Intrinsics.from_hfov(w, h, hfov)
    x = (np.arange(w) + 0.5 - k.cx) / k.fx
    depth_mm = np.broadcast_to(R / np.sqrt(1 + x**2) * 1000.0, (h, w)).astype(np.uint16)
    azimuth = (yaw - np.arctan(x)) % (2 * math.pi)  # columns to the right look clockwise
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[..., 0] = np.round(azimuth / (2 * math.pi) * 255).astype(np.uint8)[None, :]
    rgb[..., 1] = 200
    return rgb, depth_mm


def _sweep(assembler: PanoramaAssembler, heading: float, skip=(), jitter=0.0, **kw) -> None:
    assembler.reset(heading)
    for k in range(12):
        if k in skip:
            continue
        yaw = heading + k * math.pi / 6 + jitter * (-1) ** k
        rgb, depth = _frame(yaw, **kw)
        assert assembler.add(rgb, depth, yaw) == k


def _ideal(size: int, view_yaw: float) -> tuple[np.ndarray, np.ndarray]:
    x = (np.arange(size) + 0.5 - size / 2) / (size / 2)  # 90 degrees: f = size / 2
    return R / np.sqrt(1 + x**2), np.degrees((view_yaw - np.arctan(x)) % (2 * math.pi))


def test_a_full_sweep_gives_the_ideal_views() -> None:
    heading = 0.4
    asm = PanoramaAssembler(rgb_size=64, depth_size=64)
    _sweep(asm, heading, jitter=math.radians(3))
    out = asm.assemble(strict=True)
    assert out.missing == () and min(out.coverage) == 1.0 and out.heading == heading
    pano = out.panorama
    assert pano.rgb.shape == (12, 64, 64, 3) and pano.depth.shape == (12, 64, 64)
    for k in range(12):
        depth, azimuth = _ideal(64, heading + k * math.pi / 6)
        np.testing.assert_allclose(pano.depth[k, 32], depth, atol=0.02)
        got = pano.rgb[k, 32, :, 0] / 255 * 360
        error = np.abs((got - azimuth + 180) % 360 - 180)
        seam = np.minimum(azimuth, 360 - azimuth) < 4  # area-averaging blends 359 and 0 there
        assert error[~seam].max() < 3.0, (k, error.max())  # view k looks heading + k * 30 deg, CCW
    # A 69 x 52 degree camera cannot fill the top and bottom rows of a 90-degree view.
    assert (pano.depth[:, 0] == 0).all() and (pano.depth[:, 32] > 0).all()


def test_one_lost_frame_is_rebuilt_from_its_neighbours() -> None:
    asm = PanoramaAssembler(rgb_size=64, depth_size=64)
    _sweep(asm, 0.0, skip=(5,))
    out = asm.assemble(strict=True)
    depth, _ = _ideal(64, 5 * math.pi / 6)
    np.testing.assert_allclose(out.panorama.depth[5, 32], depth, atol=0.03)


def test_missing_views_are_named_with_the_yaws_to_capture() -> None:
    asm = PanoramaAssembler(rgb_size=64, depth_size=64)
    _sweep(asm, 0.0, skip=(2, 3, 4))
    assert asm.missing_views() == (1, 2, 3, 4, 5)
    assert [round(math.degrees(y)) for y in asm.capture_yaws()] == [30, 60, 90, 120, 150]
    with pytest.raises(MissingViewsError, match="view 3 \\(yaw 90 deg") as exc:
        asm.assemble(strict=True)
    assert exc.value.views == (1, 2, 3, 4, 5)
    loose = asm.assemble()
    assert loose.missing == (1, 2, 3, 4, 5)
    assert (loose.panorama.depth[3][:, 32] == 0).all()  # nothing seen there: no reading


def test_small_gaps_are_interpolated() -> None:
    # A 26-degree camera every 30 degrees leaves 4-degree gaps between frames.
    narrow = {"rgb_hfov_deg": 26.0, "depth_hfov_deg": 26.0, "rgb_size": 64, "depth_size": 64}
    asm = PanoramaAssembler(max_gap_deg=6.0, **narrow)
    _sweep(asm, 0.0, hfov=26.0, w=120, h=120)
    assert max(asm.coverage()) < 0.95
    out = asm.assemble(strict=True)
    assert out.interpolated == tuple(range(12)) and min(out.coverage) == 1.0
    assert (out.panorama.depth[:, 32] > 0).all()
    strict = PanoramaAssembler(max_gap_deg=1.0, min_coverage=0.95, **narrow)
    _sweep(strict, 0.0, hfov=26.0, w=120, h=120)
    assert strict.missing_views() == tuple(range(12))


def test_the_nearest_frame_of_a_bin_is_kept() -> None:
    asm = PanoramaAssembler(rgb_size=32, depth_size=32)
    asm.reset(0.0)
    far, near = math.radians(12), math.radians(1)
    asm.add(*_frame(far), far)
    asm.add(*_frame(near), near)
    asm.add(*_frame(math.radians(10)), math.radians(10))
    assert asm.bin_of(near) == (0, pytest.approx(near))
    assert asm._rgb[0].yaw == pytest.approx(near)


def test_bad_frames() -> None:
    asm = PanoramaAssembler()
    with pytest.raises(ValueError, match="uint8"):
        asm.add(np.zeros((4, 4, 3), np.float32), np.zeros((4, 4), np.uint16), 0.0)
    with pytest.raises(ValueError, match="uint16 millimetres or float"):
        asm.add(np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4), np.int32), 0.0)
