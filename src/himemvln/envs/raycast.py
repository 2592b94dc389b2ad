"""Panoramas of a triangle mesh by ray casting with Embree (``embreex``), shaded in numpy: the
one renderer of the environments that render their own images.

A :class:`SurfaceMesh` is an indexed triangle mesh with per-face colour, instance id and
optional texture (per-vertex UVs, per-face texture index, RGB images), plus the id ->
:class:`ObjectLabel` table. The mesh env renders scene files with it; the house world renders
its houses with it (``envs/house/surfaces.py``: the house mesh as a SurfaceMesh, its floor and
wall patterns as the :data:`SurfaceHook`, lighting ``"lambert_faces"``).

One panorama is 12 pinhole views 30 degrees apart; view k looks at ``heading + k * 30deg``
(counter-clockwise, so view 3 looks LEFT), all from ``camera_height`` above the floor
position. Row 0 of an image is its top. All 12 views are traced at the larger of the RGB and
depth sizes; each ray has unit component along its view's optical axis, so Embree's hit
distance *is* the z-depth (as Habitat's depth camera). Depth is clipped to ``max_depth``, 0
where nothing is hit; ids come at the depth size; RGB is shaded on the trace pixels nearest
each RGB pixel.

Shading: ``"flat"`` shows the surface colour as it is (scanned meshes such as Matterport3D
and HM3D have their lighting baked into the textures, and Habitat renders them unlit);
``"lambert"`` lights it with two fixed lights and ambient on the side each ray meets, plus
fog (for synthetic meshes with plain colours); ``"lambert_faces"`` is the house world's: the
same lights, but each face lit once per panorama from the side the eye is on (exact for
planar faces, and cheaper), and the colour truncated rather than rounded to uint8 (the two
differ in the last bit, and each world keeps its own so its panoramas stay bit-identical);
``"auto"`` picks flat when the mesh has textures, else lambert. Textures are sampled
nearest-texel at the barycentric UV of the hit, wrapping (glTF's default ``REPEAT``).

The batch is split into ``threads`` contiguous groups of views (default min(2, cpu count):
views 0-5 and 6-11) traced and shaded concurrently on worker threads shared by every renderer
(embreex and numpy release the GIL); the split does not change any ray's result, so the
output bytes depend only on the scene and the pose.
"""

from __future__ import annotations

import functools
import math
import os
import threading
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Literal, get_args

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
from himemvln.errors import MissingExtraError

Lighting = Literal["auto", "flat", "lambert", "lambert_faces"]

# A sun, a fill light and ambient, on the side of each face the camera sees (flat per face, so
# a quad's two triangles show no seam); fog is the per-pixel depth cue.
SUN_DIRECTION = np.array([0.35, 1.0, 0.25], np.float32) / np.linalg.norm([0.35, 1.0, 0.25])
FILL_DIRECTION = np.array([-0.6, 0.2, 0.8], np.float32) / np.linalg.norm([-0.6, 0.2, 0.8])
AMBIENT, SUN, FILL = 0.5, 0.4, 0.3
FOG = 0.025  # brightness lost per metre under "lambert" and "lambert_faces"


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


def nearest_index(out_size: int, in_size: int) -> np.ndarray:
    return np.minimum(
        ((np.arange(out_size) + 0.5) * in_size / out_size).astype(np.int64), in_size - 1
    )


