"""The camera rig as plain data, and the panorama assembled from habitat-sim's observations.

The rig is the Discrete-Continuous-VLN / Open-Nav one: 12 RGB and 12 depth pinhole cameras
(optionally 12 semantic ones), all at the same height on the agent, camera ``k`` rotated
``k * 30deg`` about +y (Euler ``[0, k*pi/6, 0]``, the ``ORIENTATION`` of VLN-CE's
``RGB_k``/``DEPTH_k`` sensors), so view ``k`` looks at ``heading + k*30deg`` (view 1 is 30deg
to the LEFT). Nothing here imports habitat-sim: :func:`sensor_specs` gives one
:class:`SensorSpecData` per camera, and the adapter turns each into the simulator's own spec.

habitat-sim's depth sensor returns z-depth in metres (0 where nothing is hit); habitat-lab's
depth sensor may normalise it to [0, 1] (``NORMALIZE_DEPTH``). :func:`depth_to_metres` undoes
that and clips to the rig's range, so a panorama always carries metres with 0 = no reading.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np

from himemvln.core import (
    CAMERA_HEIGHT,
    DEPTH_SIZE,
    HFOV_DEG,
    MAX_DEPTH,
    NUM_VIEWS,
    RGB_SIZE,
    VIEW_SPACING,
    ObjectLabel,
    Panorama,
)
from himemvln.errors import EnvError

SensorKind = Literal["rgb", "depth", "semantic"]
KINDS: tuple[SensorKind, ...] = ("rgb", "depth", "semantic")


@dataclass(frozen=True)
class RigConfig:
    """Sizes and optics of the panorama rig (defaults: the Open-Nav rig)."""

    rgb_size: int = RGB_SIZE
    depth_size: int = DEPTH_SIZE
    semantic: bool = False
    hfov_deg: float = HFOV_DEG
    camera_height: float = CAMERA_HEIGHT
    min_depth: float = 0.0
    max_depth: float = MAX_DEPTH

    def __post_init__(self) -> None:
        for name in ("rgb_size", "depth_size"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 2:
                raise ValueError(f"RigConfig.{name} must be an integer >= 2, got {v!r}")
        if not 0 < self.hfov_deg < 180:
            raise ValueError(f"RigConfig.hfov_deg must be in (0, 180), got {self.hfov_deg}")
        if not 0 <= self.min_depth < self.max_depth:
            raise ValueError(
                f"RigConfig depth range must satisfy 0 <= min < max, got "
                f"[{self.min_depth}, {self.max_depth}]"
            )


@dataclass(frozen=True)
class SensorSpecData:
    """One camera of the rig, in habitat-sim's terms but as plain data."""

    uuid: str
    kind: SensorKind
    view: int
    resolution: tuple[int, int]  # (height, width), habitat-sim's order
    hfov_deg: float
    position: tuple[float, float, float]  # relative to the agent's base, metres
    orientation: tuple[float, float, float]  # Euler angles, radians (only yaw is set)


def sensor_uuid(kind: SensorKind, view: int) -> str:
    """``rgb_0`` ... ``depth_11``: the observation key of one camera."""
    return f"{kind}_{view}"


def sensor_specs(rig: RigConfig) -> tuple[SensorSpecData, ...]:
    """Every camera of the rig: 12 RGB, 12 depth, and 12 semantic when ``rig.semantic``.

    Semantic cameras use the depth resolution, so ids and depth line up pixel for pixel.
    """
    kinds: tuple[SensorKind, ...] = KINDS if rig.semantic else ("rgb", "depth")
    out = []
    for kind in kinds:
        size = rig.rgb_size if kind == "rgb" else rig.depth_size
        for k in range(NUM_VIEWS):
            out.append(
                SensorSpecData(
                    uuid=sensor_uuid(kind, k),
                    kind=kind,
                    view=k,
                    resolution=(size, size),
                    hfov_deg=float(rig.hfov_deg),
                    position=(0.0, float(rig.camera_height), 0.0),
                    orientation=(0.0, k * VIEW_SPACING, 0.0),
                )
            )
    return tuple(out)


def depth_to_metres(depth: np.ndarray, rig: RigConfig, *, normalised: bool = False) -> np.ndarray:
    """float32 metres in [0, max_depth], 0 = no reading.

    ``normalised``: the values are habitat-lab's ``(d - min) / (max - min)``; they are mapped
    back first. Readings beyond the range are clipped to ``max_depth`` (as habitat-lab
    does); exact zeros (nothing hit) stay 0.
    """
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim >= 3 and d.shape[-1] == 1:
        d = d[..., 0]
    missing = d <= 0.0
    if normalised:
        d = d * np.float32(rig.max_depth - rig.min_depth) + np.float32(rig.min_depth)
    d = np.clip(d, rig.min_depth, rig.max_depth).astype(np.float32, copy=False)  # a new array
    d[missing] = 0.0
    return d


