"""The panorama assembler: 12 views from a single forward camera that turns in place.

The agent wants 12 pinhole views of 90 degrees horizontal FOV, view ``k`` looking at
``heading + k*30deg`` (counter-clockwise, so view 1 is 30 degrees to the LEFT). A robot with
one RealSense D435i has a colour camera of about 69 x 42 degrees (its raw depth about 87 x 58;
the *aligned* depth topic is re-projected into the colour camera, so it has the colour FOV).
The robot turns in place and hands (rgb, depth, yaw) frames to :meth:`PanoramaAssembler.add`;
the assembler keeps, for each of the 12 bins, the frame taken nearest the bin's yaw, and
renders each view by re-projecting the frames around it (a pure rotation about the camera's
vertical axis):

* a target pixel's ray ``(x, y, 1)`` in the view's frame is ``(x cos d - sin d, y,
  x sin d + cos d)`` in a frame taken ``d`` radians to the right of the view (CCW yaw
  difference ``d = view_yaw - frame_yaw``); its colour is the frame's pixel there (nearest
  pixel, after the frame is area-downsampled to about the view's resolution), its z-depth the
  frame's z-depth divided by that ray's ``z`` component;
* where several frames see a column, the one whose optical axis is nearest that column's ray
  draws it (the least distorted);
* a view's *coverage* is the fraction of its columns the frames cover at the horizon. Gaps
  up to ``max_gap_deg`` wide are filled from the nearest covered column ("interpolated"); a
  view under ``min_coverage`` is *missing*: :meth:`capture_yaws` says where to turn to
  re-take it, and ``assemble(strict=True)`` raises :class:`MissingViewsError` instead of
  returning a panorama with blank columns.

Because twelve 30-degree turns overlap with a 69-degree camera, one lost frame costs nothing:
the frames 30 degrees either side cover its view completely (-4.7..64.7 and -64.7..4.7
degrees). Rows above and below the camera's vertical FOV stay blank (black, depth 0 = "no
reading") — a 42-degree colour camera cannot fill a 90-degree view's top and bottom.

Assumes the camera rotates about its own optical centre; a camera mounted ahead of the turning
axis sees some parallax (a few cm of shift at 1 m), which nearest-frame-wins keeps small.
Needs numpy and Pillow only (it runs on the robot).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from himemvln.core import (
    DEPTH_SIZE,
    HFOV_DEG,
    MAX_DEPTH,
    NUM_VIEWS,
    RGB_SIZE,
    VIEW_SPACING,
    Panorama,
    wrap_angle,
)
from himemvln.errors import HiMemVLNError

D435I_COLOR_HFOV_DEG = 69.4


class MissingViewsError(HiMemVLNError, RuntimeError):
    """Some views are not covered well enough; ``yaws`` are where to capture them."""

    def __init__(
        self, views: tuple[int, ...], yaws: tuple[float, ...], coverage: tuple[float, ...]
    ):
        listed = ", ".join(
            f"view {v} (yaw {math.degrees(y):.0f} deg, {coverage[v]:.0%} covered)"
            for v, y in zip(views, yaws, strict=True)
        )
        super().__init__(f"panorama incomplete: {listed}; turn there and add frames")
        self.views, self.yaws, self.coverage = views, yaws, coverage


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels (``cx``, ``cy`` in continuous pixel coordinates, so the
    centre of an image ``w`` wide is ``w / 2``)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @classmethod
    def from_hfov(cls, width: int, height: int, hfov_deg: float) -> Intrinsics:
        f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        return cls(f, f, width / 2.0, height / 2.0, width, height)

    @property
    def hfov(self) -> float:
        """Horizontal field of view, radians (the wider side of an off-centre principal point)."""
        return math.atan(max(self.cx, self.width - self.cx) / self.fx) * 2.0

    def scaled(self, width: int, height: int) -> Intrinsics:
        sx, sy = width / self.width, height / self.height
        return Intrinsics(self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy, width, height)


@dataclass(frozen=True, eq=False)
class _Frame:
    image: np.ndarray
    intrinsics: Intrinsics
    yaw: float
    offset: float  # |yaw - bin yaw|, radians


@dataclass(frozen=True, eq=False)
class AssembledPanorama:
    """The panorama, its heading (view 0's yaw), and how well each view was covered."""

    panorama: Panorama
    heading: float
    coverage: tuple[float, ...]  # per view, after gap filling
    missing: tuple[int, ...]
    interpolated: tuple[int, ...]  # views where small gaps were filled


class PanoramaAssembler:
    """Bins (rgb, depth, yaw) frames into the 12 views and renders them (see the module doc).

    ``rgb_hfov_deg`` / ``depth_hfov_deg`` give square-pixel intrinsics centred in the image;
    pass :class:`Intrinsics` (from the camera's CameraInfo) instead for the exact ones. The
    aligned-depth topic has the colour camera's intrinsics; the raw depth topic its own.
    """

    def __init__(
        self,
        *,
        rgb_hfov_deg: float = D435I_COLOR_HFOV_DEG,
        depth_hfov_deg: float = D435I_COLOR_HFOV_DEG,
        rgb_intrinsics: Intrinsics | None = None,
        depth_intrinsics: Intrinsics | None = None,
        rgb_size: int = RGB_SIZE,
        depth_size: int = DEPTH_SIZE,
        min_coverage: float = 0.9,
        max_gap_deg: float = 6.0,
        max_depth: float = MAX_DEPTH,
    ) -> None:
        if not 0.0 < min_coverage <= 1.0:
            raise ValueError(f"min_coverage must be in (0, 1], got {min_coverage}")
        self.rgb_hfov_deg, self.depth_hfov_deg = rgb_hfov_deg, depth_hfov_deg
        self.rgb_intrinsics, self.depth_intrinsics = rgb_intrinsics, depth_intrinsics
        self.rgb_size, self.depth_size = rgb_size, depth_size
        self.min_coverage = min_coverage
        self.max_gap_deg = max_gap_deg
        self.max_depth = max_depth
        self.heading = 0.0
        self._rgb: dict[int, _Frame] = {}
        self._depth: dict[int, _Frame] = {}

    # -- frames -----------------------------------------------------------------------------
    def reset(self, heading: float) -> None:
        """Start a panorama whose view 0 looks at ``heading`` (radians CCW, odometry frame)."""
        self.heading = float(heading)
        self._rgb.clear()
        self._depth.clear()

    def bin_of(self, yaw: float) -> tuple[int, float]:
        """The view bin of a yaw and the distance to its centre (radians)."""
        rel = wrap_angle(yaw - self.heading) % (2 * math.pi)
        k = int(round(rel / VIEW_SPACING)) % NUM_VIEWS
        return k, abs(wrap_angle(rel - k * VIEW_SPACING))

    def add(self, rgb: np.ndarray, depth: np.ndarray, yaw: float) -> int:
        """Add a frame: rgb uint8 [H, W, 3], depth uint16 mm or float metres [Hd, Wd], the
        camera's yaw (radians CCW). Returns its bin; it replaces a frame taken farther from
        the bin's centre."""
        rgb = np.asarray(rgb)
        depth = np.asarray(depth)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"rgb must be uint8 [H, W, 3], got {rgb.dtype} {rgb.shape}")
        if depth.ndim != 2:
            raise ValueError(f"depth must be [H, W], got {depth.shape}")
        metres = _depth_metres(depth)
        k, offset = self.bin_of(yaw)
        held = self._rgb.get(k)
        if held is None or offset < held.offset:
            rgb_k = self.rgb_intrinsics or Intrinsics.from_hfov(
                rgb.shape[1], rgb.shape[0], self.rgb_hfov_deg
            )
            dep_k = self.depth_intrinsics or Intrinsics.from_hfov(
                depth.shape[1], depth.shape[0], self.depth_hfov_deg
            )
            self._rgb[k] = _downsampled(rgb, rgb_k, self.rgb_size, yaw, offset, smooth=True)
            self._depth[k] = _downsampled(metres, dep_k, self.depth_size, yaw, offset, smooth=False)
        return k

    # -- coverage -------------------------------------------------------------------------------
    def coverage(self) -> tuple[float, ...]:
        """Per view, the fraction of columns covered (the lower of colour and depth), before
        gap filling."""
        return tuple(
            min(
                _column_coverage(self._rgb, self._yaw(k), self.rgb_size),
                _column_coverage(self._depth, self._yaw(k), self.depth_size),
            )
            for k in range(NUM_VIEWS)
        )

    def missing_views(self) -> tuple[int, ...]:
        return self._missing(self._filled_coverage())

    def capture_yaws(self) -> tuple[float, ...]:
        """Absolute yaws (radians CCW) to turn to and capture, one per missing view."""
        return tuple(self._yaw(k) for k in self.missing_views())

    def _yaw(self, view: int) -> float:
        return self.heading + view * VIEW_SPACING

    def _filled_coverage(self) -> tuple[float, ...]:
        out = []
        for k in range(NUM_VIEWS):
            cover = []
            for frames, size in ((self._rgb, self.rgb_size), (self._depth, self.depth_size)):
                cols = _covered_columns(frames, self._yaw(k), size)
                cover.append(float(_fill_mask(cols, self._max_gap).mean()))
            out.append(min(cover))
        return tuple(out)

    def _missing(self, coverage: tuple[float, ...]) -> tuple[int, ...]:
        return tuple(k for k in range(NUM_VIEWS) if coverage[k] < self.min_coverage)

    @property
    def _max_gap(self) -> float:
        return math.radians(self.max_gap_deg)

    # -- assembly -------------------------------------------------------------------------------
    def assemble(self, *, strict: bool = False) -> AssembledPanorama:
        """Render the 12 views. ``strict``: raise :class:`MissingViewsError` if any is missing."""
        coverage = self._filled_coverage()
        missing = self._missing(coverage)
        if strict and missing:
            raise MissingViewsError(missing, tuple(self._yaw(k) for k in missing), coverage)
        rgb = np.zeros((NUM_VIEWS, self.rgb_size, self.rgb_size, 3), np.uint8)
        depth = np.zeros((NUM_VIEWS, self.depth_size, self.depth_size), np.float32)
        interpolated = []
        for k in range(NUM_VIEWS):
            filled_rgb = _render(self._rgb, self._yaw(k), rgb[k], self._max_gap, depth=False)
            filled_depth = _render(self._depth, self._yaw(k), depth[k], self._max_gap, depth=True)
            if filled_rgb or filled_depth:
                interpolated.append(k)
        np.minimum(depth, np.float32(self.max_depth), out=depth)
        pano = Panorama(rgb=rgb, depth=depth, hfov_deg=HFOV_DEG, max_depth=self.max_depth)
        return AssembledPanorama(pano, self.heading, coverage, missing, tuple(interpolated))


