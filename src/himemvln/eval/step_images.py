"""Small per-step images of what the agent saw, for the viewer and the videos.

At each decision step the 12 RGB views are shrunk to ``size`` x ``size`` pixels and saved
side by side, in view order 0..11 (view k looks ``k * 30°`` to the left of the heading), as
one JPEG: ``frames/<episode id>/step_<k>.jpg`` in the run folder. Its size is bounded by
``12 * size * size`` pixels (the default 64 px: 768 x 64, about 15-25 KB a step, so a
15-step episode under 0.4 MB); ``run.step_images`` sets ``size``, 0 switches them off.

The images are copies of the observation taken before the agent acts: they change nothing
the agent or the environment does, so an episode scores the same with them on or off.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from himemvln.core import Observation

FRAMES_DIR = "frames"
JPEG_QUALITY = 85  # small views of flat-shaded rooms: no visible artefacts at 85


def episode_frames_dir(run_dir: Path, episode_id: str) -> Path:
    safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in episode_id)
    return run_dir / FRAMES_DIR / safe


def view_strip(rgb: np.ndarray, size: int) -> np.ndarray:
    """The views ``rgb`` [V, H, W, 3] as one uint8 image [size, V * size, 3]."""
    from PIL import Image

    tiles = [
        np.asarray(Image.fromarray(v).resize((size, size), Image.Resampling.BILINEAR)) for v in rgb
    ]
    return np.concatenate(tiles, axis=1)


class StepImageRecorder:
    """Writes one view strip per decision step of one episode at a time."""

    def __init__(self, run_dir: Path, size: int) -> None:
        if size < 1:
            raise ValueError(f"step image size must be >= 1 px, got {size}")
        self.run_dir = run_dir
        self.size = size
        self._dir: Path | None = None
        self.files: list[str] = []

    def begin(self, episode_id: str) -> None:
        """Start an episode: images of an earlier try of it (errored, killed) are removed."""
        self._dir = episode_frames_dir(self.run_dir, episode_id)
        if self._dir.exists():
            shutil.rmtree(self._dir)
        self._dir.mkdir(parents=True)
        self.files = []

    def record(self, observation: Observation) -> None:
        from PIL import Image

        if self._dir is None:
            raise RuntimeError("StepImageRecorder.record before begin")
        path = self._dir / f"step_{len(self.files):03d}.jpg"
        strip = view_strip(observation.panorama.rgb, self.size)
        Image.fromarray(strip).save(path, quality=JPEG_QUALITY)
        self.files.append(path.relative_to(self.run_dir).as_posix())