def _stack(obs: Mapping[str, object], kind: SensorKind, shape: tuple[int, ...]) -> np.ndarray:
    views = []
    for k in range(NUM_VIEWS):
        key = sensor_uuid(kind, k)
        if key not in obs:
            raise EnvError(
                f"habitat observation has no {key!r} (got {sorted(obs)}): the simulator was "
                f"configured without the panorama rig's {kind} cameras"
            )
        a = np.asarray(obs[key])
        if a.shape[:2] != shape[:2]:
            raise EnvError(
                f"habitat observation {key!r} is {a.shape[:2]}, the rig expects {shape[:2]}"
            )
        views.append(a)
    return np.stack(views)


def assemble_panorama(
    obs: Mapping[str, object],
    rig: RigConfig,
    labels: Mapping[int, ObjectLabel] | None = None,
    *,
    normalised_depth: bool = False,
) -> Panorama:
    """The panorama of one ``get_sensor_observations()`` result (``{uuid: image}``)."""
    r, d = rig.rgb_size, rig.depth_size
    views = {"rgb": _stack(obs, "rgb", (r, r))[..., :3], "depth": _stack(obs, "depth", (d, d))}
    if rig.semantic:
        views["semantic"] = _stack(obs, "semantic", (d, d))
    return panorama_from_views(views, rig, labels, normalised_depth=normalised_depth)


def panorama_from_views(
    views: Mapping[str, np.ndarray],
    rig: RigConfig,
    labels: Mapping[int, ObjectLabel] | None = None,
    *,
    normalised_depth: bool = False,
) -> Panorama:
    """The panorama of the rig's views stacked per kind (the sidecar's ``render``).

    The panorama owns its arrays: ``views`` may be read-only views of the sidecar's shared
    memory, which the next render overwrites.

    ``views``: ``rgb`` uint8 ``[12, H, W, 3 or 4]`` (an alpha channel is dropped), ``depth``
    ``[12, H, W]`` through :func:`depth_to_metres`, and ``semantic`` ids ``[12, H, W]`` when
    the rig has semantic cameras; they become int32 with ``labels`` as their table, where an
    id the table lacks (the background, unlabelled objects) is ``"unknown"``, so every id has
    a label (the taggers skip "unknown").
    """
    r, d = rig.rgb_size, rig.depth_size
    kinds = ("rgb", "depth", "semantic") if rig.semantic else ("rgb", "depth")
    for kind in kinds:
        size = r if kind == "rgb" else d
        a = views.get(kind)
        if a is None or a.ndim < 3 or a.shape[:3] != (NUM_VIEWS, size, size):
            got = "nothing" if a is None else f"shape {tuple(a.shape)}"
            raise EnvError(
                f"habitat render: {kind} must be [{NUM_VIEWS}, {size}, {size}, ...], got {got}: "
                f"the simulator was configured without the panorama rig's {kind} cameras"
            )
    rgb = views["rgb"][..., :3]
    if not (rgb.flags.writeable and rgb.flags.c_contiguous and rgb.dtype == np.uint8):
        rgb = np.array(rgb, dtype=np.uint8, order="C")  # the sidecar's shared memory: copy
    depth = depth_to_metres(views["depth"], rig, normalised=normalised_depth)
    semantic = None
    table = dict(labels or {})
    if rig.semantic:
        raw = views["semantic"]
        if raw.ndim == 4:
            raw = raw[..., 0]
        semantic = np.ascontiguousarray(raw.astype(np.int64).astype(np.int32))
        for i in np.unique(semantic).tolist():
            if i not in table:
                table[i] = ObjectLabel("unknown", None, i)
    return Panorama(
        rgb=rgb,
        depth=np.ascontiguousarray(depth),
        semantic=semantic,
        labels=table,
        hfov_deg=rig.hfov_deg,
        max_depth=rig.max_depth,
    )


def view_heading(heading: float, view: int) -> float:
    """World heading of view ``view`` for an agent at ``heading`` (radians, CCW)."""
    return heading + view * VIEW_SPACING


__all__ = [
    "KINDS",
    "RigConfig",
    "SensorKind",
    "SensorSpecData",
    "assemble_panorama",
    "depth_to_metres",
    "panorama_from_views",
    "sensor_specs",
    "sensor_uuid",
    "view_heading",
]