@dataclass(frozen=True, eq=False)
class SurfaceMesh:
    """An indexed triangle mesh with what the renderer shades (arrays read-only by convention).

    ``uvs`` [V, 2] are per vertex (NaN where a vertex has none); ``texture_ids`` [F] index
    ``textures`` (-1: the face has no texture, its ``face_colours`` are used). A textured
    face's colour is ``texture(uv) * face_colours`` (glTF's base colour factor).
    """

    vertices: np.ndarray  # float32 [V, 3], y up
    faces: np.ndarray  # int32 [F, 3]
    face_colours: np.ndarray  # float32 [F, 3] in 0..1
    instance_ids: np.ndarray  # int32 [F], 0 = no label
    labels: Mapping[int, ObjectLabel] = field(default_factory=dict)
    uvs: np.ndarray | None = None  # float32 [V, 2]
    texture_ids: np.ndarray | None = None  # int16/int32 [F]
    textures: tuple[np.ndarray, ...] = ()  # uint8 [H, W, 3] each
    name: str = ""
    normals: np.ndarray | None = None  # float32 [F, 3] the source's own; None: from the winding

    def __post_init__(self) -> None:
        f = len(self.faces)
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3:
            raise ValueError(f"SurfaceMesh.vertices must be [V, 3], got {self.vertices.shape}")
        if self.faces.ndim != 2 or self.faces.shape[1] != 3:
            raise ValueError(f"SurfaceMesh.faces must be [F, 3], got {self.faces.shape}")
        for name in ("face_colours", "instance_ids"):
            if len(getattr(self, name)) != f:
                raise ValueError(f"SurfaceMesh.{name} needs one entry per face ({f})")
        if self.texture_ids is not None and len(self.texture_ids) != f:
            raise ValueError(f"SurfaceMesh.texture_ids needs one entry per face ({f})")
        if self.normals is not None and self.normals.shape != (f, 3):
            raise ValueError(
                f"SurfaceMesh.normals must be [F, 3] ({f} faces), got {self.normals.shape}"
            )

    @property
    def num_faces(self) -> int:
        return int(len(self.faces))

    @property
    def textured(self) -> bool:
        return (
            bool(self.textures)
            and self.texture_ids is not None
            and self.uvs is not None
            and bool((self.texture_ids >= 0).any())
        )

    def triangles(self) -> np.ndarray:
        """float32 [F, 3, 3] corner positions (computed once)."""
        return self._triangles

    def face_normals(self) -> np.ndarray:
        """float32 [F, 3] unit normals: the mesh's own if it has them, else from the winding
        (0 for degenerate faces; computed once)."""
        return self.normals if self.normals is not None else self._normals

    @functools.cached_property
    def _triangles(self) -> np.ndarray:
        return np.ascontiguousarray(self.vertices[self.faces], np.float32)

    @functools.cached_property
    def _normals(self) -> np.ndarray:
        tri = self._triangles.astype(np.float64)
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        length = np.linalg.norm(n, axis=1, keepdims=True)
        return np.where(length > 0, n / np.maximum(length, 1e-30), 0.0).astype(np.float32)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.vertices.min(axis=0), self.vertices.max(axis=0)


class RayCaster:
    """An Embree scene over one :class:`SurfaceMesh` (or any vertices + faces)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        try:
            from embreex import rtcore_scene
            from embreex.mesh_construction import TriangleMesh
        except ImportError as exc:  # pragma: no cover - embreex is a core dependency
            raise MissingExtraError("the Embree ray caster", "pip install embreex") from exc
        self._scene = rtcore_scene.EmbreeScene()
        TriangleMesh(
            scene=self._scene,
            vertices=np.ascontiguousarray(vertices, np.float32),
            indices=np.ascontiguousarray(faces, np.int32),
        )

    def cast(self, origins: np.ndarray, dirs: np.ndarray) -> dict[str, np.ndarray]:
        """First hits: ``primID`` (-1 miss), ``tfar`` (ray parameter), barycentric ``u, v``."""
        o = np.ascontiguousarray(origins, np.float32)
        d = np.ascontiguousarray(dirs, np.float32)
        return self._scene.run(o, d, output=1)


# A hook that scales the brightness of hits (the house world's floor and wall patterns):
# (face index [N], hit points [N, 3]) -> factor [N]; see MeshRenderer's hook_faces.
SurfaceHook = Callable[[np.ndarray, np.ndarray], np.ndarray]


def _pad(a: np.ndarray, fill: float) -> np.ndarray:
    """Append one entry for Embree's miss (primID -1 indexes the last row)."""
    extra = np.full((1, *a.shape[1:]), fill, a.dtype)
    return np.ascontiguousarray(np.concatenate([a, extra]))


@dataclass(frozen=True, eq=False)
class _Rays:
    """Per-pixel ray tables of one camera (shared by every renderer with that camera).

    Trace size: ``x0``, ``z0`` [12 * T * T] are the heading-0 directions' x and z; at heading h
    the world direction is (x0 cos h + z0 sin h, y, z0 cos h - x0 sin h), and ``template``
    [12 * T * T, 3] holds the y components. Shading size (the RGB size): ``select`` picks, per
    view, the trace pixels nearest the RGB pixels (None when the sizes agree).
    """

    x0: np.ndarray
    z0: np.ndarray
    template: np.ndarray
    select: np.ndarray | None


_RAYS: dict[tuple[int, int, float], _Rays] = {}
_POOLS: dict[tuple[int, int], ThreadPoolExecutor] = {}
_LOCK = threading.Lock()


