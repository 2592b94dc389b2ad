"""Panoramas by ray casting with Embree (``embreex``), shaded in numpy.

One panorama is 12 pinhole views 30 degrees apart; view k looks at ``heading + k * 30deg``
(counter-clockwise, so view 3 looks LEFT), all at the camera height above the agent's floor
position. Row 0 of an image is its top, column 0 its left.

All views are traced at one resolution, the larger of the RGB and depth sizes (256 by
default), in batches of whole views: one Embree call per group of views. Depth is z-depth (distance along the view's optical axis, like
Habitat's depth sensor): each ray direction has unit component along the optical axis, so
Embree's hit distance *is* the z-depth. Depth is clipped to ``max_depth``, 0 where nothing is
hit. Semantic ids come at the depth size. RGB is shaded on the pixels of the trace nearest to
each RGB pixel (the trace itself when the sizes agree): flat Lambert shading from two fixed
lights plus ambient on per-face colours, a faint fog with distance, and procedural floor and
wall patterns computed from the world hit point.

There are ``threads`` groups (default min(2, cpu count): views 0-5 and 6-11), traced and
shaded concurrently (embreex and numpy release the GIL); with one thread all 12 views are one
call. The split does not change any ray's result, so the output bytes depend only on the
scene and the pose.
"""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from types import MappingProxyType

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
from himemvln.envs.house.mesh import PATTERN_IDS, HouseMesh
from himemvln.errors import MissingExtraError

# Two directional lights and ambient, Lambert on the side of each face the camera sees: flat
# shading (one value per planar face, so no seams between a quad's triangles), cheap enough
# to compute per face per panorama; fog adds the per-pixel depth cue.
_SUN = np.array([0.35, 1.0, 0.25], np.float32) / np.linalg.norm([0.35, 1.0, 0.25])
_FILL = np.array([-0.6, 0.2, 0.8], np.float32) / np.linalg.norm([-0.6, 0.2, 0.8])
AMBIENT, SUN, FILL = 0.5, 0.4, 0.3
FOG = 0.025  # brightness lost per metre