# -- helpers --------------------------------------------------------------------------------------
def _depth_metres(depth: np.ndarray) -> np.ndarray:
    if depth.dtype == np.uint16:
        return depth.astype(np.float32) * np.float32(0.001)
    if depth.dtype.kind != "f":
        raise ValueError(f"depth must be uint16 millimetres or float metres, got {depth.dtype}")
    out = depth.astype(np.float32)
    out[~np.isfinite(out) | (out < 0)] = 0.0  # NaN/inf (ROS: no reading) -> 0
    return out


def _downsampled(
    image: np.ndarray,
    intrinsics: Intrinsics,
    out_size: int,
    yaw: float,
    offset: float,
    *,
    smooth: bool,
) -> _Frame:
    """The frame at about the target view's pixel density (area-averaged colour; nearest
    depth, since averaging depth across an edge invents points in mid-air)."""
    target_f = (out_size / 2.0) / math.tan(math.radians(HFOV_DEG) / 2.0)
    scale = min(1.0, target_f / intrinsics.fx)
    h, w = image.shape[:2]
    nw, nh = max(1, int(round(w * scale))), max(1, int(round(h * scale)))
    if (nw, nh) != (w, h):
        from PIL import Image

        if smooth:
            image = np.asarray(Image.fromarray(image).resize((nw, nh), Image.Resampling.BOX))
        else:
            rows = ((np.arange(nh) + 0.5) * h / nh).astype(np.int64)
            cols = ((np.arange(nw) + 0.5) * w / nw).astype(np.int64)
            image = image[np.ix_(rows, cols)]
        intrinsics = intrinsics.scaled(nw, nh)
    return _Frame(np.ascontiguousarray(image), intrinsics, float(yaw), float(offset))


