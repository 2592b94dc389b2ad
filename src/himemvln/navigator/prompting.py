"""Chat messages for the LLM navigator, from the package-data templates in ``prompts/``.

Order matters for the server's prefix cache (vLLM/SGLang automatic prefix caching, llama.cpp's
slot cache): the system text and the episode block (instruction + schema) come first and are
byte-identical at every step of an episode; everything that changes per step (where the agent
is, the Localer and Globaler texts, candidates, last moves) comes after them. Templates use
``string.Template`` (``$name``) so there is no template engine to install or to escape for.
"""

from __future__ import annotations

import base64
import functools
import io
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from string import Template
from typing import Any

import numpy as np

from himemvln.errors import ConfigError
from himemvln.navigator.base import EpisodeContext, StepContext
from himemvln.navigator.context import format_episode, format_step

TEMPLATE_NAMES: tuple[str, ...] = ("system", "episode", "step", "repair")

Message = dict[str, Any]


@functools.cache
def load_template(name: str) -> Template:
    """A template shipped in ``himemvln/navigator/prompts/<name>.txt``."""
    if name not in TEMPLATE_NAMES:
        raise ConfigError(
            f"unknown prompt template {name!r}; templates: {', '.join(TEMPLATE_NAMES)}"
        )
    path = resources.files("himemvln.navigator").joinpath("prompts").joinpath(f"{name}.txt")
    return Template(path.read_text(encoding="utf-8"))


def render(name: str, fields: Mapping[str, str]) -> str:
    """Fill a template; a missing field is a programming error and raises KeyError."""
    return load_template(name).substitute(fields).strip()


def encode_jpeg(image: np.ndarray, size: int, quality: int) -> bytes:
    """JPEG bytes of an HxWx3 uint8 view, the longer side scaled to ``size`` pixels."""
    from PIL import Image

    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"candidate image must be HxWx3 uint8, got {image.shape} {image.dtype}")
    pil = Image.fromarray(image)
    scale = size / max(pil.size)
    if scale != 1.0:
        pil = pil.resize(
            (max(1, round(pil.width * scale)), max(1, round(pil.height * scale))),
            Image.Resampling.BILINEAR,
        )
    buf = io.BytesIO()
    pil.save(buf, format="JPEG", quality=quality)
    return buf.getvalue()


def data_url(jpeg: bytes) -> str:
    return "data:image/jpeg;base64," + base64.b64encode(jpeg).decode("ascii")


@dataclass(frozen=True)
class PromptBuilder:
    """Renders the messages of one decision step (and of a repair request)."""

    vision: bool = False
    image_size: int = 224
    jpeg_quality: int = 85

    def system_text(self) -> str:
        return render("system", {})

    def episode_text(self, ctx: EpisodeContext) -> str:
        return render("episode", format_episode(ctx))

    def step_text(self, step: StepContext) -> str:
        return render("step", format_step(step, with_images=self.vision))

    def messages(self, ctx: EpisodeContext, step: StepContext) -> list[Message]:
        """``[system, user]``; the user content starts with the episode block.

        One user message rather than two, because some chat templates (Mistral's, for one)
        reject two user turns in a row. Text models get a plain string; vision models get
        content parts — the episode text first, then the step text, then one image per
        candidate that has a view, in candidate order (the step text numbers them).
        """
        episode, per_step = self.episode_text(ctx), self.step_text(step)
        system: Message = {"role": "system", "content": self.system_text()}
        if not self.vision:
            return [system, {"role": "user", "content": episode + "\n\n" + per_step}]
        parts: list[dict[str, Any]] = [
            {"type": "text", "text": episode + "\n\n"},
            {"type": "text", "text": per_step},
        ]
        index = 0
        for c in step.candidates:
            if c.image is None:
                continue
            index += 1
            jpeg = encode_jpeg(c.image, self.image_size, self.jpeg_quality)
            parts.append({"type": "text", "text": f"View image {index} (candidate {c.id}):"})
            parts.append({"type": "image_url", "image_url": {"url": data_url(jpeg)}})
        return [system, {"role": "user", "content": parts}]

    @staticmethod
    def repair_messages(
        messages: Sequence[Message], bad_output: str, problem: str, ids: Sequence[int]
    ) -> list[Message]:
        """The conversation so far, the unusable answer, and a request to answer again.

        Appending (rather than rewriting) keeps the cached prefix valid for the repair call.
        """
        fields = {"problem": problem, "ids": "[" + ", ".join(str(i) for i in ids) + "]"}
        return [
            *messages,
            {"role": "assistant", "content": bad_output},
            {"role": "user", "content": render("repair", fields)},
        ]


def _image_placeholder(url: str) -> str:
    from PIL import Image

    mime = url.split(";", 1)[0][len("data:") :]
    raw = base64.b64decode(url.split(",", 1)[-1])
    try:
        with Image.open(io.BytesIO(raw)) as im:  # reads the header only
            dims = f"{im.width}x{im.height} "
    except (OSError, ValueError):  # not an image PIL reads: the placeholder still works
        dims = ""
    return f"<image omitted: {dims}{mime}, {len(raw)} bytes>"


def redact_images(messages: Sequence[Mapping[str, Any]]) -> tuple[dict[str, Any], ...]:
    """Copies of the messages with every data URL replaced by a placeholder giving its size.

    Records must stay small and readable; image bytes are never stored in them.
    """
    out = []
    for m in messages:
        content = m.get("content")
        if isinstance(content, list):
            parts = []
            for part in content:
                url = part.get("image_url", {}).get("url", "") if isinstance(part, dict) else ""
                if isinstance(url, str) and url.startswith("data:"):
                    placeholder = _image_placeholder(url)
                    parts.append({"type": "image_url", "image_url": {"url": placeholder}})
                else:
                    parts.append(dict(part) if isinstance(part, dict) else part)
            out.append({**m, "content": parts})
        else:
            out.append(dict(m))
    return tuple(out)


def prompt_text(messages: Sequence[Mapping[str, Any]]) -> str:
    """The text of a prompt, concatenated in order (images left out): for token counts."""
    pieces = []
    for m in messages:
        content = m.get("content")
        if isinstance(content, str):
            pieces.append(content)
        elif isinstance(content, list):
            pieces.extend(p.get("text", "") for p in content if isinstance(p, dict))
    return "\n".join(pieces)