@dataclass(frozen=True)
class CameraConfig:
    """The camera rig. Defaults are the Discrete-Continuous-VLN / Open-Nav rig."""

    rgb_size: int = RGB_SIZE
    depth_size: int = DEPTH_SIZE
    semantic: bool = True
    hfov_deg: float = HFOV_DEG
    camera_height: float = CAMERA_HEIGHT
    max_depth: float = MAX_DEPTH
    threads: int = 0  # 0: min(2, cpu count)

    def __post_init__(self) -> None:
        for name in ("rgb_size", "depth_size"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 2:
                raise ValueError(f"CameraConfig.{name} must be an integer >= 2, got {v!r}")
        if not 0 < self.hfov_deg < 180:
            raise ValueError(f"CameraConfig.hfov_deg must be in (0, 180), got {self.hfov_deg}")


def view_directions(size: int, hfov_deg: float) -> np.ndarray:
    """Ray directions [12, size, size, 3] at heading 0, unit component along each optical axis.

    Pixel (row i, col j) of view k: x_cam = (2 (j + 0.5) / size - 1) tan(hfov / 2) to the
    right, y_cam = (1 - 2 (i + 0.5) / size) tan(hfov / 2) up, 1 forward; view k is rotated by
    k * 30 degrees counter-clockwise about +y.
    """
    tan = math.tan(math.radians(hfov_deg) / 2)
    coords = (2 * (np.arange(size) + 0.5) / size - 1) * tan
    u = np.broadcast_to(coords[None, :], (size, size))  # right
    v = np.broadcast_to(-coords[:, None], (size, size))  # up (row 0 at the top)
    out = np.empty((NUM_VIEWS, size, size, 3), np.float32)
    for k in range(NUM_VIEWS):
        h = k * VIEW_SPACING
        c, s = math.cos(h), math.sin(h)
        fwd = np.array([-s, 0.0, -c])
        right = np.array([c, 0.0, -s])
        up = np.array([0.0, 1.0, 0.0])
        out[k] = u[..., None] * right + v[..., None] * up + fwd
    return out


def _nearest_index(out_size: int, in_size: int) -> np.ndarray:
    return np.minimum(
        ((np.arange(out_size) + 0.5) * in_size / out_size).astype(np.int64), in_size - 1
    )


def _hash01(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Deterministic per-cell noise in [0, 1) from two integer lattice coordinates."""
    h = (a.astype(np.int64) * 73856093) ^ (b.astype(np.int64) * 19349663)
    h = (h ^ (h >> 13)) * 1274126177
    h = h ^ (h >> 16)
    return ((h & 0xFFFF).astype(np.float32)) / 65536.0


def _pattern_factor(
    pattern: np.ndarray, scale: np.ndarray, u: np.ndarray, v: np.ndarray
) -> np.ndarray:
    """Brightness multiplier of each hit from its surface pattern and (u, v) coordinates."""
    f = np.ones(len(pattern), np.float32)
    for name, pid in PATTERN_IDS.items():
        if name == "plain":
            continue
        m = pattern == pid
        if not m.any():
            continue
        su, sv, s = u[m], v[m], scale[m]
        if name == "tiles":
            iu, iv = np.floor(su / s), np.floor(sv / s)
            fu, fv = su / s - iu, sv / s - iv
            grout = (fu < 0.035) | (fv < 0.035)
            f[m] = np.where(grout, 0.72, 0.96 + 0.08 * _hash01(iu, iv))
        elif name == "wood":
            # planks of width s running along u, butt joints every 1.2 m, staggered per plank
            iv = np.floor(sv / s)
            jitter = _hash01(iv, iv * 7 + 3)
            iu = np.floor(su / 1.2 + jitter)
            seam = (sv / s - iv < 0.04) | (su / 1.2 + jitter - iu < 0.008)
            grain = 0.03 * np.sin(su * 23.0 + jitter * 40.0)
            f[m] = np.where(seam, 0.7, 0.88 + 0.2 * _hash01(iu, iv) + grain)
        elif name == "carpet":
            f[m] = 0.93 + 0.12 * _hash01(np.floor(su / 0.012), np.floor(sv / 0.012))
        elif name == "stripes":
            f[m] = np.where(np.floor(su / s) % 2 == 0, 1.0, 0.9)
        elif name == "checker":
            f[m] = np.where((np.floor(su / s) + np.floor(sv / s)) % 2 == 0, 1.0, 0.92)
    return f


@dataclass(frozen=True, eq=False)
class _Rays:
    """Per-pixel ray tables of one camera (shared by every renderer with that camera).

    Trace size: ``x0``, ``z0`` [12 * T * T] heading-0 direction components; at heading h the
    world direction is (x0 cos h + z0 sin h, y, z0 cos h - x0 sin h), and ``template``
    [12 * T * T, 3] holds the y components (x and z are overwritten). Shading size (the RGB size, a nearest-pixel subset of the
    trace when smaller): ``select`` picks its pixels out of one view's T * T; ``dx``, ``dy``,
    ``dz`` are their heading-0 directions.
    """

    x0: np.ndarray
    z0: np.ndarray
    template: np.ndarray
    select: np.ndarray | None
    dx: np.ndarray
    dy: np.ndarray
    dz: np.ndarray


_RAYS: dict[tuple[int, int, float], _Rays] = {}
_POOLS: dict[tuple[int, int], ThreadPoolExecutor] = {}
_LOCK = threading.Lock()


def _pool(threads: int) -> ThreadPoolExecutor:
    """Worker threads shared by every renderer; a forked child gets its own (the parent's
    threads do not exist there)."""
    key = (os.getpid(), threads)
    with _LOCK:
        if key not in _POOLS:
            _POOLS[key] = ThreadPoolExecutor(threads, thread_name_prefix="house-render")
        return _POOLS[key]


def _rays(trace: int, shade: int, hfov_deg: float) -> _Rays:
    key = (trace, shade, hfov_deg)
    with _LOCK:
        if key not in _RAYS:
            _RAYS[key] = _make_rays(trace, shade, hfov_deg)
        return _RAYS[key]


def _make_rays(trace: int, shade: int, hfov_deg: float) -> _Rays:
    d0 = view_directions(trace, hfov_deg).reshape(NUM_VIEWS, trace * trace, 3)
    template = np.zeros_like(d0)
    template[..., 1] = d0[..., 1]
    select = None
    sub = d0
    if shade != trace:
        ix = _nearest_index(shade, trace)
        select = (ix[:, None] * trace + ix[None, :]).ravel()
        sub = d0[:, select]
    return _Rays(
        np.ascontiguousarray(d0[..., 0]).ravel(), np.ascontiguousarray(d0[..., 2]).ravel(),
        template.reshape(-1, 3), select,
        np.ascontiguousarray(sub[..., 0]), np.ascontiguousarray(sub[..., 1]),
        np.ascontiguousarray(sub[..., 2]),
    )  # fmt: skip


class PanoramaRenderer:
    """Renders panoramas of one house mesh (see the module doc)."""

    def __init__(self, mesh: HouseMesh, config: CameraConfig | None = None) -> None:
        try:
            from embreex import rtcore_scene
            from embreex.mesh_construction import TriangleMesh
        except ImportError as exc:  # pragma: no cover - embreex is a core dependency
            raise MissingExtraError("the house renderer (Embree)", "pip install embreex") from exc
        self.mesh = mesh
        self.config = config or CameraConfig()
        c = self.config
        t = self.trace_size = max(c.rgb_size, c.depth_size)
        self._scene = rtcore_scene.EmbreeScene()
        verts = np.ascontiguousarray(mesh.triangles.reshape(-1, 3), dtype=np.float32)
        idx = np.arange(len(verts), dtype=np.int32).reshape(-1, 3)
        TriangleMesh(scene=self._scene, vertices=verts, indices=idx)
        self._rays = _rays(t, c.rgb_size, c.hfov_deg)
        threads = c.threads or min(2, os.cpu_count() or 1)
        threads = max(1, min(threads, NUM_VIEWS))
        self._groups = [
            slice(i * NUM_VIEWS // threads, (i + 1) * NUM_VIEWS // threads) for i in range(threads)
        ]
        self._depth_index = None if c.depth_size == t else _nearest_index(c.depth_size, t)
        # per view group: ray directions (y fixed, x and z set per heading) and origins
        self._buffers = {
            g.start: (
                self._rays.template[g.start * t * t : g.stop * t * t].copy(),
                np.empty(((g.stop - g.start) * t * t, 3), np.float32),
            )
            for g in self._groups
        }
        self._render_lock = threading.Lock()  # the buffers serve one render at a time

        # per-face tables padded with a "miss" entry at index -1 (Embree's primID for a miss)
        def pad(a: np.ndarray, fill: float = 0.0) -> np.ndarray:
            extra = np.full((1, *a.shape[1:]), fill, a.dtype)
            return np.ascontiguousarray(np.concatenate([a, extra]))

        n = self._normals = mesh.normals.astype(np.float32)
        self._centroids = mesh.triangles.mean(axis=1).astype(np.float32)
        self._colour = mesh.colours.astype(np.float32) * 255.0
        self._ny = pad(n[:, 1])
        self._pattern = pad(mesh.patterns, 0)
        self._scale = pad(mesh.pattern_scales.astype(np.float32), 1.0)
        self._ids = pad(mesh.instance_ids.astype(np.int32), 0)
        # which axis a vertical face's texture runs along (x for walls along x)
        self._along_x = pad((np.abs(n[:, 1]) > 0.5) | (np.abs(n[:, 2]) >= np.abs(n[:, 0])))
        self._labels = MappingProxyType(dict(mesh.labels))

    @property
    def threads(self) -> int:
        """How many view groups are traced concurrently."""
        return len(self._groups)

    @property
    def labels(self) -> Mapping[int, ObjectLabel]:
        """Instance id -> ObjectLabel for every id this house can show (0 = nothing hit)."""
        return self._labels

    def close(self) -> None:
        """Nothing to release (the worker threads are shared); kept for ``with`` blocks."""

    def __enter__(self) -> PanoramaRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def render(
        self, position: tuple[float, float, float] | tuple[float, float], heading: float
    ) -> Panorama:
        """The panorama at a floor position ((x, y, z) with y the floor, or (x, z))."""
        cfg = self.config
        if len(position) == 2:
            x, z, y = float(position[0]), float(position[1]), 0.0
        else:
            x, y, z = (float(v) for v in position)
        eye = np.array([x, y + cfg.camera_height, z], np.float32)
        r, dsz = cfg.rgb_size, cfg.depth_size
        rgb = np.empty((NUM_VIEWS, r, r, 3), np.uint8)
        depth = np.empty((NUM_VIEWS, dsz, dsz), np.float32)
        sem = np.empty((NUM_VIEWS, dsz, dsz), np.int32) if cfg.semantic else None
        c, s = math.cos(heading), math.sin(heading)
        shaded = self.face_colours(eye)
        jobs = [(g, eye, c, s, shaded, rgb, depth, sem) for g in self._groups]
        with self._render_lock:
            if len(jobs) == 1:
                self._render_views(*jobs[0])
            else:
                for _ in _pool(len(jobs)).map(lambda job: self._render_views(*job), jobs):
                    pass
        return Panorama(
            rgb=rgb,
            depth=depth,
            semantic=sem,
            labels=self._labels,
            hfov_deg=cfg.hfov_deg,
            max_depth=cfg.max_depth,
        )

    def _render_views(
        self,
        views: slice,
        eye: np.ndarray,
        c: float,
        s: float,
        shaded: np.ndarray,
        rgb_out: np.ndarray,
        depth_out: np.ndarray,
        sem_out: np.ndarray | None,
    ) -> None:
        """Trace, shade and resample a group of views, writing into the output arrays."""
        cfg = self.config
        t = self.trace_size
        rays = self._rays
        lo, hi = views.start * t * t, views.stop * t * t
        nv = views.stop - views.start
        # reused buffers: fresh 10 MB arrays per call cost as much again in page faults
        dirs, origins = self._buffers[views.start]
        x0, z0 = rays.x0[lo:hi], rays.z0[lo:hi]
        cs, sn = np.float32(c), np.float32(s)
        dirs[:, 0] = x0 * cs + z0 * sn
        dirs[:, 2] = z0 * cs - x0 * sn
        for k in range(3):  # per column: numpy's broadcast of a 3-vector is 5x slower
            origins[:, k] = eye[k]
        res = self._scene.run(origins, dirs, output=1)
        prim, tfar = res["primID"], res["tfar"]
        tt = np.where(prim >= 0, tfar, np.float32(0.0))
        depth = np.minimum(tt, np.float32(cfg.max_depth)).reshape(nv, t, t)
        if self._depth_index is not None:
            ix = self._depth_index
            depth = depth[:, ix][:, :, ix]
        depth_out[views] = depth
        if sem_out is not None:
            ids = np.take(self._ids, prim).reshape(nv, t, t)
            if self._depth_index is not None:
                ids = ids[:, self._depth_index][:, :, self._depth_index]
            sem_out[views] = ids
        if rays.select is not None:
            pick = rays.select
            prim = np.take(prim.reshape(nv, t * t), pick, axis=1).ravel()
            tt = np.take(tt.reshape(nv, t * t), pick, axis=1).ravel()
        r = cfg.rgb_size
        rgb_out[views] = self._shade(views, eye, c, s, shaded, tt, prim).reshape(nv, r, r, 3)

    def face_colours(self, eye: np.ndarray) -> np.ndarray:
        """[F + 1, 3] lit colour (0..255) of every face seen from ``eye`` (last row: a miss).

        A planar face is seen from one side only, so which side faces the camera (and is
        lit) is one test per face.
        """
        n = self._normals
        towards = np.einsum("ij,ij->i", n, self._centroids - eye) < 0  # normal faces the eye
        nf = np.where(towards[:, None], n, -n)
        light = AMBIENT + SUN * np.maximum(nf @ _SUN, 0.0) + FILL * np.maximum(nf @ _FILL, 0.0)
        out = np.zeros((len(n) + 1, 3), np.float32)
        out[:-1] = self._colour * light[:, None]
        return out

    def _shade(
        self,
        views: slice,
        eye: np.ndarray,
        c: float,
        s: float,
        shaded: np.ndarray,
        tt: np.ndarray,
        prim: np.ndarray,
    ) -> np.ndarray:
        take = np.take
        rays = self._rays
        light = np.minimum(tt, np.float32(10.0))
        light *= np.float32(-FOG)
        light += np.float32(1.0)
        pat = take(self._pattern, prim)
        textured = np.flatnonzero(pat)
        if len(textured):
            dx, dy, dz = (a[views].ravel() for a in (rays.dx, rays.dy, rays.dz))
            tp = take(prim, textured)
            tx = take(tt, textured)
            ddx, ddz = take(dx, textured), take(dz, textured)
            px = eye[0] + (ddx * c + ddz * s) * tx
            pz = eye[2] + (ddz * c - ddx * s) * tx
            py = eye[1] + take(dy, textured) * tx
            horizontal = np.abs(take(self._ny, tp)) > 0.5
            u = np.where(take(self._along_x, tp), px, pz)
            v = np.where(horizontal, pz, py)
            light[textured] *= _pattern_factor(take(pat, textured), take(self._scale, tp), u, v)
        img = take(shaded, prim, axis=0)
        img *= light[:, None]
        np.clip(img, 0.0, 255.0, out=img)
        return img.astype(np.uint8)
