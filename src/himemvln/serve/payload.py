"""A step request's body -> the validated :class:`Panorama` and its :class:`StepMeta`.

The body arrives whole (the guard read it); everything here runs in a worker thread, off the
event loop: the strict multipart reader, NPZ or image decoding, every shape/dtype/range check
and the metadata JSON. ``decode_step_body`` is the one entry point (the server and
``himemvln bench serve`` both call it).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pydantic import ValidationError

from himemvln.core import ObjectLabel, Panorama
from himemvln.serve.codec import (
    CodecLimits,
    PayloadError,
    RawPanorama,
    build_panorama,
    decode_npz,
    decode_view_images,
)
from himemvln.serve.guard import NPZ_TYPES
from himemvln.serve.models import StepMeta
from himemvln.serve.multipart import FormPart, MultipartLimits, parse_form


@dataclass(frozen=True)
class StepLimits:
    codec: CodecLimits = field(default_factory=CodecLimits)
    multipart: MultipartLimits = field(default_factory=MultipartLimits)


@dataclass(frozen=True)
class DecodedStep:
    panorama: Panorama
    meta: StepMeta


def decode_step_body(body: bytes, content_type: str, limits: StepLimits) -> DecodedStep:
    """The step's panorama and metadata, validated; PayloadError (HTTP 422) naming the field."""
    kind = content_type.split(";")[0].strip().lower()
    form_meta: str | None = None
    raw: RawPanorama
    if kind in NPZ_TYPES:
        raw = decode_npz(body, limits.codec)
    elif kind == "multipart/form-data":
        raw, form_meta = _from_form(parse_form(body, content_type, limits.multipart), limits)
    else:
        raise PayloadError(f"content type {kind or 'none'!r} is not a step body", field="body")
    if raw.meta is not None and form_meta is not None:
        raise PayloadError("meta came twice (in the NPZ and as a form field)", field="meta")
    meta = parse_meta(raw.meta if raw.meta is not None else form_meta)
    labels = {k: ObjectLabel(v.category, v.room, v.instance) for k, v in meta.labels.items()}
    return DecodedStep(build_panorama(raw, labels, limits.codec), meta)


def _from_form(parts: list[FormPart], limits: StepLimits) -> tuple[RawPanorama, str | None]:
    by_name: dict[str, list[FormPart]] = {}
    for part in parts:
        by_name.setdefault(part.name, []).append(part)
    metas = by_name.get("meta", [])
    if len(metas) > 1:
        raise PayloadError("the form field meta came more than once", field="meta")
    meta = metas[0].data.decode("utf-8", errors="replace") if metas else None
    for name in ("rgb", "depth", "panorama"):
        for k, part in enumerate(by_name.get(name, [])):
            if part.filename is None:
                where = name if name == "panorama" else f"{name}[{k}]"
                raise PayloadError(f"{where}: a text field; it must be a file upload", field=where)
    panorama = by_name.get("panorama", [])
    if panorama:
        if by_name.get("rgb") or by_name.get("depth") or len(panorama) > 1:
            raise PayloadError(
                "send either one NPZ file 'panorama' or rgb/depth images", field="panorama"
            )
        return decode_npz(panorama[0].data, limits.codec), meta
    rgb = [p.data for p in by_name.get("rgb", [])]
    depth = [p.data for p in by_name.get("depth", [])]
    return decode_view_images(rgb, depth, limits.codec), meta


def parse_meta(text: str | None) -> StepMeta:
    """The step's metadata JSON (empty: no pose, no step index, no labels)."""
    if text is None or not text.strip():
        return StepMeta()
    try:
        return StepMeta.model_validate_json(text)
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or 'meta'}: {e['msg']}" for e in exc.errors()
        )
        raise PayloadError(f"meta: {problems}", field="meta") from None
