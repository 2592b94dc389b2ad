"""Panorama payloads: encode them (robot side), decode and validate them (server side).

Two wire forms carry the 12 views of a step:

* one NPZ (``numpy.savez``) with ``rgb`` uint8 ``[12, H, W, 3]``, ``depth`` ``[12, H, W]``
  as uint16 millimetres or float32 metres, optionally ``semantic`` int32 ``[12, H, W]``
  instance ids (simulation only) and ``meta``, a 0-d string array holding the step's JSON
  metadata (:class:`~himemvln.serve.models.StepMeta`);
* 12 colour images (JPEG or PNG) and 12 depth images (single-channel 16-bit PNG, millimetres).

Nothing a client sends is ever unpickled: NPZ members are read with ``allow_pickle=False``, so
an object array is refused, and the archive's declared sizes are checked against a limit
before any member is inflated (a zip bomb is refused without being decompressed). Every
refusal is a :class:`PayloadError` naming the field, what was wrong and what is expected.

This module needs numpy and Pillow only: the robot-side client uses it too.
"""

from __future__ import annotations

import concurrent.futures as cf
import io
import json
import math
import os
import struct
import threading
import zipfile
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from himemvln.core import MAX_DEPTH, NUM_VIEWS, ObjectLabel, Panorama
from himemvln.errors import HiMemVLNError

NPZ_ARRAYS = ("rgb", "depth", "semantic", "meta")
MAX_META_CHARS = 8 * 1024 * 1024
_DEPTH_PNG_MODES = frozenset({"I;16", "I;16L", "I;16B", "I;16N", "I"})
_RGB_MODES = frozenset({"RGB", "RGBA", "L", "LA", "P"})


class PayloadError(HiMemVLNError, ValueError):
    """A step payload that cannot be used; ``field`` names the part that is wrong."""

    def __init__(self, message: str, *, field: str | None = None) -> None:
        super().__init__(message)
        self.field = field


@dataclass(frozen=True)
class CodecLimits:
    """What a payload may be. ``max_decoded_bytes`` bounds the inflated NPZ members."""

    min_side: int = 16
    max_side: int = 1024
    max_depth_m: float = 100.0
    max_decoded_bytes: int = 256 * 1024 * 1024
    max_labels: int = 100_000
    max_meta_chars: int = MAX_META_CHARS
    clip_depth_m: float = MAX_DEPTH  # the agent's depth range; farther readings are clipped


@dataclass(frozen=True, eq=False)
class RawPanorama:
    """Decoded but not yet validated arrays, and the metadata text if any came along."""

    rgb: np.ndarray
    depth: np.ndarray
    semantic: np.ndarray | None = None
    meta: str | None = None


# -- NPZ ----------------------------------------------------------------------------------------
_LOCAL_HEADER = struct.Struct("<4s2B4HL2L2H")  # a zip member's local header (30 bytes)
_POOL: cf.ThreadPoolExecutor | None = None
_POOL_LOCK = threading.Lock()


