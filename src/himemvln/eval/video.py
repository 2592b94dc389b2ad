"""One MP4 per episode: what the agent saw beside the top-down map, step by step.

Each decision step is one frame (shown for ``1 / FPS`` s): on the left the front view of the
step's recorded view strip (``eval.step_images``), on the right the episode's map with the
path walked so far and the agent's position, and under both the decision in words. The
encoder is the ffmpeg binary the ``imageio-ffmpeg`` wheel carries (``pip install
'himemvln[video]'``): no system ffmpeg is needed.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from himemvln.errors import ConfigError
from himemvln.eval.plots import MapFrame

log = logging.getLogger(__name__)

PANE = 256  # px: height of the view and of the map; the frame is 2 * PANE wide
CAPTION = 48  # px under the panes for the decision text
FPS = 2
FRAME_SIZE = (2 * PANE, PANE + CAPTION)  # (width, height), multiples of 16 for H.264


def ffmpeg_module() -> Any:
    try:
        import imageio_ffmpeg
    except ImportError:
        raise ConfigError(
            "--video needs the 'video' extra: pip install 'himemvln[video]' (imageio-ffmpeg, "
            "which ships its own ffmpeg)"
        ) from None
    return imageio_ffmpeg


def turn_words(angle: float) -> str:
    """A counter-clockwise angle in words: 'turn 84° left', or past 180° 'turn 87° right'."""
    deg = math.degrees(angle) % 360.0
    return f"turn {360.0 - deg:.0f}° right" if deg > 180.0 else f"turn {deg:.0f}° left"


def step_caption(step: dict[str, Any]) -> str:
    """'step 3: candidate 0, turn 84° left, 2.75 m (ok)' or 'step 14: STOP'."""
    action = step.get("action") or {}
    status = step.get("parse_status") or ""
    if action.get("type") == "stop":
        text = "STOP"
    elif action.get("type") == "move_to":
        text = f"candidate {step.get('choice')}, {turn_words(action['angle'])}, {action['distance']:.2f} m"
    else:
        text = "-"
    suffix = f" ({status})" if status and status != "no_llm" else ""
    return f"step {step.get('step')}: {text}{suffix}"


def render_frame(
    front: np.ndarray | None,
    map_image: Any,
    frame: MapFrame,
    path: list[list[float]],
    caption: str,
) -> np.ndarray:
    """One video frame, uint8 [FRAME_SIZE[1], FRAME_SIZE[0], 3]."""
    from PIL import Image, ImageDraw

    canvas = Image.new("RGB", FRAME_SIZE, "white")
    if front is not None:
        canvas.paste(Image.fromarray(front).resize((PANE, PANE), Image.Resampling.BILINEAR), (0, 0))
    scale = PANE / max(frame.width, frame.height)
    shown = map_image.resize((round(frame.width * scale), round(frame.height * scale)))
    draw_map = ImageDraw.Draw(shown)
    points = [
        ((frame.x0_px + frame.sx * x) * scale, (frame.z0_px + frame.sz * z) * scale)
        for x, z in path
    ]
    if len(points) > 1:
        draw_map.line(points, fill=(214, 39, 40), width=2)
    if points:
        px, py = points[-1]
        draw_map.ellipse((px - 4, py - 4, px + 4, py + 4), fill=(214, 39, 40), outline="white")
    canvas.paste(shown, (PANE + (PANE - shown.width) // 2, (PANE - shown.height) // 2))
    ImageDraw.Draw(canvas).text((8, PANE + 8), caption, fill="black")
    return np.asarray(canvas)


def write_episode_video(
    path: Path, site_dir: Path, data: dict[str, Any], map_png: Path, frame: MapFrame
) -> Path | None:
    """The MP4 of one episode (viewer data, see ``eval.viewer.site``); None when the run
    recorded no view strips for it (``run.step_images`` was 0)."""
    from PIL import Image

    imageio_ffmpeg = ffmpeg_module()
    steps = data["steps"]
    if not steps or not all(s.get("view_strip") for s in steps):
        log.warning(
            "episode %s: no view images recorded (run.step_images=0?): no video", data["id"]
        )
        return None
    map_image = Image.open(map_png).convert("RGB")
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = imageio_ffmpeg.write_frames(
        str(path), FRAME_SIZE, fps=FPS, macro_block_size=16, output_params=["-loglevel", "error"]
    )
    writer.send(None)  # start the encoder
    ends = data["decision_ends"]
    try:
        for k, step in enumerate(steps):
            strip = np.asarray(Image.open(site_dir / step["view_strip"]).convert("RGB"))
            size = strip.shape[0]
            walked = data["path"][: (ends[k] + 1) if k < len(ends) else len(data["path"])]
            image = render_frame(strip[:, :size], map_image, frame, walked, step_caption(step))
            writer.send(np.ascontiguousarray(image))
    finally:
        writer.close()
    return path
