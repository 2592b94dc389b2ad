"""The house world's look on the shared renderer (:mod:`himemvln.envs.raycast`): a house mesh
as a :class:`SurfaceMesh` and its floor and wall patterns (tiles, wood, carpet, stripes,
checker) as the renderer's :data:`SurfaceHook`, lit with ``"lambert_faces"``."""

from __future__ import annotations

import numpy as np

from himemvln.envs.house.mesh import PATTERN_IDS, HouseMesh
from himemvln.envs.raycast import CameraConfig, MeshRenderer, SurfaceMesh


def house_renderer(mesh: HouseMesh, config: CameraConfig | None = None) -> MeshRenderer:
    """The renderer of one house: its patterns on the house world's lighting."""
    return MeshRenderer(
        surface_mesh(mesh),
        config,
        lighting="lambert_faces",
        surface_hook=HousePatterns(mesh),
        hook_faces=mesh.patterns != 0,
    )


def surface_mesh(mesh: HouseMesh) -> SurfaceMesh:
    """The house's triangle soup as a SurfaceMesh (three vertices per face, its own normals)."""
    f = mesh.num_faces
    return SurfaceMesh(
        np.ascontiguousarray(mesh.triangles.reshape(-1, 3), np.float32),
        np.arange(3 * f, dtype=np.int32).reshape(f, 3),
        mesh.colours,
        mesh.instance_ids,
        dict(mesh.labels),
        name=mesh.house_id,
        normals=mesh.normals,
    )


class HousePatterns:
    """The :data:`SurfaceHook` of a house: brightness of each hit from its face's pattern.

    A horizontal face's pattern runs in world (x, z); a vertical one's along the wall (x for
    walls along x, else z) and up (y).
    """

    def __init__(self, mesh: HouseMesh) -> None:
        n = mesh.normals
        self._pattern = mesh.patterns
        self._scale = mesh.pattern_scales.astype(np.float32)
        self._horizontal = np.abs(n[:, 1]) > 0.5
        self._along_x = self._horizontal | (np.abs(n[:, 2]) >= np.abs(n[:, 0]))

    def __call__(self, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
        pat = np.take(self._pattern, faces)
        if pat.all():  # the renderer passes only patterned faces' hits (hook_faces)
            return self._factor(faces, pat, points)
        factor = np.ones(len(faces), np.float32)
        some = np.flatnonzero(pat)
        factor[some] = self._factor(faces[some], pat[some], points[some])
        return factor

    def _factor(self, faces: np.ndarray, pat: np.ndarray, points: np.ndarray) -> np.ndarray:
        u = np.where(np.take(self._along_x, faces), points[:, 0], points[:, 2])
        v = np.where(np.take(self._horizontal, faces), points[:, 2], points[:, 1])
        return pattern_factor(pat, np.take(self._scale, faces), u, v)


def _hash01(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Deterministic per-cell noise in [0, 1) from two integer lattice coordinates."""
    h = (a.astype(np.int64) * 73856093) ^ (b.astype(np.int64) * 19349663)
    h = (h ^ (h >> 13)) * 1274126177
    h = h ^ (h >> 16)
    return ((h & 0xFFFF).astype(np.float32)) / 65536.0


def pattern_factor(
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


__all__ = ["CameraConfig", "HousePatterns", "house_renderer", "pattern_factor", "surface_mesh"]