def _pool() -> cf.ThreadPoolExecutor:
    """Threads for inflating members and decoding images (zlib and Pillow release the GIL)."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is None:
            workers = min(8, os.cpu_count() or 2)
            _POOL = cf.ThreadPoolExecutor(workers, thread_name_prefix="himemvln-decode")
        return _POOL


def decode_npz(data: bytes, limits: CodecLimits | None = None) -> RawPanorama:
    """The arrays of an NPZ body; refuses unknown members, object arrays and zip bombs.

    Equivalent to ``numpy.load(..., allow_pickle=False)``, but each ``.npy`` header is parsed
    here and any dtype that holds objects is refused before a byte of data is read; stored
    members are viewed in place (no copy) and deflated ones inflated in parallel, each bounded
    by the size the archive declares.
    """
    limits = limits or CodecLimits()
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
    except (zipfile.BadZipFile, ValueError, OSError) as exc:
        raise PayloadError(
            f"the panorama is not an NPZ archive ({exc}); send numpy.savez output with arrays "
            "rgb and depth",
            field="panorama",
        ) from None
    members: dict[str, zipfile.ZipInfo] = {}
    total = 0
    for info in archive.infolist():
        stem = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
        if stem not in NPZ_ARRAYS:
            raise PayloadError(
                f"unknown array {stem!r} in the NPZ; allowed: {', '.join(NPZ_ARRAYS)}",
                field=stem,
            )
        if stem in members:
            raise PayloadError(f"array {stem!r} appears twice in the NPZ", field=stem)
        members[stem] = info
        total += info.file_size
    if total > limits.max_decoded_bytes:
        raise PayloadError(
            f"the NPZ inflates to {total:,} bytes, over the limit of "
            f"{limits.max_decoded_bytes:,}; send smaller images",
            field="panorama",
        )
    for required in ("rgb", "depth"):
        if required not in members:
            raise PayloadError(f"the NPZ has no {required!r} array", field=required)
    view = memoryview(data)
    names = list(members)
    deflated = sum(members[n].compress_type != zipfile.ZIP_STORED for n in names) > 1
    read = lambda n: _read_member(view, n, members[n])  # noqa: E731
    arrays = dict(
        zip(names, _pool().map(read, names) if deflated else map(read, names), strict=True)
    )
    return RawPanorama(
        rgb=arrays["rgb"],
        depth=arrays["depth"],
        semantic=arrays.get("semantic"),
        meta=_meta_text(arrays["meta"], limits.max_meta_chars) if "meta" in arrays else None,
    )


def _read_member(data: memoryview, name: str, info: zipfile.ZipInfo) -> np.ndarray:
    start = info.header_offset
    header = data[start : start + _LOCAL_HEADER.size]
    if len(header) < _LOCAL_HEADER.size or bytes(header[:4]) != b"PK\x03\x04":
        raise PayloadError(f"array {name!r}: corrupt zip entry", field=name)
    fields = _LOCAL_HEADER.unpack(header)
    start += _LOCAL_HEADER.size + fields[-2] + fields[-1]  # + name + extra field
    raw = data[start : start + info.compress_size]
    if len(raw) != info.compress_size:
        raise PayloadError(f"array {name!r}: the archive is truncated", field=name)
    if info.compress_type == zipfile.ZIP_STORED:
        body: bytes | memoryview = raw
    elif info.compress_type == zipfile.ZIP_DEFLATED:
        try:
            inflater = zlib.decompressobj(-15)
            body = inflater.decompress(raw, info.file_size + 1)  # never more than declared
        except zlib.error as exc:
            raise PayloadError(f"array {name!r} is corrupt ({exc})", field=name) from None
    else:
        raise PayloadError(
            f"array {name!r}: zip compression method {info.compress_type} is not supported; "
            "use numpy.savez or numpy.savez_compressed",
            field=name,
        )
    if len(body) != info.file_size:
        raise PayloadError(
            f"array {name!r}: {len(body):,} bytes where the archive declares {info.file_size:,}",
            field=name,
        )
    return _parse_npy(body, name)


def _parse_npy(buf: bytes | memoryview, name: str) -> np.ndarray:
    """A ``.npy`` member as an array; refuses object dtypes (no pickle is ever read)."""
    fmt = np.lib.format
    head = io.BytesIO(bytes(buf[:16384]))
    try:
        version = fmt.read_magic(head)
        if version == (1, 0):
            shape, fortran, dtype = fmt.read_array_header_1_0(head)
        elif version == (2, 0):
            shape, fortran, dtype = fmt.read_array_header_2_0(head)
        else:
            raise ValueError(f".npy format version {version} is not supported")
    except (ValueError, EOFError, SyntaxError) as exc:
        raise PayloadError(
            f"array {name!r} is not a readable .npy array ({exc})", field=name
        ) from None
    if dtype.hasobject:
        raise PayloadError(
            f"array {name!r} holds Python objects; only plain numeric arrays are accepted "
            "(the server never unpickles)",
            field=name,
        )
    offset = head.tell()
    count = math.prod(shape)
    if len(buf) - offset != count * dtype.itemsize:
        raise PayloadError(
            f"array {name!r}: {len(buf) - offset:,} data bytes for shape {shape} of "
            f"{dtype} (which needs {count * dtype.itemsize:,})",
            field=name,
        )
    array = np.frombuffer(buf, dtype=dtype, count=count, offset=offset)
    array = array.reshape(shape[::-1]).T if fortran else array.reshape(shape)
    if not dtype.isnative:
        array = array.astype(dtype.newbyteorder("="))
    return array


def _meta_text(array: np.ndarray, max_chars: int = MAX_META_CHARS) -> str:
    if array.dtype.kind == "U" and array.size == 1:
        text = str(array.reshape(()).item())
    elif array.dtype == np.uint8 and array.ndim == 1:
        try:
            text = array.tobytes().decode("utf-8")
        except UnicodeDecodeError:
            raise PayloadError("array 'meta' is not UTF-8 JSON text", field="meta") from None
    else:
        raise PayloadError(
            f"array 'meta' must be a 0-d string array of JSON (numpy.array(json_text)), got "
            f"dtype {array.dtype} shape {array.shape}",
            field="meta",
        )
    if len(text) > max_chars:
        raise PayloadError(
            f"meta is {len(text):,} characters, over the server's {max_chars:,}", field="meta"
        )
    return text


def encode_npz(
    rgb: np.ndarray,
    depth: np.ndarray,
    *,
    semantic: np.ndarray | None = None,
    meta: Mapping[str, Any] | str | None = None,
    compress: bool = False,
) -> bytes:
    """The NPZ body of a step (``compress`` trades client CPU for bytes on a slow link)."""
    # Any: numpy's stub types savez's **kwds as its allow_pickle flag as well as arrays
    arrays: dict[str, Any] = {
        "rgb": np.ascontiguousarray(rgb),
        "depth": np.ascontiguousarray(depth),
    }
    if semantic is not None:
        arrays["semantic"] = np.ascontiguousarray(semantic)
    if meta is not None:
        arrays["meta"] = np.array(meta if isinstance(meta, str) else json.dumps(meta))
    buf = io.BytesIO()
    if compress:
        np.savez_compressed(buf, **arrays)
    else:
        np.savez(buf, **arrays)
    return buf.getvalue()


# -- images -------------------------------------------------------------------------------------
def _open_image(data: bytes, field: str, formats: frozenset[str], limits: CodecLimits) -> Any:
    from PIL import Image, UnidentifiedImageError

    try:
        image = Image.open(io.BytesIO(data))
        fmt = image.format
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError) as exc:
        raise PayloadError(f"{field}: not a readable image ({exc})", field=field) from None
    if fmt not in formats:
        raise PayloadError(
            f"{field}: {fmt} images are not accepted; send {' or '.join(sorted(formats))}",
            field=field,
        )
    width, height = image.size
    _check_side(field, height, width, limits)
    try:
        image.load()
    except (OSError, ValueError, SyntaxError, EOFError, Image.DecompressionBombError) as exc:
        raise PayloadError(f"{field}: corrupt {fmt} data ({exc})", field=field) from None
    return image


def _check_side(field: str, height: int, width: int, limits: CodecLimits) -> None:
    if not (
        limits.min_side <= height <= limits.max_side and limits.min_side <= width <= limits.max_side
    ):
        raise PayloadError(
            f"{field}: {width}x{height} pixels; each side must be {limits.min_side}-"
            f"{limits.max_side}",
            field=field,
        )


def decode_rgb_image(data: bytes, view: int, limits: CodecLimits | None = None) -> np.ndarray:
    """One colour view (JPEG or PNG) as uint8 [H, W, 3]."""
    limits = limits or CodecLimits()
    field = f"rgb[{view}]"
    image = _open_image(data, field, frozenset({"JPEG", "PNG"}), limits)
    if image.mode not in _RGB_MODES:
        raise PayloadError(
            f"{field}: a {image.mode} image; colour views must be 8-bit RGB (or grey)", field=field
        )
    return np.asarray(image.convert("RGB"), dtype=np.uint8)


def decode_depth_png(data: bytes, view: int, limits: CodecLimits | None = None) -> np.ndarray:
    """One depth view (single-channel 16-bit PNG, millimetres) as uint16 [H, W]."""
    limits = limits or CodecLimits()
    field = f"depth[{view}]"
    image = _open_image(data, field, frozenset({"PNG"}), limits)
    if image.mode not in _DEPTH_PNG_MODES:
        raise PayloadError(
            f"{field}: a {image.mode} PNG; depth must be a single-channel 16-bit PNG in "
            "millimetres",
            field=field,
        )
    array = np.asarray(image)
    if array.dtype != np.uint16:
        if array.size and (array.min() < 0 or array.max() > 65535):
            raise PayloadError(f"{field}: values outside 0-65535 mm", field=field)
        array = array.astype(np.uint16)
    return array


def decode_view_images(
    rgb: Sequence[bytes], depth: Sequence[bytes], limits: CodecLimits | None = None
) -> RawPanorama:
    """12 colour images and 12 depth PNGs, in view order, as stacked arrays."""
    limits = limits or CodecLimits()
    for name, files in (("rgb", rgb), ("depth", depth)):
        if len(files) != NUM_VIEWS:
            raise PayloadError(
                f"{name}: {len(files)} images; expected {NUM_VIEWS} (view k looks "
                "heading + k*30 degrees, counter-clockwise)",
                field=name,
            )
    pool = _pool()
    colour_jobs = [pool.submit(decode_rgb_image, b, k, limits) for k, b in enumerate(rgb)]
    depth_jobs = [pool.submit(decode_depth_png, b, k, limits) for k, b in enumerate(depth)]
    colour = [job.result() for job in colour_jobs]  # the first bad view raises, in view order
    ranges = [job.result() for job in depth_jobs]
    return RawPanorama(_stack("rgb", colour), _stack("depth", ranges))


def _stack(name: str, views: list[np.ndarray]) -> np.ndarray:
    shapes = {v.shape for v in views}
    if len(shapes) > 1:
        raise PayloadError(
            f"{name}: views differ in size ({', '.join(sorted(map(str, shapes)))}); all 12 "
            "must have the same size",
            field=name,
        )
    return np.stack(views)


def encode_rgb_image(image: np.ndarray, fmt: str = "JPEG", quality: int = 90) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    options = {"quality": quality} if fmt.upper() in ("JPEG", "JPG") else {}
    Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8)).save(buf, format=fmt, **options)
    return buf.getvalue()


def depth_to_millimetres(depth: np.ndarray) -> np.ndarray:
    """Float metres -> uint16 millimetres (non-finite and negative readings become 0)."""
    metres = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0)
    return np.clip(np.rint(metres * 1000.0), 0, 65535).astype(np.uint16)


def encode_depth_png(depth: np.ndarray) -> bytes:
    """A depth view as a 16-bit PNG in millimetres (uint16 passes through, floats are metres)."""
    from PIL import Image

    mm = depth if depth.dtype == np.uint16 else depth_to_millimetres(depth)
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(mm)).save(buf, format="PNG")
    return buf.getvalue()


# -- validation ---------------------------------------------------------------------------------
def build_panorama(
    raw: RawPanorama,
    labels: Mapping[int, ObjectLabel] | None = None,
    limits: CodecLimits | None = None,
) -> Panorama:
    """Validate shapes, dtypes, sizes and depth range; the agent's :class:`Panorama`."""
    limits = limits or CodecLimits()
    rgb = _check_rgb(raw.rgb, limits)
    depth = _check_depth(raw.depth, limits)
    semantic = None
    if raw.semantic is not None:
        semantic = _check_semantic(raw.semantic, depth.shape)
    labels = dict(labels or {})
    if labels and semantic is None:
        raise PayloadError("labels came without a 'semantic' array", field="labels")
    if len(labels) > limits.max_labels:
        raise PayloadError(f"{len(labels):,} labels, over {limits.max_labels:,}", field="labels")
    return Panorama(
        rgb=rgb, depth=depth, semantic=semantic, labels=labels, max_depth=limits.clip_depth_m
    )