def _frames_for(frames: dict[int, _Frame], view_yaw: float) -> list[tuple[_Frame, float]]:
    """Frames that may see the view, with ``d = view_yaw - frame_yaw`` (radians)."""
    half_view = math.radians(HFOV_DEG) / 2.0
    out = []
    for frame in frames.values():
        d = wrap_angle(view_yaw - frame.yaw)
        if abs(d) < frame.intrinsics.hfov / 2.0 + half_view:
            out.append((frame, d))
    return out


def _view_rays(size: int) -> np.ndarray:
    f = (size / 2.0) / math.tan(math.radians(HFOV_DEG) / 2.0)
    return (np.arange(size) + 0.5 - size / 2.0) / f


def _source_columns(frame: _Frame, d: float, size: int) -> tuple[np.ndarray, np.ndarray]:
    """For each target column: the source's ray z component and its column (or -1)."""
    x = _view_rays(size)
    xs = x * math.cos(d) - math.sin(d)
    zs = x * math.sin(d) + math.cos(d)
    k = frame.intrinsics
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.floor(k.cx + k.fx * xs / zs)
    ok = (zs > 1e-6) & (u >= 0) & (u < k.width)
    return zs, np.where(ok, u, -1).astype(np.int64)


def _owners(
    frames: dict[int, _Frame], view_yaw: float, size: int
) -> tuple[np.ndarray, list[tuple[_Frame, np.ndarray, np.ndarray]]]:
    """Which frame draws each column of a view: of the frames that see the column, the one
    whose optical axis is nearest the column's ray (the least distorted). ``-1``: none."""
    ray = np.arctan(_view_rays(size))  # angle right of the view's axis
    owner = np.full(size, -1, np.int64)
    best = np.full(size, np.inf)
    sources = []
    for i, (frame, d) in enumerate(_frames_for(frames, view_yaw)):
        zs, cols = _source_columns(frame, d, size)
        off = np.abs(d - ray)  # the ray's angle from this frame's axis
        better = (cols >= 0) & (off < best)
        owner[better] = i
        best[better] = off[better]
        sources.append((frame, zs, cols))
    return owner, sources


