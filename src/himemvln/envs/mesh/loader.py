"""Scene meshes (``.glb``/``.gltf``, ``.ply``, ``.obj``) into a :class:`SurfaceMesh`.

Everything trimesh reads: the scene graph is flattened (each node's transform applied), and
each geometry's look is kept: a texture with its UVs and base colour factor (glTF PBR or OBJ
materials), vertex colours (averaged per face), face colours, or a plain grey.

A texture must be one: an image of one colour (trimesh fills in a 2 x 2 grey placeholder for a
file with UVs but no image, e.g. a PLY with ``s, t`` columns) becomes that colour on the faces,
so the mesh counts as untextured and automatic lighting shades its geometry (see
:func:`is_constant_image`).

Axes: the world is y-up (Habitat's frame, the R2R-CE coordinates', and glTF's). Some files
are z-up: habitat-sim loads a ``.glb`` stage as z-up unless told otherwise (Matterport3D's
Habitat ``.glb`` files are, and it turns them), as are the raw Matterport ``.obj``/``.ply`` and
Replica's ``mesh.ply``. ``up_axis="z"`` maps such a file's (x, y, z) to (x, z, -y), the
rotation habitat-sim applies; the mesh env can also tell the axis from an episode's start.

Instance ids: a geometry whose glTF ``extras`` carry ``instance_id`` (the house world's
``export_glb`` writes them, with the id -> label table in the scene's ``extras["labels"]``)
gives that id to its faces. Other scenes get their ids from their annotation files
(:mod:`.semantics`).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from himemvln.core import ObjectLabel
from himemvln.envs.raycast import SurfaceMesh
from himemvln.errors import EnvError

logger = logging.getLogger(__name__)

UpAxis = Literal["y", "z"]
MESH_SUFFIXES = (".glb", ".gltf", ".ply", ".obj")
GREY = (0.7, 0.7, 0.7)


def z_up_to_y_up(vertices: np.ndarray) -> np.ndarray:
    """(x, y, z) z-up -> (x, z, -y) y-up: a rotation of -90 degrees about x."""
    v = np.asarray(vertices)
    return np.stack([v[:, 0], v[:, 2], -v[:, 1]], axis=1)


def turn_z_up(mesh: SurfaceMesh) -> SurfaceMesh:
    """A mesh read with y up whose file is z-up, turned to y-up (its normals, if any, too)."""
    normals = None if mesh.normals is None else z_up_to_y_up(mesh.normals).astype(np.float32)
    return replace(mesh, vertices=z_up_to_y_up(mesh.vertices).astype(np.float32), normals=normals)


def _as_rgb_image(image: Any) -> np.ndarray | None:
    if image is None:
        return None
    try:
        arr = np.asarray(image.convert("RGB") if hasattr(image, "convert") else image)
    except Exception:  # noqa: BLE001 - an unreadable texture falls back to the base colour
        return None
    if arr.ndim == 2:
        arr = np.repeat(arr[..., None], 3, axis=2)
    if arr.ndim != 3 or arr.shape[2] < 3 or arr.shape[0] == 0 or arr.shape[1] == 0:
        return None
    return np.ascontiguousarray(arr[..., :3].astype(np.uint8))


def _rgb01(c: Any) -> np.ndarray | None:
    if c is None:
        return None
    arr = np.asarray(c).ravel()
    if arr.size < 3:
        return None
    rgb = arr[:3].astype(np.float64)
    if arr.dtype.kind in "ui" or rgb.max() > 1.0:
        rgb = rgb / 255.0
    return np.clip(rgb, 0.0, 1.0).astype(np.float32)


def _factor_rgb(material: Any, textured: bool) -> np.ndarray:
    """The colour a face's texture is multiplied by, or its colour when it has no texture:
    glTF's ``baseColorFactor`` (default white); an OBJ material's ``Kd`` when untextured."""
    if material is not None and hasattr(material, "baseColorFactor"):
        rgb = _rgb01(material.baseColorFactor)
        return rgb if rgb is not None else np.ones(3, np.float32)
    if textured or material is None:
        return np.ones(3, np.float32)
    for name in ("diffuse", "main_color"):
        rgb = _rgb01(getattr(material, name, None))
        if rgb is not None:
            return rgb
    return np.ones(3, np.float32)


def is_constant_image(image: np.ndarray, tolerance: int = 2) -> bool:
    """Whether an RGB image is one colour (every channel within ``tolerance`` levels): a
    placeholder, not a texture (it carries no structure a view could show)."""
    flat = image.reshape(-1, image.shape[-1]).astype(np.int16)
    return bool((flat.max(axis=0) - flat.min(axis=0) <= tolerance).all())


class _Textures:
    """Texture images shared between geometries (by identity), indexed in load order;
    one-colour images are not kept (``constant`` holds their colour instead)."""

    def __init__(self) -> None:
        self.images: list[np.ndarray] = []
        self._index: dict[int, int] = {}
        self.constant: dict[int, np.ndarray] = {}  # image id -> its colour (0..1)
        self.placeholders = 0

    def add(self, image: Any) -> int:
        """The image's texture index; -1 when unreadable or of one colour (see ``colour``)."""
        key = id(image)
        if key in self._index:
            return self._index[key]
        if key in self.constant:
            return -1
        arr = _as_rgb_image(image)
        if arr is None:
            return -1
        if is_constant_image(arr):
            self.constant[key] = arr.reshape(-1, 3).mean(axis=0).astype(np.float32) / 255.0
            self.placeholders += 1
            return -1
        self._index[key] = len(self.images)
        self.images.append(arr)
        return self._index[key]

    def colour(self, image: Any) -> np.ndarray | None:
        """The colour of a one-colour image added before (None for any other)."""
        return self.constant.get(id(image))