def _views_shape(name: str, array: np.ndarray, ndim: int, expected: str) -> None:
    if not isinstance(array, np.ndarray) or array.ndim != ndim or array.shape[0] != NUM_VIEWS:
        shape = getattr(array, "shape", None)
        raise PayloadError(f"{name}: shape {shape}; expected {expected}", field=name)


def _check_rgb(rgb: np.ndarray, limits: CodecLimits) -> np.ndarray:
    _views_shape("rgb", rgb, 4, "[12, H, W, 3] (12 views)")
    if rgb.shape[3] != 3:
        raise PayloadError(f"rgb: {rgb.shape[3]} channels; expected 3 (RGB)", field="rgb")
    if rgb.dtype != np.uint8:
        raise PayloadError(f"rgb: dtype {rgb.dtype}; expected uint8 (0-255)", field="rgb")
    _check_side("rgb", rgb.shape[1], rgb.shape[2], limits)
    return np.array(rgb, order="C")  # a writable copy (an NPZ member is a read-only view)


def _check_depth(depth: np.ndarray, limits: CodecLimits) -> np.ndarray:
    _views_shape("depth", depth, 3, "[12, H, W] (12 views)")
    _check_side("depth", depth.shape[1], depth.shape[2], limits)
    if depth.dtype == np.uint16:
        metres = depth.astype(np.float32) * np.float32(0.001)
    elif depth.dtype == np.float32:
        # min and max propagate NaN and show infinities: two passes, no temporary array.
        low, high = float(depth.min()), float(depth.max())
        if not (math.isfinite(low) and math.isfinite(high)):
            raise PayloadError(
                "depth: NaN or infinite readings; use 0 for 'no reading'", field="depth"
            )
        if low < 0:
            raise PayloadError(
                f"depth: negative reading {low:.3f} m; depth is >= 0 (0 = none)", field="depth"
            )
        if high > limits.max_depth_m:
            raise PayloadError(
                f"depth: reading {high:.1f} m is over {limits.max_depth_m:g} m; float depth is "
                "metres (send millimetres as uint16)",
                field="depth",
            )
        metres = depth
    else:
        raise PayloadError(
            f"depth: dtype {depth.dtype}; expected uint16 millimetres or float32 metres",
            field="depth",
        )
    return np.ascontiguousarray(np.minimum(metres, np.float32(limits.clip_depth_m)))


def _check_semantic(semantic: np.ndarray, depth_shape: tuple[int, ...]) -> np.ndarray:
    _views_shape("semantic", semantic, 3, "[12, H, W] (12 views)")
    if semantic.dtype != np.int32:
        raise PayloadError(
            f"semantic: dtype {semantic.dtype}; expected int32 instance ids", field="semantic"
        )
    if semantic.shape != depth_shape:
        raise PayloadError(
            f"semantic: shape {semantic.shape}; it must match the depth's {depth_shape}",
            field="semantic",
        )
    return np.array(semantic, order="C")


def labels_to_json(labels: Mapping[int, ObjectLabel]) -> dict[str, dict[str, Any]]:
    return {
        str(int(k)): {"category": v.category, "room": v.room, "instance": v.instance}
        for k, v in labels.items()
    }
