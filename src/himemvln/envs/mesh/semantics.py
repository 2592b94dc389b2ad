"""Semantic labels of scene meshes from their annotation files (no habitat-sim needed).

Found next to the scene mesh, per dataset:

* Matterport3D (Habitat's ``mp3d/{scan}/``): ``{scan}.house`` (ASCII 1.1: the ``C`` lines are
  categories, ``O`` lines objects with their region, ``R`` lines regions with a room label
  code) and ``{scan}_semantic.ply``, whose faces carry ``object_id``: the object index of the
  ``.house`` file, which is also the id habitat-sim's semantic camera reports.
* HM3D: ``{name}.semantic.txt`` (a header line, then ``id,HEXCOLOUR,"category",region``) and
  ``{name}.semantic.glb``, whose surface colour of each face is its object's colour.
* Replica: ``habitat/info_semantic.json`` (``objects`` with ``id`` and ``class_name``) and
  ``habitat/mesh_semantic.ply`` with ``object_id`` per face.

The annotated mesh is a different triangulation from the one rendered, so each rendered face
takes the id of the nearest annotated face (by centroid). The annotated mesh's frame is
matched to the rendered one by its bounds (Habitat's Matterport ``_semantic.ply`` is z-up
while the ``.glb`` is y-up), trying both axis conventions.
"""

from __future__ import annotations

import csv
import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from himemvln.core import ObjectLabel
from himemvln.envs.habitat.labels import clean_category, mp3d_room_from_code
from himemvln.envs.mesh.loader import load_surface_mesh, z_up_to_y_up
from himemvln.envs.raycast import SurfaceMesh
from himemvln.errors import EnvError

logger = logging.getLogger(__name__)

CategoryMapping = Literal["mpcat40", "raw"]


@dataclass(frozen=True)
class SemanticSources:
    """The annotation files of one scene: labels plus the mesh whose faces carry the ids."""

    kind: Literal["mp3d", "hm3d", "replica"]
    labels_file: Path
    mesh_file: Path


def find_semantic_sources(scene: Path) -> SemanticSources | None:
    """The annotation files next to a scene mesh, or None when it has none."""
    d = scene.parent
    stem = scene.name.split(".")[0]
    candidates = [
        SemanticSources("mp3d", d / f"{stem}.house", d / f"{stem}_semantic.ply"),
        SemanticSources("hm3d", d / f"{stem}.semantic.txt", d / f"{stem}.semantic.glb"),
        SemanticSources(
            "replica", d / "habitat" / "info_semantic.json", d / "habitat" / "mesh_semantic.ply"
        ),
    ]
    for c in candidates:
        if c.labels_file.is_file() and c.mesh_file.is_file():
            return c
        if c.labels_file.is_file() != c.mesh_file.is_file():
            have, lack = (
                (c.labels_file, c.mesh_file)
                if c.labels_file.is_file()
                else (c.mesh_file, c.labels_file)
            )
            logger.warning("%s: found %s but not %s; no labels from it", scene, have, lack)
    return None


# -- label files -------------------------------------------------------------------------------


def parse_house_file(path: Path, mapping: CategoryMapping = "mpcat40") -> dict[int, ObjectLabel]:
    """``{object index: ObjectLabel(category, room, index)}`` of a Matterport ``.house`` file.

    Categories are mpcat40 names by default (habitat-sim's ``category.name()``), or the raw
    annotation names (``'#'`` stands for a space in the file). The room is the object's
    region's label code as a room word.
    """
    text = path.read_text(encoding="utf-8", errors="replace").splitlines()
    if not text or not text[0].startswith("ASCII"):
        raise EnvError(f"{path}: not a Matterport .house file (expected the 'ASCII 1.1' header)")
    categories: dict[int, str] = {}
    rooms: dict[int, str | None] = {}
    objects: list[tuple[int, int, int]] = []
    for lineno, line in enumerate(text[1:], start=2):
        tok = line.split()
        if not tok:
            continue
        try:
            if tok[0] == "C":  # C index mapping_index mapping_name mpcat40_index mpcat40_name
                name = tok[3] if mapping == "raw" else tok[5]
                categories[int(tok[1])] = clean_category(name)
            elif tok[0] == "R":  # R index level 0 0 label ...
                rooms[int(tok[1])] = mp3d_room_from_code(tok[5])
            elif tok[0] == "O":  # O index region category ...
                objects.append((int(tok[1]), int(tok[2]), int(tok[3])))
        except (IndexError, ValueError) as exc:
            raise EnvError(f"{path}:{lineno}: malformed {tok[0]} line ({exc})") from exc
    labels: dict[int, ObjectLabel] = {}
    for index, region, category in objects:
        category_name = categories.get(category)
        if category_name:
            labels[index] = ObjectLabel(category_name, rooms.get(region), index)
    return labels


def parse_hm3d_semantics(path: Path) -> tuple[dict[int, int], dict[int, ObjectLabel]]:
    """(colour 0xRRGGBB -> id, id -> ObjectLabel) of an HM3D ``.semantic.txt`` file."""
    colours: dict[int, int] = {}
    labels: dict[int, ObjectLabel] = {}
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    for lineno, row in enumerate(csv.reader(lines[1:]), start=2):
        if not row:
            continue
        try:
            inst, colour, name = int(row[0]), int(row[1], 16), row[2]
        except (IndexError, ValueError) as exc:
            raise EnvError(
                f'{path}:{lineno}: expected id,HEXCOLOUR,"category",region ({exc})'
            ) from exc
        colours[colour] = inst
        if name.strip():
            labels[inst] = ObjectLabel(clean_category(name), None, inst)
    return colours, labels