def _geometry_look(geom: Any, textures: _Textures) -> tuple[np.ndarray, np.ndarray | None, int]:
    """(face colours [F, 3], per-vertex uv or None, texture index or -1) of one geometry."""
    f = len(geom.faces)
    visual: Any = getattr(geom, "visual", None)
    kind = getattr(visual, "kind", None)
    if kind == "texture":
        material = getattr(visual, "material", None)
        image = getattr(material, "baseColorTexture", None) or getattr(material, "image", None)
        uv = getattr(visual, "uv", None)
        tex = -1
        if image is not None and uv is not None and len(uv) == len(geom.vertices):
            tex = textures.add(image)
        uvs = np.asarray(uv, np.float32) if tex >= 0 else None
        factor = _factor_rgb(material, tex >= 0)
        constant = textures.colour(image) if image is not None else None
        if constant is not None:  # a placeholder: its colour, times glTF's base colour factor
            factor = _factor_rgb(material, True) * constant
        if uvs is not None:
            # trimesh flips glTF's V on load (v' = 1 - v, OpenGL convention); undo it so
            # row = v * height with row 0 at the image's top
            uvs = np.stack([uvs[:, 0], 1.0 - uvs[:, 1]], axis=1)
        return np.tile(factor, (f, 1)), uvs, tex
    if kind == "vertex":
        vc = np.asarray(visual.vertex_colors, np.float32)[:, :3] / 255.0
        return vc[np.asarray(geom.faces)].mean(axis=1), None, -1
    if kind == "face":
        return np.asarray(visual.face_colors, np.float32)[:, :3] / 255.0, None, -1
    return np.tile(np.asarray(GREY, np.float32), (f, 1)), None, -1


def _labels_from_extras(table: Any) -> dict[int, ObjectLabel]:
    labels: dict[int, ObjectLabel] = {}
    if not isinstance(table, Mapping):
        return labels
    for key, value in table.items():
        try:
            inst = int(key)
        except (TypeError, ValueError):
            continue
        if isinstance(value, Mapping) and value.get("category"):
            labels[inst] = ObjectLabel(
                str(value["category"]), value.get("room"), value.get("instance")
            )
    return labels


def load_surface_mesh(path: str | Path, *, up_axis: UpAxis = "y") -> SurfaceMesh:
    """Read a scene mesh file into one :class:`SurfaceMesh` (see the module doc)."""
    import trimesh

    path = Path(path)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise EnvError(f"{path}: not a scene mesh; expected one of {', '.join(MESH_SUFFIXES)}")
    if not path.is_file():
        raise EnvError(f"{path}: no such scene mesh file")
    if up_axis not in ("y", "z"):
        raise EnvError(f"up_axis must be 'y' or 'z', got {up_axis!r}")
    try:
        scene = trimesh.load(path, force="scene", process=False)
    except Exception as exc:  # noqa: BLE001 - trimesh raises many kinds on a bad file
        raise EnvError(f"{path}: cannot read the mesh ({type(exc).__name__}: {exc})") from exc
    assert isinstance(scene, trimesh.Scene)  # force="scene"
    textures = _Textures()
    verts, faces, colours, ids, uvs, tex_ids = [], [], [], [], [], []
    offset = 0
    for node in scene.graph.nodes_geometry:
        transform, gname = scene.graph[node]
        geom = scene.geometry.get(gname)
        if geom is None or not hasattr(geom, "faces") or len(geom.faces) == 0:
            continue
        v = trimesh.transform_points(np.asarray(geom.vertices, np.float64), transform)
        fc, uv, tex = _geometry_look(geom, textures)
        f = np.asarray(geom.faces, np.int64)
        verts.append(v)
        faces.append(f + offset)
        colours.append(fc)
        inst = geom.metadata.get("instance_id") if isinstance(geom.metadata, dict) else None
        ids.append(np.full(len(f), int(inst) if inst is not None else 0, np.int32))
        uvs.append(uv if uv is not None else np.full((len(v), 2), np.nan, np.float32))
        tex_ids.append(np.full(len(f), tex, np.int32))
        offset += len(v)
    if not faces:
        raise EnvError(f"{path}: the file holds no triangles")
    vertices = np.concatenate(verts)
    if up_axis == "z":
        vertices = z_up_to_y_up(vertices)
    textured = any((t >= 0).any() for t in tex_ids)
    labels = _labels_from_extras(scene.metadata.get("labels") if scene.metadata else None)
    mesh = SurfaceMesh(
        vertices=np.ascontiguousarray(vertices, np.float32),
        faces=np.ascontiguousarray(np.concatenate(faces), np.int32),
        face_colours=np.ascontiguousarray(np.concatenate(colours), np.float32),
        instance_ids=np.concatenate(ids),
        labels=labels,
        uvs=np.concatenate(uvs).astype(np.float32) if textured else None,
        texture_ids=np.concatenate(tex_ids) if textured else None,
        textures=tuple(textures.images),
        name=path.name,
    )
    if textures.placeholders:
        logger.warning(
            "%s: %d one-colour texture image(s) (a placeholder where the file has "
            "UVs but no image) used as plain colours: the mesh renders untextured",
            path.name,
            textures.placeholders,
        )
    logger.info(
        "%s: %d faces, %d textures, %d labels",
        path.name,
        mesh.num_faces,
        len(mesh.textures),
        len(labels),
    )
    return mesh


__all__ = [
    "MESH_SUFFIXES",
    "UpAxis",
    "is_constant_image",
    "load_surface_mesh",
    "turn_z_up",
    "z_up_to_y_up",
]
