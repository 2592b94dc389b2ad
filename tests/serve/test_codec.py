"""Payload decoding and validation, without a server."""

from __future__ import annotations

import io
import zipfile

import numpy as np
import pytest

from himemvln.core import ObjectLabel, Panorama
from himemvln.serve.codec import (
    CodecLimits,
    PayloadError,
    RawPanorama,
    build_panorama,
    decode_depth_png,
    decode_npz,
    decode_rgb_image,
    decode_view_images,
    depth_to_millimetres,
    encode_depth_png,
    encode_npz,
    encode_rgb_image,
)


def test_npz_round_trip_is_exact_for_float_depth(panorama: Panorama) -> None:
    body = encode_npz(panorama.rgb, panorama.depth, semantic=panorama.semantic, meta={"step": 2})
    raw = decode_npz(body)
    assert raw.meta is not None and '"step": 2' in raw.meta
    labels = {1: ObjectLabel("floor", "kitchen")}
    pano = build_panorama(raw, labels)
    np.testing.assert_array_equal(pano.rgb, panorama.rgb)
    np.testing.assert_array_equal(pano.depth, panorama.depth)
    np.testing.assert_array_equal(pano.semantic, panorama.semantic)
    assert pano.labels == labels
    pano.rgb[0, 0, 0] = 7  # writable: a copy, not a view of the request body


@pytest.mark.parametrize("compress", [False, True])
def test_uint16_millimetres_become_metres(panorama: Panorama, compress: bool) -> None:
    mm = depth_to_millimetres(panorama.depth)
    pano = build_panorama(decode_npz(encode_npz(panorama.rgb, mm, compress=compress)))
    assert pano.depth.dtype == np.float32
    np.testing.assert_allclose(pano.depth, panorama.depth, atol=5.1e-4)


def test_far_depth_is_clipped_to_the_agent_range(panorama: Panorama) -> None:
    far = np.full_like(panorama.depth, 30.0)
    pano = build_panorama(RawPanorama(panorama.rgb, far))
    assert float(pano.depth.max()) == pytest.approx(10.0)


def test_object_arrays_are_never_unpickled(panorama: Panorama) -> None:
    buf = io.BytesIO()
    np.savez(buf, rgb=panorama.rgb, depth=panorama.depth, semantic=np.array([object()]))
    with pytest.raises(PayloadError, match="Python objects") as exc:
        decode_npz(buf.getvalue())
    assert exc.value.field == "semantic"


def test_zip_bomb_refused_before_inflating() -> None:
    buf = io.BytesIO()
    np.savez_compressed(
        buf, rgb=np.zeros((12, 512, 512, 3), np.uint8), depth=np.zeros((12, 512, 512), np.float32)
    )
    assert len(buf.getvalue()) < 200_000  # tiny on the wire, ~22 MB inflated
    with pytest.raises(PayloadError, match="inflates to"):
        decode_npz(buf.getvalue(), CodecLimits(max_decoded_bytes=1_000_000))


def test_a_truncated_upload_is_refused(panorama: Panorama) -> None:
    body = encode_npz(panorama.rgb, panorama.depth)
    with pytest.raises(PayloadError, match="not an NPZ"):
        decode_npz(body[: len(body) // 2])


def test_a_member_whose_bytes_do_not_match_its_header_is_refused(panorama: Panorama) -> None:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("rgb.npy", _npy(panorama.rgb))
        zf.writestr("depth.npy", _npy(panorama.depth)[:-64])  # 16 depth values short
    with pytest.raises(PayloadError, match="data bytes for shape"):
        decode_npz(buf.getvalue())


def _npy(array: np.ndarray) -> bytes:
    out = io.BytesIO()
    np.save(out, array)
    return out.getvalue()


@pytest.mark.parametrize(
    ("rgb", "depth", "words"),
    [
        (np.zeros((12, 32, 32), np.uint8), np.zeros((12, 32, 32), np.float32), "rgb: shape"),
        (np.zeros((12, 32, 32, 4), np.uint8), np.zeros((12, 32, 32), np.float32), "channels"),
        (np.zeros((12, 32, 2000, 3), np.uint8), np.zeros((12, 32, 32), np.float32), "16-1024"),
        (np.zeros((12, 32, 32, 3), np.uint8), np.zeros((12, 32, 32), np.float64), "float32"),
        (np.zeros((12, 32, 32, 3), np.uint8), np.full((12, 32, 32), np.inf, np.float32), "NaN"),
    ],
)
def test_bad_arrays(rgb: np.ndarray, depth: np.ndarray, words: str) -> None:
    with pytest.raises(PayloadError, match=words):
        build_panorama(RawPanorama(rgb, depth))


def test_semantic_must_be_int32_like_the_depth(panorama: Panorama) -> None:
    with pytest.raises(PayloadError, match="int32"):
        build_panorama(
            RawPanorama(panorama.rgb, panorama.depth, panorama.semantic.astype(np.int64))
        )


def test_images_round_trip(panorama: Panorama) -> None:
    rgb = [encode_rgb_image(v, "PNG") for v in panorama.rgb]
    depth = [encode_depth_png(v) for v in panorama.depth]
    pano = build_panorama(decode_view_images(rgb, depth))
    np.testing.assert_array_equal(pano.rgb, panorama.rgb)  # PNG is lossless
    np.testing.assert_allclose(pano.depth, panorama.depth, atol=5.1e-4)
    jpeg = decode_rgb_image(encode_rgb_image(panorama.rgb[0], "JPEG", 95), 0)
    assert jpeg.shape == panorama.rgb[0].shape
    assert np.abs(jpeg.astype(int) - panorama.rgb[0]).mean() < 8


def test_bad_images(panorama: Panorama) -> None:
    png = encode_rgb_image(panorama.rgb[0], "PNG")
    with pytest.raises(PayloadError, match="not a readable image"):
        decode_rgb_image(b"GIF89a but not really", 4)
    with pytest.raises(PayloadError, match=r"rgb\[2\]: corrupt PNG"):
        decode_rgb_image(png[: len(png) // 2], 2)
    gif = io.BytesIO()
    from PIL import Image

    Image.fromarray(panorama.rgb[0]).save(gif, format="GIF")
    with pytest.raises(PayloadError, match="GIF images are not accepted"):
        decode_rgb_image(gif.getvalue(), 0)
    with pytest.raises(PayloadError, match="16-bit PNG"):
        decode_depth_png(png, 1)  # an RGB PNG is no depth image
    with pytest.raises(PayloadError, match="JPEG images are not accepted"):
        decode_depth_png(encode_rgb_image(panorama.rgb[0], "JPEG"), 1)
    sizes = [encode_rgb_image(v if k else v[:32, :32]) for k, v in enumerate(panorama.rgb)]
    depth = [encode_depth_png(v) for v in panorama.depth]
    with pytest.raises(PayloadError, match="differ in size"):
        decode_view_images(sizes, depth)


def test_depth_to_millimetres_drops_non_finite() -> None:
    mm = depth_to_millimetres(np.array([0.0, 1.2344, np.nan, -1.0, np.inf, 70.0], np.float32))
    assert mm.tolist() == [0, 1234, 0, 0, 0, 65535]