def _rays(trace: int, shade: int, hfov_deg: float) -> _Rays:
    key = (trace, shade, hfov_deg)
    with _LOCK:
        if key not in _RAYS:
            d0 = view_directions(trace, hfov_deg).reshape(-1, 3)
            template = np.zeros_like(d0)
            template[:, 1] = d0[:, 1]
            select = None
            if shade != trace:
                ix = nearest_index(shade, trace)
                select = (ix[:, None] * trace + ix[None, :]).ravel()
            _RAYS[key] = _Rays(
                np.ascontiguousarray(d0[:, 0]), np.ascontiguousarray(d0[:, 2]), template, select
            )
        return _RAYS[key]


def _pool(threads: int) -> ThreadPoolExecutor:
    """Worker threads shared by every renderer; a forked child gets its own (the parent's
    threads do not exist there)."""
    key = (os.getpid(), threads)
    with _LOCK:
        if key not in _POOLS:
            _POOLS[key] = ThreadPoolExecutor(threads, thread_name_prefix="render")
        return _POOLS[key]


def face_light(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lambert light of each face seen from its front (the side its normal points to) and from
    its back: two directional lights and ambient (the house world's lighting)."""

    def lit(n: np.ndarray) -> np.ndarray:
        return (
            AMBIENT
            + SUN * np.maximum(n @ SUN_DIRECTION, 0.0)
            + FILL * np.maximum(n @ FILL_DIRECTION, 0.0)
        ).astype(np.float32)

    return lit(normals), lit(-normals)


class MeshRenderer:
    """Renders panoramas of a :class:`SurfaceMesh` (see the module doc)."""

    def __init__(
        self,
        mesh: SurfaceMesh,
        config: CameraConfig | None = None,
        *,
        lighting: Lighting = "auto",
        surface_hook: SurfaceHook | None = None,
        hook_faces: np.ndarray | None = None,
        caster: RayCaster | None = None,
    ) -> None:
        """``hook_faces`` (bool [F]): the faces ``surface_hook`` changes, so only their hits
        are passed to it (None: every hit)."""
        if lighting not in get_args(Lighting):
            raise ValueError(f"MeshRenderer lighting {lighting!r}: use one of {get_args(Lighting)}")
        self.mesh = mesh
        self.config = c = config or CameraConfig()
        self.lighting: Lighting = (
            ("flat" if mesh.textured else "lambert") if lighting == "auto" else lighting
        )
        self._hook = surface_hook
        self._hook_faces = None if hook_faces is None else _pad(np.asarray(hook_faces, bool), 0)
        self.caster = caster or RayCaster(mesh.vertices, mesh.faces)
        t = self.trace_size = max(c.rgb_size, c.depth_size)
        self._rays = _rays(t, c.rgb_size, float(c.hfov_deg))
        threads = c.threads or min(2, os.cpu_count() or 1)
        self.threads = max(1, min(threads, NUM_VIEWS))
        self._groups = [
            slice(i * NUM_VIEWS // self.threads, (i + 1) * NUM_VIEWS // self.threads)
            for i in range(self.threads)
        ]
        # per view group: ray directions (y fixed, x and z set per heading) and origins, reused:
        # fresh 10 MB arrays per render cost as much again in page faults
        self._buffers = {
            g.start: (
                self._rays.template[g.start * t * t : g.stop * t * t].copy(),
                np.empty(((g.stop - g.start) * t * t, 3), np.float32),
            )
            for g in self._groups
        }
        self._render_lock = threading.Lock()  # the buffers serve one render at a time
        # per view group: each shading pixel's row in the group's trace (None: the same sizes)
        self._to_trace: dict[int, np.ndarray] = {}
        if self._rays.select is not None:
            for g in self._groups:
                rows = np.arange(g.stop - g.start)[:, None] * (t * t) + self._rays.select
                self._to_trace[g.start] = rows.ravel()
        self._depth_index = None if c.depth_size == t else nearest_index(c.depth_size, t)
        self._ids = _pad(mesh.instance_ids.astype(np.int32), 0)
        self._labels = MappingProxyType(dict(mesh.labels))
        # per-face shading inputs in one table, so each hit costs one gather of one row:
        # colour (0..255, 3), then under "lambert" the light from the front and from the
        # back and the normal (3) that tells which side a ray meets
        columns = [mesh.face_colours.astype(np.float32) * np.float32(255.0)]
        if self.lighting == "lambert":
            n = mesh.face_normals()
            front, back = face_light(n)
            columns += [front[:, None], back[:, None], n]
        self._table = _pad(np.concatenate(columns, axis=1).astype(np.float32), 0.0)
        if self.lighting == "lambert_faces":
            self._normals = mesh.face_normals().astype(np.float32)
            self._centroids = mesh.triangles().mean(axis=1).astype(np.float32)
        self._tex_ids = None
        if mesh.textured:
            assert mesh.texture_ids is not None and mesh.uvs is not None
            self._tex_ids = _pad(mesh.texture_ids.astype(np.int32), -1)
            self._textures = [np.ascontiguousarray(t_[..., :3], np.uint8) for t_ in mesh.textures]
            self._face_uv = mesh.uvs.astype(np.float32)[mesh.faces]  # [F, 3, 2]

    @property
    def labels(self) -> Mapping[int, ObjectLabel]:
        """Instance id -> ObjectLabel for every id the mesh can show (read-only)."""
        return self._labels

    def close(self) -> None:
        """Nothing to release (the worker threads are shared); kept for ``with`` blocks."""

    def __enter__(self) -> MeshRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def render(self, position: Sequence[float], heading: float) -> Panorama:
        """The panorama at a floor position ``(x, y, z)`` (y the floor height) or ``(x, z)``."""
        cfg = self.config
        if len(position) == 2:
            x, y, z = float(position[0]), 0.0, float(position[1])
        else:
            x, y, z = (float(v) for v in position)
        eye = np.array([x, y + cfg.camera_height, z], np.float32)
        r, dsz = cfg.rgb_size, cfg.depth_size
        rgb = np.empty((NUM_VIEWS, r, r, 3), np.uint8)
        depth = np.empty((NUM_VIEWS, dsz, dsz), np.float32)
        sem = np.empty((NUM_VIEWS, dsz, dsz), np.int32) if cfg.semantic else None
        c, s = math.cos(heading), math.sin(heading)
        lit = self._lit_faces(eye) if self.lighting == "lambert_faces" else None
        jobs = [(g, eye, c, s, lit, rgb, depth, sem) for g in self._groups]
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
        lit: np.ndarray | None,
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
        dirs, origins = self._buffers[views.start]
        x0, z0 = rays.x0[lo:hi], rays.z0[lo:hi]
        cs, sn = np.float32(c), np.float32(s)
        dirs[:, 0] = x0 * cs + z0 * sn
        dirs[:, 2] = z0 * cs - x0 * sn
        for k in range(3):  # per column: numpy's broadcast of a 3-vector is 5x slower
            origins[:, k] = eye[k]
        res = self.caster.cast(origins, dirs)
        prim, tfar = res["primID"], res["tfar"]
        tt = np.where(prim >= 0, tfar, np.float32(0.0))
        d = np.minimum(tt, np.float32(cfg.max_depth)).reshape(nv, t, t)
        if self._depth_index is not None:
            ix = self._depth_index
            d = d[:, ix][:, :, ix]
        depth_out[views] = d
        if sem_out is not None:
            ids = np.take(self._ids, prim).reshape(nv, t, t)
            if self._depth_index is not None:
                ids = ids[:, self._depth_index][:, :, self._depth_index]
            sem_out[views] = ids
        u, v = res["u"], res["v"]
        to_trace = self._to_trace.get(views.start)
        if to_trace is not None:
            prim, tt = np.take(prim, to_trace), np.take(tt, to_trace)
            if self._tex_ids is not None:
                u, v = np.take(u, to_trace), np.take(v, to_trace)
        r = cfg.rgb_size
        rgb_out[views] = self._shade(eye, dirs, to_trace, tt, prim, u, v, lit).reshape(nv, r, r, 3)

    def _lit_faces(self, eye: np.ndarray) -> np.ndarray:
        """[F + 1, 3] lit colour (0..255) of every face seen from ``eye`` (last row: a miss).

        A planar face is seen from one side only, so which side faces the camera (and is
        lit) is one test per face.
        """
        n = self._normals
        towards = np.einsum("ij,ij->i", n, self._centroids - eye) < 0  # normal faces the eye
        nf = np.where(towards[:, None], n, -n)
        light = (
            AMBIENT
            + SUN * np.maximum(nf @ SUN_DIRECTION, 0.0)
            + FILL * np.maximum(nf @ FILL_DIRECTION, 0.0)
        )
        out = np.zeros((len(n) + 1, 3), np.float32)
        out[:-1] = self._table[:-1, :3] * light[:, None]
        return out

    def _surface_colour(
        self, rows: np.ndarray, prim: np.ndarray, u: np.ndarray, v: np.ndarray
    ) -> np.ndarray:
        """Base colour 0..255 of each hit: the face colour, times the texture where it has one."""
        img = np.ascontiguousarray(rows[:, :3])
        if self._tex_ids is None:
            return img
        tex = np.take(self._tex_ids, prim)
        for k, texture in enumerate(self._textures):
            sel = np.flatnonzero(tex == k)
            if not len(sel):
                continue
            f = np.take(prim, sel)
            w1, w2 = np.take(u, sel)[:, None], np.take(v, sel)[:, None]
            uv = np.take(self._face_uv, f, axis=0)
            st = uv[:, 0] * (1.0 - w1 - w2) + uv[:, 1] * w1 + uv[:, 2] * w2
            h, w = texture.shape[:2]
            # (0, 0) is the image's top-left corner (glTF); REPEAT wrapping
            col = np.floor(np.mod(st[:, 0], 1.0) * w).astype(np.int64) % w
            row = np.floor(np.mod(st[:, 1], 1.0) * h).astype(np.int64) % h
            ok = np.isfinite(st).all(axis=1)
            texel = texture[row[ok], col[ok]].astype(np.float32) * np.float32(1.0 / 255.0)
            img[sel[ok]] *= texel
        return img

    def _shade(
        self,
        eye: np.ndarray,
        dirs: np.ndarray,
        to_trace: np.ndarray | None,
        tt: np.ndarray,
        prim: np.ndarray,
        u: np.ndarray,
        v: np.ndarray,
        lit: np.ndarray | None,
    ) -> np.ndarray:
        """RGB 0..255 of the shading pixels; ``dirs`` are the trace's ray directions and
        ``to_trace`` each shading pixel's row in them (None: the same pixels)."""
        if lit is not None:  # "lambert_faces": colour x face light, then fog
            img = np.take(lit, prim, axis=0)
            light = np.minimum(tt, np.float32(10.0))
            light *= np.float32(-FOG)
            light += np.float32(1.0)
            self._apply_hook(light, eye, dirs, to_trace, tt, prim)
            img *= light[:, None]
            np.clip(img, 0.0, 255.0, out=img)
            return img.astype(np.uint8)
        rows = np.take(self._table, prim, axis=0)
        img = self._surface_colour(rows, prim, u, v)
        if self.lighting == "lambert":
            if to_trace is not None:
                dirs = np.take(dirs, to_trace, axis=0)
                to_trace = None
            # the ray meets a face's front when it runs against the face's normal
            dn = rows[:, 5] * dirs[:, 0]
            dn += rows[:, 6] * dirs[:, 1]
            dn += rows[:, 7] * dirs[:, 2]
            light = np.where(dn < 0, rows[:, 3], rows[:, 4])
            light *= 1.0 - np.float32(FOG) * np.minimum(tt, np.float32(10.0))
        else:
            light = np.ones(len(prim), np.float32)
        self._apply_hook(light, eye, dirs, to_trace, tt, prim)
        img *= light[:, None]
        np.clip(img, 0.0, 255.0, out=img)
        img += 0.5
        return img.astype(np.uint8)

    def _apply_hook(
        self,
        light: np.ndarray,
        eye: np.ndarray,
        dirs: np.ndarray,
        to_trace: np.ndarray | None,
        tt: np.ndarray,
        prim: np.ndarray,
    ) -> None:
        """Scale ``light`` in place by the surface hook's factor at its faces' hits."""
        if self._hook is None:
            return
        on = prim >= 0 if self._hook_faces is None else np.take(self._hook_faces, prim)
        hit = np.flatnonzero(on)
        if len(hit):
            rows = hit if to_trace is None else np.take(to_trace, hit)
            pts = eye + np.take(dirs, rows, axis=0) * np.take(tt, hit)[:, None]
            light[hit] *= self._hook(np.take(prim, hit), pts)


__all__ = [
    "CameraConfig",
    "Lighting",
    "MeshRenderer",
    "RayCaster",
    "SurfaceHook",
    "SurfaceMesh",
    "face_light",
    "nearest_index",
    "view_directions",
]