def parse_replica_info(path: Path) -> dict[int, ObjectLabel]:
    """``{object id: ObjectLabel(class_name)}`` of a Replica ``info_semantic.json``."""
    try:
        info = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise EnvError(f"{path}: cannot read Replica semantics ({exc})") from exc
    labels = {}
    for obj in info.get("objects", []):
        name = obj.get("class_name")
        if name and isinstance(obj.get("id"), int):
            labels[obj["id"]] = ObjectLabel(clean_category(name), None, obj["id"])
    return labels


# -- annotated meshes --------------------------------------------------------------------------


def _ply_face_ids(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices, faces, object_id per face) of a semantic ``.ply`` (in its own frame)."""
    import trimesh

    mesh = trimesh.load(path, process=False)
    if not isinstance(mesh, trimesh.Trimesh):
        raise EnvError(f"{path}: not one triangle mesh (read as {type(mesh).__name__})")
    raw = mesh.metadata.get("_ply_raw", {}).get("face", {}).get("data")
    names = getattr(getattr(raw, "dtype", None), "names", None) or ()
    if "object_id" not in names:
        raise EnvError(f"{path}: the faces carry no 'object_id' property")
    return (
        np.asarray(mesh.vertices, np.float64),
        np.asarray(mesh.faces, np.int64),
        np.asarray(raw["object_id"], np.int64).ravel(),
    )


def _colour_face_ids(mesh: SurfaceMesh, colours: dict[int, int]) -> np.ndarray:
    """Ids of an HM3D semantic mesh's faces from their colour (texture at the face centre)."""
    rgb = mesh.face_colours.copy()
    if mesh.textured:
        assert mesh.uvs is not None and mesh.texture_ids is not None
        centre_uv = mesh.uvs[mesh.faces].mean(axis=1)
        for k, tex in enumerate(mesh.textures):
            sel = np.flatnonzero(mesh.texture_ids == k)
            h, w = tex.shape[:2]
            st = np.nan_to_num(centre_uv[sel])
            col = (np.floor(np.mod(st[:, 0], 1.0) * w).astype(np.int64)) % w
            row = (np.floor(np.mod(st[:, 1], 1.0) * h).astype(np.int64)) % h
            rgb[sel] = tex[row, col] / 255.0
    q = np.clip(np.rint(rgb * 255.0), 0, 255).astype(np.int64)
    key = (q[:, 0] << 16) | (q[:, 1] << 8) | q[:, 2]
    uniq, inverse = np.unique(key, return_inverse=True)
    ids = np.array([colours.get(int(c), -1) for c in uniq], np.int64)
    return ids[inverse.ravel()]


def _bounds_overlap(a: np.ndarray, b: tuple[np.ndarray, np.ndarray]) -> float:
    """Intersection over union of the bounding boxes of points ``a`` and box ``b``."""
    lo, hi = np.maximum(a.min(0), b[0]), np.minimum(a.max(0), b[1])
    inter = float(np.prod(np.clip(hi - lo, 0, None)))
    vol_a = float(np.prod(a.max(0) - a.min(0)))
    vol_b = float(np.prod(b[1] - b[0]))
    return inter / max(vol_a + vol_b - inter, 1e-12)


def transfer_face_ids(
    target: SurfaceMesh, vertices: np.ndarray, faces: np.ndarray, face_ids: np.ndarray
) -> np.ndarray:
    """Each target face takes the id of the nearest source face (by centroid); the source is
    first put in the target's frame (as is, or z-up -> y-up, whichever bounds agree best)."""
    from scipy.spatial import cKDTree

    bounds = target.bounds()
    options = [vertices, z_up_to_y_up(vertices)]
    best = max(options, key=lambda v: _bounds_overlap(v, bounds))
    src = best[faces].mean(axis=1)
    dst = target.triangles().astype(np.float64).mean(axis=1)
    _, nearest = cKDTree(src).query(dst, k=1, workers=-1)
    return np.asarray(face_ids, np.int64)[nearest].astype(np.int32)


def scene_semantics(
    target: SurfaceMesh, sources: SemanticSources, *, mapping: CategoryMapping = "mpcat40"
) -> tuple[np.ndarray, dict[int, ObjectLabel]]:
    """(instance id per target face, id -> label) from a scene's annotation files.

    Panorama ids are the annotation ids plus one, so that 0 keeps meaning "nothing" (a miss,
    or a face no annotation covers); each label's ``instance`` is the annotation's own id.
    """
    if sources.kind == "mp3d":
        labels = parse_house_file(sources.labels_file, mapping)
        v, f, ids = _ply_face_ids(sources.mesh_file)
    elif sources.kind == "replica":
        labels = parse_replica_info(sources.labels_file)
        v, f, ids = _ply_face_ids(sources.mesh_file)
    else:
        colours, labels = parse_hm3d_semantics(sources.labels_file)
        sem = load_surface_mesh(sources.mesh_file)
        v, f = sem.vertices.astype(np.float64), sem.faces.astype(np.int64)
        ids = _colour_face_ids(sem, colours)
    face_ids = transfer_face_ids(target, v, f, ids).astype(np.int64)
    face_ids = np.where(np.isin(face_ids, list(labels)), face_ids + 1, 0).astype(np.int32)
    shifted = {k + 1: lab for k, lab in labels.items()}
    return face_ids, shifted


__all__ = [
    "SemanticSources",
    "find_semantic_sources",
    "parse_hm3d_semantics",
    "parse_house_file",
    "parse_replica_info",
    "scene_semantics",
    "transfer_face_ids",
]
