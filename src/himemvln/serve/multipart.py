"""A strict ``multipart/form-data`` reader for the step body (already in memory, worker thread).

Stricter than a general form parser, because a step's parts carry its retry protection:

* the body must reach its closing boundary: a truncated upload is refused, not read up to
  where it stopped (a trailing ``meta`` part would otherwise be dropped without a word);
* only the step's fields (``rgb``, ``depth``, ``panorama``, ``meta``) and at most
  ``max_parts`` parts; each part has its own size limit (``max_meta_bytes`` for ``meta``,
  ``max_part_bytes`` for a file), checked while the part streams, not after.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from python_multipart.exceptions import MultipartParseError
from python_multipart.multipart import MultipartParser, parse_options_header

from himemvln.serve.codec import PayloadError

STEP_FIELDS = ("rgb", "depth", "panorama", "meta")
MAX_PART_HEAD_BYTES = 8 * 1024


@dataclass(frozen=True)
class MultipartLimits:
    max_parts: int = 32  # 12 rgb + 12 depth + meta, with room to spare
    max_part_bytes: int = 16 * 1024 * 1024
    max_meta_bytes: int = 2 * 1024 * 1024


@dataclass
class FormPart:
    name: str
    filename: str | None
    data: bytes


@dataclass
class _Part:
    head: list[tuple[bytes, bytes]] = field(default_factory=list)
    head_bytes: int = 0
    name: str = ""
    filename: str | None = None
    limit: int = 0
    chunks: list[bytes] = field(default_factory=list)
    size: int = 0


class _Reader:
    def __init__(self, limits: MultipartLimits) -> None:
        self.limits = limits
        self.parts: list[FormPart] = []
        self.part = _Part()
        self.field = bytearray()
        self.value = bytearray()
        self.ended = False

    def on_part_begin(self) -> None:
        if len(self.parts) >= self.limits.max_parts:
            raise PayloadError(f"over {self.limits.max_parts} multipart parts", field="body")
        self.part = _Part()

    def on_header_field(self, data: bytes, start: int, end: int) -> None:
        self._count_head(end - start)
        self.field += data[start:end]

    def on_header_value(self, data: bytes, start: int, end: int) -> None:
        self._count_head(end - start)
        self.value += data[start:end]

    def on_header_end(self) -> None:
        self.part.head.append((bytes(self.field).lower(), bytes(self.value)))
        self.field, self.value = bytearray(), bytearray()

    def on_headers_finished(self) -> None:
        part = self.part
        disposition = dict(part.head).get(b"content-disposition")
        _, options = parse_options_header(disposition)
        name = options.get(b"name", b"").decode("utf-8", errors="replace")
        if name not in STEP_FIELDS:
            raise PayloadError(
                f"unknown form field {name!r}; expected {', '.join(STEP_FIELDS)}", field=name
            )
        filename = options.get(b"filename")
        part.name = name
        part.filename = filename.decode("utf-8", errors="replace") if filename else None
        part.limit = self.limits.max_meta_bytes if name == "meta" else self.limits.max_part_bytes

    def on_part_data(self, data: bytes, start: int, end: int) -> None:
        part = self.part
        part.size += end - start
        if part.size > part.limit:
            raise PayloadError(
                f"form part {part.name!r} is over its limit of {part.limit:,} bytes",
                field=part.name,
            )
        part.chunks.append(data[start:end])

    def on_part_end(self) -> None:
        part = self.part
        self.parts.append(FormPart(part.name, part.filename, b"".join(part.chunks)))

    def on_end(self) -> None:
        self.ended = True

    def _count_head(self, n: int) -> None:
        self.part.head_bytes += n
        if self.part.head_bytes > MAX_PART_HEAD_BYTES:
            raise PayloadError(
                f"multipart part headers over {MAX_PART_HEAD_BYTES:,} bytes", field="body"
            )


def parse_form(body: bytes, content_type: str, limits: MultipartLimits) -> list[FormPart]:
    """The parts of a complete multipart body, in order; PayloadError for anything else."""
    _, options = parse_options_header(content_type)
    boundary = options.get(b"boundary")
    if not boundary:
        raise PayloadError(
            "multipart/form-data without a boundary in its Content-Type", field="content-type"
        )
    reader = _Reader(limits)
    callbacks = {
        name: getattr(reader, name)
        for name in (
            "on_part_begin",
            "on_header_field",
            "on_header_value",
            "on_header_end",
            "on_headers_finished",
            "on_part_data",
            "on_part_end",
            "on_end",
        )
    }
    parser = MultipartParser(boundary, callbacks)  # type: ignore[arg-type]
    try:
        parser.write(body)
        parser.finalize()
    except MultipartParseError as exc:
        raise PayloadError(f"malformed multipart body: {exc}", field="body") from None
    if not reader.ended:
        raise PayloadError(
            f"the multipart body ends before its closing boundary (--{boundary.decode()}--) "
            f"after {len(body):,} bytes: a truncated upload; send the whole body again",
            field="body",
        )
    return reader.parts