def _covered_columns(frames: dict[int, _Frame], view_yaw: float, size: int) -> np.ndarray:
    return _owners(frames, view_yaw, size)[0] >= 0


def _column_coverage(frames: dict[int, _Frame], view_yaw: float, size: int) -> float:
    return float(_covered_columns(frames, view_yaw, size).mean())


def _fill_mask(covered: np.ndarray, max_gap: float) -> np.ndarray:
    """Covered columns plus gaps (between covered columns, or at an edge) spanning at most
    ``max_gap`` radians."""
    out = covered.copy()
    if max_gap <= 0 or not covered.any():
        return out
    size = covered.size
    f = (size / 2.0) / math.tan(math.radians(HFOV_DEG) / 2.0)
    edge = np.arctan((np.arange(size + 1) - size / 2.0) / f)  # column boundaries, radians
    idx = np.flatnonzero(covered)
    for a, b in zip(idx[:-1], idx[1:], strict=True):
        if b - a > 1 and edge[b] - edge[a + 1] <= max_gap:  # the uncovered columns' width
            out[a + 1 : b] = True
    if edge[idx[0]] - edge[0] <= max_gap:  # a sliver at the view's edges
        out[: idx[0]] = True
    if edge[size] - edge[idx[-1] + 1] <= max_gap:
        out[idx[-1] + 1 :] = True
    return out


def _render(
    frames: dict[int, _Frame], view_yaw: float, out: np.ndarray, max_gap: float, *, depth: bool
) -> bool:
    """Draw one view into ``out``; fill small column gaps. True if a gap was filled."""
    size = out.shape[0]
    y = _view_rays(size)
    owner, sources = _owners(frames, view_yaw, size)
    for i, (frame, zs, cols) in enumerate(sources):
        use = np.flatnonzero(owner == i)
        if use.size == 0:
            continue
        k = frame.intrinsics
        rows = np.floor(k.cy + k.fy * y[:, None] / zs[None, use])  # [size, columns used]
        inside = (rows >= 0) & (rows < k.height)
        rr = np.clip(rows, 0, k.height - 1).astype(np.int64)
        values = frame.image[rr, cols[use][None, :]]
        if depth:
            values = values / zs[None, use]  # the source's z-depth -> this view's z-depth
        block = np.zeros_like(out[:, use])
        block[inside] = values[inside]
        out[:, use] = block
    covered = owner >= 0
    filled = _fill_mask(covered, max_gap) & ~covered
    if filled.any():
        src = np.flatnonzero(covered)
        for c in np.flatnonzero(filled):
            out[:, c] = out[:, src[np.argmin(np.abs(src - c))]]
    return bool(filled.any())
