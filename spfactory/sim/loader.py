"""User-provided scenes as SceneSpecs: HSSD / Habitat scene datasets, and GLB/OBJ meshes listed in a JSON.

Both formats become the same SceneSpec (`spfactory.sim.scene`): the building shell split into
floor, walls and ceiling; every placed mesh classified by its category as a receptacle (its
upward surfaces found in the mesh), an object of the 9 categories (static, on the receptacle
it stands on) or clutter. World frame: z up, metres, the floor moved to z = 0.

HSSD / Habitat (source `habitat_scenes`)
---------------------------------------
A dataset folder as hssd-hab ships it (the fields read are listed; others are ignored)::

    <root>/scenes/<name>.scene_instance.json
        stage_instance: {template_name: "stages/<name>", translation?, rotation?}
        translation_origin?: "asset_local" (HSSD) | "COM"
        object_instances: [{template_name, translation?, rotation?, non_uniform_scale?,
                            uniform_scale?, translation_origin?, motion_type?}]
        articulated_object_instances: NOT loaded (URDF objects: cabinets, fridges); a warning
            says how many were left out, and their space stays empty.
    <root>/stages/<name>.stage_config.json   {render_asset: "<name>.glb", up?, front?}
    <root>/objects/**/<template>.object_config.json   {render_asset, up?, front?, semantic_id?}
    <root>/semantics/objects.csv   columns `id` (= template name) and `main_category`

- Habitat is Y-up (gravity -Y): a Habitat point (x, y, z) is (x, -z, y) here, so a rotation
  about Habitat's Y by an angle is the same yaw about our z.
- `rotation` is a unit quaternion [w, x, y, z]; `translation` in metres; a placed asset is
  world = T(translation) R(rotation) S(non_uniform_scale x uniform_scale) O(up, front) asset,
  where O turns the asset's `up`/`front` (default [0, 1, 0] / [0, 0, -1]) to Habitat's.
  With `translation_origin` "COM" the translation places the asset's bounding-box centre
  (Habitat's centre of mass, approximated) instead of its origin.
- `template_name` resolves to `objects/**/<name>.object_config.json` (its `render_asset`
  next to it), or names a .glb/.gltf/.obj file under the root directly.
- Categories, first match wins: `category_map` (keyed by template name or raw category), the
  metadata CSV's category column for the template (decomposed parts `<id>_part_<n>` use the
  row of `<id>`), the object config's `semantic_id` through `semantics/*semantic_lexicon.json`
  ({"classes": [{"name", "id"}]}). Nothing found: clutter.
- `motion_type` is ignored: every body is static, objects stay where the scene put them.
- Lighting: the scene's `default_lighting` is not read; every scene gets DEFAULT_LIGHTING.

Plain format (source `mesh_scenes`): one JSON file per scene
------------------------------------------------------------
::

    {
      "scene_id": "living-1",               // optional; default: the file name without .json
      "up": "z",                            // "z" or "y": the up axis of the poses AND the meshes
      "structure": [{"mesh": "shell.glb", "label": "auto"}],   // label: auto|floor|wall|ceiling
      "instances": [{"mesh": "meshes/table.obj", "category": "table",
                     "translation": [1.2, 1.6, 0.0], "yaw_deg": 90, "scale": 1.0}],
      "lighting": {"ambient": [0.35, 0.35, 0.35],                          // optional
                   "lights": [{"kind": "point", "vector": [2, 1.5, 2.2], "color": [0.8, 0.8, 0.7]}]}
    }

(`//` comments explain; they are not JSON.) Mesh paths are relative to the JSON file. Every structure and instance entry takes
`translation` ([0, 0, 0]), either `yaw_deg` (about the up axis) or `rotation` ([w, x, y, z]),
and `scale` (a number or [sx, sy, sz]); world = T R S mesh. Structure with label `auto` is
split like a Habitat stage; a label names the whole mesh. Light vectors are in the file's
frame (directions for "directional", positions for "point").

Shared rules
------------
- Structure: upward faces (cos > 0.9) near the shell's bottom give the floor level (the height
  with the most such area); faces at or below it are floor, downward faces near the top give
  the ceiling, the rest is walls; each is split into connected pieces (one convex collision hull
  each). The room extent is the floor faces' xy bounds, the wall height the ceiling's (else the
  shell's top). Less than 0.5 m2 of floor: SceneLoadError("no navigable floor ...").
- Categories are lower-cased, `_`/`-` read as spaces; receptacles go through catalog
  RECEPTACLE_ALIASES, objects through OBJECT_ALIASES below.
- Receptacle surfaces: upward faces grouped by height (2 cm) and by connectivity, each piece's
  axis-aligned world rectangle (at least 0.01 m2 of faces, 8 cm a side); a piece covered by a
  downward face of the same receptacle above it (half its rectangle or more) gets that
  `clearance`. A receptacle with no such surface is kept as clutter.
- An object stands on the surface (a receptacle's, or the floor at z = 0 inside the room) whose
  height is within 3 cm of its bottom and whose rectangle holds its centre; the closest in
  height wins. On no surface, or on one that is not valid
  for its category (catalog VALID_RECEPTACLES), it stays in the scene as static clutter and is
  reported (`problems`, keys `<scene>-o<id:02d>`). Objects of categories the recipe does not
  ask for are clutter, not reported. Object ids count the objects of wanted categories in file
  order, reported ones included, so keys do not move when a placement is fixed.
- Any mesh that is missing, damaged, truncated, or references a missing texture / material
  library makes the whole scene a SceneLoadError naming the file: a scene missing a piece would
  be labelled wrongly.
- Mesh colours: one Part per geometry, coloured by its material's base colour times the mean of
  its base-colour texture (sRGB decoded, alpha-weighted), or its mean vertex colour; roughness
  and metallic from the material's factors (metallic 0 when the file gives none).

API: `HabitatDataset(root).load(name)` and `load_plain_scene(path)` return a `LoadedScene`
(spec, problems); `MeshShape(path, transform)` is the Shape of a mesh file; the sources
`habitat_scenes` and `mesh_scenes` answer `scene(scene_id)` and `problems(scene_id)`.
"""

from __future__ import annotations

import csv
import fnmatch
import functools
import json
import logging
import re
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal
from urllib.parse import unquote

import numpy as np
import trimesh
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from spfactory.core.recipe import Params, RecipeError
from spfactory.core.registry import register
from spfactory.sim.catalog import (
    FLOOR,
    OBJECT_CATEGORIES,
    RECEPTACLE_CATEGORIES,
    VALID_RECEPTACLES,
    canonical_receptacle,
)
from spfactory.sim.scene import (
    DEFAULT_LIGHTING,
    FLOOR_ID,
    LABEL_CEILING,
    LABEL_CLUTTER,
    LABEL_FLOOR,
    LABEL_WALL,
    Body,
    Light,
    Lighting,
    ObjectSpec,
    Part,
    ReadyParts,
    ReceptacleSpec,
    Rect,
    Room,
    SceneSpec,
    pose_matrix,
)
from spfactory.sim.sources import SceneLoadError, SceneSource

log = logging.getLogger(__name__)

UP_COSINE = 0.9  # a face points up (or down) when its normal is within ~25 deg of the axis
LEVEL_GAP = 0.02  # faces closer than this in height are one level
MIN_SURFACE_AREA = 0.01  # m2 of upward faces for a receptacle surface
MIN_SURFACE_SIDE = 0.08  # m; narrower pieces (trims, leg tops) hold nothing
COVER_FRACTION = 0.5  # a level above covering this much of a surface limits its clearance
SUPPORT_TOLERANCE = 0.03  # an object's bottom this close to a surface stands on it
SHELL_BAND = 0.3  # m: the floor is searched this close to the shell's bottom, the ceiling to its top
SLAB_TOLERANCE = 0.02  # faces this close to the floor level (or below it) are floor
MIN_FLOOR_AREA = 0.5  # m2
MESH_SUFFIXES = (".glb", ".gltf", ".obj")
CLUTTER = "clutter"

# Habitat (y up, -z forward) to this world (z up): (x, y, z) -> (x, -z, y).
Z_UP_FROM_Y_UP = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])

# Names scene datasets use for the 9 object categories (after lower-casing, "_" -> " ").
OBJECT_ALIASES: dict[str, str] = {
    "plant": "potted plant",
    "houseplant": "potted plant",
    "flowerpot": "potted plant",
    "pillow": "cushion",
    "throw pillow": "cushion",
    "books": "book",
    "desk lamp": "table lamp",
    "bedside lamp": "table lamp",
    "trashcan": "trash can",
    "trash bin": "trash can",
    "garbage can": "trash can",
    "waste bin": "trash can",
    "wastebasket": "trash can",
    "ashcan": "trash can",
}


def normalise_category(name: str) -> str:
    """Lower case, `_` and `-` as spaces, single spaces: how category names are compared."""
    return " ".join(name.lower().replace("_", " ").replace("-", " ").split())


def classify(raw: str) -> tuple[str, str]:
    """("receptacle" | "object" | "clutter", canonical name) of a raw category name."""
    name = normalise_category(raw)
    receptacle = canonical_receptacle(name)  # through catalog RECEPTACLE_ALIASES
    if receptacle in RECEPTACLE_CATEGORIES:  # not the outdoor ones (balcony)
        return "receptacle", receptacle
    obj = OBJECT_ALIASES.get(name, name)
    if obj in OBJECT_CATEGORIES:
        return "object", obj
    return CLUTTER, name


def check_category_map(category_map: dict[str, str]) -> None:
    """Raise ValueError naming the values of a category map that are no category we know."""
    unknown = sorted(v for v in category_map.values() if v != CLUTTER and classify(v)[0] == CLUTTER)
    if unknown:
        raise ValueError(
            f"category_map values {unknown} are neither an object category ({', '.join(OBJECT_CATEGORIES)}), "
            f"a receptacle category ({', '.join(RECEPTACLE_CATEGORIES)}) nor {CLUTTER!r}"
        )


# ---------------------------------------------------------------------------------------------
# Mesh files.

_DEFAULT_COLOR = (0.6, 0.6, 0.6)


def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def texture_mean(image) -> np.ndarray:
    """Mean linear RGB of a PIL image (sRGB-encoded, alpha-weighted)."""
    image = image.convert("RGBA")
    if max(image.size) > 256:  # subsample, not average: averaging sRGB values would bias the mean
        image = image.resize((256, 256), resample=0)
    pixels = np.asarray(image, dtype=np.float64) / 255.0
    weight = pixels[..., 3:]
    return (_srgb_to_linear(pixels[..., :3]) * weight).sum(axis=(0, 1)) / max(float(weight.sum()), 1e-9)


def _appearance(visual) -> tuple[tuple[float, float, float], float, float]:
    """(linear colour, roughness, metallic) of a trimesh visual."""
    color, roughness, metallic = np.array(_DEFAULT_COLOR), 0.8, 0.0
    if isinstance(visual, trimesh.visual.ColorVisuals) and visual.defined:
        color = _srgb_to_linear(np.asarray(visual.face_colors, dtype=np.float64)[:, :3].mean(axis=0) / 255.0)
    material = getattr(visual, "material", None)
    if isinstance(material, trimesh.visual.material.PBRMaterial):
        factor = material.baseColorFactor
        color = np.ones(3) if factor is None else np.asarray(factor, dtype=np.float64)[:3] / 255.0
        if material.baseColorTexture is not None:
            color = color * texture_mean(material.baseColorTexture)
        roughness = 0.8 if material.roughnessFactor is None else float(material.roughnessFactor)
        metallic = 0.0 if material.metallicFactor is None else float(material.metallicFactor)
    elif isinstance(material, trimesh.visual.material.SimpleMaterial):
        color = np.asarray(material.diffuse, dtype=np.float64)[:3] / 255.0
        if material.image is not None:
            color = color * texture_mean(material.image)
    return tuple(float(c) for c in np.clip(color, 0.0, 1.0)), roughness, metallic


def _missing(path: Path, names: Iterable[str], what: str) -> None:
    for name in names:
        if not (path.parent / name).is_file():
            raise SceneLoadError(
                f"{what} {name!r} referenced by {path} is missing (looked in {path.parent}): "
                "put it next to the mesh file, or re-export the mesh with its textures embedded"
            )


def _external_files(items: list[dict]) -> list[str]:
    return [unquote(i["uri"]) for i in items if "uri" in i and not i["uri"].startswith("data:")]


def _check_gltf_json(path: Path, doc: dict) -> None:
    _missing(path, _external_files(doc.get("buffers", [])), "buffer file")
    _missing(path, _external_files(doc.get("images", [])), "texture")


def _check_references(path: Path) -> None:
    """Raise SceneLoadError for a truncated GLB, or a texture / material library it needs that is
    missing (trimesh would load such a mesh without its texture, silently)."""
    suffix = path.suffix.lower()
    if suffix == ".glb":
        with path.open("rb") as f:
            header = f.read(20)
            if len(header) < 20 or header[:4] != b"glTF":
                raise SceneLoadError(f"{path} is not a GLB file (no glTF header): re-export it as binary glTF")
            _, length, chunk_length, chunk_type = struct.unpack("<IIII", header[4:])
            size = path.stat().st_size
            if size < length:
                raise SceneLoadError(f"{path} is truncated ({size} of {length} bytes): copy or download it again")
            if chunk_type == 0x4E4F534A:  # "JSON"
                try:
                    _check_gltf_json(path, json.loads(f.read(chunk_length)))
                except (ValueError, UnicodeDecodeError) as err:
                    raise SceneLoadError(f"{path} is damaged (its glTF JSON does not parse: {err})") from None
    elif suffix == ".gltf":
        try:
            _check_gltf_json(path, json.loads(path.read_text()))
        except (ValueError, UnicodeDecodeError) as err:
            raise SceneLoadError(f"{path} is damaged (its glTF JSON does not parse: {err})") from None
    elif suffix == ".obj":
        text = path.read_text(errors="replace")
        libraries = [line.split(None, 1)[1].strip() for line in text.splitlines() if line.startswith("mtllib ")]
        _missing(path, libraries, "material library")
        for library in libraries:
            lines = (path.parent / library).read_text(errors="replace").splitlines()
            _missing(
                path.parent / library, [line.split()[-1] for line in lines if line.startswith("map_Kd")], "texture"
            )


@functools.lru_cache(maxsize=256)
def _read_parts(path: str, stamp: tuple[int, int]) -> tuple[Part, ...]:
    """The parts of a mesh file in its own frame; `stamp` (mtime, size) renews the cache entry."""
    file = Path(path)
    _check_references(file)
    try:
        scene = trimesh.load_scene(file)
    except Exception as err:  # trimesh raises many types on damaged files
        raise SceneLoadError(f"cannot read mesh file {file}: {err}; the file is damaged, re-export it") from None
    parts = []
    for node in scene.graph.nodes_geometry:
        transform, name = scene.graph[node]
        geometry = scene.geometry[name]
        if not isinstance(geometry, trimesh.Trimesh) or len(geometry.faces) == 0:
            continue
        color, roughness, metallic = _appearance(geometry.visual)
        mesh = trimesh.Trimesh(geometry.vertices, geometry.faces, process=False).apply_transform(transform)
        parts.append(Part(mesh, color, roughness=roughness, metallic=metallic))
    if not parts:
        raise SceneLoadError(f"mesh file {file} holds no triangles: re-export it with its geometry")
    return tuple(parts)


def load_mesh_parts(path: str | Path) -> tuple[Part, ...]:
    """One Part per geometry of a GLB/glTF/OBJ file, in the file's frame (cached; do not modify)."""
    file = Path(path)
    if file.suffix.lower() not in MESH_SUFFIXES:
        raise SceneLoadError(f"{file}: not a mesh file spfactory reads ({', '.join(MESH_SUFFIXES)})")
    try:
        stat = file.stat()
    except OSError:
        raise SceneLoadError(f"mesh file {file} does not exist: check the path (or the dataset root)") from None
    return _read_parts(str(file.resolve()), (stat.st_mtime_ns, stat.st_size))


@dataclass(frozen=True, eq=False)
class MeshShape:
    """A Shape read from a mesh file (on first use, cached per file), placed by `transform`
    (shape-local from file frame; it may scale)."""

    path: str
    transform: np.ndarray = field(default_factory=lambda: np.eye(4))

    def parts(self) -> list[Part]:
        return [
            Part(p.mesh.copy().apply_transform(self.transform), p.color, p.collide, p.roughness, p.metallic)
            for p in load_mesh_parts(self.path)
        ]


def _joined(parts: Sequence[Part], transform: np.ndarray) -> trimesh.Trimesh:
    mesh = trimesh.util.concatenate([p.mesh for p in parts]).apply_transform(transform)
    mesh.merge_vertices()
    return mesh


# ---------------------------------------------------------------------------------------------
# Flat pieces of a mesh and receptacle surfaces.


@dataclass
class _Piece:
    x0: float
    y0: float
    x1: float
    y1: float
    z: float
    area: float  # of the faces, m2

    def overlap(self, other: _Piece) -> float:
        w = min(self.x1, other.x1) - max(self.x0, other.x0)
        d = min(self.y1, other.y1) - max(self.y0, other.y0)
        return max(w, 0.0) * max(d, 0.0)

    @property
    def rect_area(self) -> float:
        return (self.x1 - self.x0) * (self.y1 - self.y0)


def _merge_overlapping(pieces: list[_Piece]) -> list[_Piece]:
    """Merge pieces of one level whose rectangles overlap (planks of one table top)."""
    merged = True
    while merged:
        merged = False
        for i in range(len(pieces)):
            for j in range(i + 1, len(pieces)):
                a, b = pieces[i], pieces[j]
                if a.overlap(b) > 0:
                    total = a.area + b.area
                    z = (a.z * a.area + b.z * b.area) / total
                    pieces[i] = _Piece(min(a.x0, b.x0), min(a.y0, b.y0), max(a.x1, b.x1), max(a.y1, b.y1), z, total)
                    del pieces[j]
                    merged = True
                    break
            if merged:
                break
    return pieces


def flat_pieces(mesh: trimesh.Trimesh, faces: np.ndarray) -> list[_Piece]:
    """The given faces grouped by height (LEVEL_GAP) and by connectivity, as world rectangles."""
    if len(faces) == 0:
        return []
    heights = mesh.triangles_center[faces, 2]
    order = np.argsort(heights, kind="stable")
    levels = np.split(faces[order], np.flatnonzero(np.diff(heights[order]) > LEVEL_GAP) + 1)
    pieces = []
    for level in levels:
        sub = mesh.submesh([level], append=True)
        components = trimesh.graph.connected_components(sub.face_adjacency, nodes=np.arange(len(sub.faces)))
        level_pieces = []
        for component in components:
            corners = sub.vertices[sub.faces[component].ravel()]
            areas = sub.area_faces[component]
            if areas.sum() <= 0:
                continue
            z = float(np.average(sub.triangles_center[component, 2], weights=areas))
            lo, hi = corners.min(axis=0), corners.max(axis=0)
            level_pieces.append(_Piece(*(float(v) for v in (lo[0], lo[1], hi[0], hi[1])), z, float(areas.sum())))
        pieces += _merge_overlapping(level_pieces)
    return pieces


def receptacle_surfaces(mesh: trimesh.Trimesh) -> tuple[Rect, ...]:
    """Upward placement surfaces of a world-frame receptacle mesh, lowest first."""
    normal_z = mesh.face_normals[:, 2]
    below = flat_pieces(mesh, np.flatnonzero(normal_z < -UP_COSINE))  # undersides of boards
    surfaces = []
    for piece in flat_pieces(mesh, np.flatnonzero(normal_z > UP_COSINE)):
        if piece.area < MIN_SURFACE_AREA or min(piece.x1 - piece.x0, piece.y1 - piece.y0) < MIN_SURFACE_SIDE:
            continue
        covers = [
            b.z for b in below if b.z > piece.z + LEVEL_GAP and b.overlap(piece) >= COVER_FRACTION * piece.rect_area
        ]
        clearance = min(covers) - piece.z if covers else None
        surfaces.append(Rect(piece.x0, piece.y0, piece.x1, piece.y1, piece.z, clearance))
    return tuple(sorted(surfaces, key=lambda s: (s.z, s.x0, s.y0)))


# ---------------------------------------------------------------------------------------------
# Structure: floor, walls, ceiling.

StructureLabel = Literal["auto", "floor", "wall", "ceiling"]
_LABEL_VALUES = {"floor": LABEL_FLOOR, "wall": LABEL_WALL, "ceiling": LABEL_CEILING}


@dataclass
class _Structure:
    bodies: tuple[Body, ...]
    floor_z: float
    room: Room  # in the shifted frame (floor at z = 0)


def _dominant_level(heights: np.ndarray, areas: np.ndarray) -> float | None:
    """The height (to the cm) holding the most face area."""
    if len(heights) == 0:
        return None
    _, inverse = np.unique(np.round(heights / 0.01).astype(np.int64), return_inverse=True)
    best = np.argmax(np.bincount(inverse, weights=areas))
    chosen = inverse == best
    return float(np.average(heights[chosen], weights=areas[chosen]))


def _pieces(part: Part, faces: np.ndarray, shift: np.ndarray) -> list[Part]:
    """A part's faces as connected pieces (so each piece's convex collision hull stays tight)."""
    sub = part.mesh.submesh([faces], append=True).apply_transform(shift)
    pieces = sub.split(only_watertight=False) or [sub]
    return [Part(p, part.color, roughness=part.roughness, metallic=part.metallic) for p in pieces]


def split_structure(items: Sequence[tuple[Part, StructureLabel]], what: str) -> _Structure:
    """Floor, walls and ceiling bodies of world-frame shell parts (see the module docstring)."""
    if not items:
        raise SceneLoadError(f"no navigable floor: {what} has no structure meshes")
    vertices = np.vstack([p.mesh.vertices for p, _ in items])
    bottom, top = float(vertices[:, 2].min()), float(vertices[:, 2].max())
    z = np.concatenate([p.mesh.triangles_center[:, 2] for p, _ in items])
    normal_z = np.concatenate([p.mesh.face_normals[:, 2] for p, _ in items])
    area = np.concatenate([p.mesh.area_faces for p, _ in items])
    label = np.concatenate([np.full(len(p.mesh.faces), label, dtype=object) for p, label in items])
    auto = label == "auto"
    floor_candidates = (normal_z > UP_COSINE) & ((label == "floor") | (auto & (z <= bottom + SHELL_BAND)))
    ceiling_candidates = (normal_z < -UP_COSINE) & ((label == "ceiling") | (auto & (z >= top - SHELL_BAND)))
    floor_z = _dominant_level(z[floor_candidates], area[floor_candidates])
    if floor_z is None:
        raise SceneLoadError(
            f"no navigable floor: {what} has no upward-facing faces near its bottom (z = {bottom:.2f} m); "
            "check that the shell includes its floor and that its up axis is right (Habitat is Y-up)"
        )
    ceiling_z = _dominant_level(z[ceiling_candidates], area[ceiling_candidates])
    shift = trimesh.transformations.translation_matrix((0.0, 0.0, -floor_z))
    by_label: dict[str, list[Part]] = {"floor": [], "wall": [], "ceiling": []}
    floor_corners, floor_area = [], 0.0
    for part, label in items:
        mesh = part.mesh
        z = mesh.triangles_center[:, 2]
        if label == "auto":
            labels = np.full(len(z), "wall", dtype=object)
            if ceiling_z is not None:
                labels[z >= ceiling_z - SLAB_TOLERANCE] = "ceiling"
            labels[z <= floor_z + SLAB_TOLERANCE] = "floor"
        else:
            labels = np.full(len(z), label, dtype=object)
        on_floor = (labels == "floor") & (mesh.face_normals[:, 2] > UP_COSINE) & (np.abs(z - floor_z) <= SLAB_TOLERANCE)
        floor_area += float(mesh.area_faces[on_floor].sum())
        floor_corners.append(mesh.vertices[mesh.faces[on_floor].ravel()])
        for name in by_label:
            faces = np.flatnonzero(labels == name)
            if len(faces):
                by_label[name] += _pieces(part, faces, shift)
    if floor_area < MIN_FLOOR_AREA:
        raise SceneLoadError(
            f"no navigable floor: {what} has only {floor_area:.2f} m2 of upward faces at its floor level "
            f"(z = {floor_z:.2f} m), at least {MIN_FLOOR_AREA} m2 are needed"
        )
    corners = np.vstack(floor_corners)
    (x0, y0), (x1, y1) = corners[:, :2].min(axis=0), corners[:, :2].max(axis=0)
    wall_top = ceiling_z if ceiling_z is not None and ceiling_z > floor_z else top
    room = Room(float(x0), float(y0), float(x1), float(y1), float(wall_top - floor_z))
    names = {"floor": "floor", "wall": "walls", "ceiling": "ceiling"}
    bodies = tuple(
        Body(names[name], _LABEL_VALUES[name], ReadyParts(tuple(parts))) for name, parts in by_label.items() if parts
    )
    return _Structure(bodies, floor_z, room)


# ---------------------------------------------------------------------------------------------
# Placing and classifying instances.


@dataclass(frozen=True, eq=False)
class Instance:
    """One placed mesh of a scene file, before it is classified."""

    name: str  # for messages: a template name or a mesh path
    path: Path
    world_from_file: np.ndarray  # 4x4 in the z-up world (before the floor moves to z = 0); may scale
    category: str  # as the scene's metadata names it


@dataclass(frozen=True, eq=False)
class _Placed:
    shape: MeshShape
    pose: np.ndarray  # rigid: a yaw about z and the bottom centre of the yawed bounds
    size: tuple[float, float, float]
    bounds: tuple[tuple[float, float, float], tuple[float, float, float]]
    mesh: trimesh.Trimesh  # world frame


def _yaw_deg(linear: np.ndarray) -> float:
    """The rotation about z of a 3x3 (rotation x positive scale): where its x axis points."""
    x_axis = linear[:, 0]
    if np.hypot(x_axis[0], x_axis[1]) < 1e-6:  # x points straight up or down: use y
        return float(np.rad2deg(np.arctan2(linear[1, 1], linear[0, 1]))) - 90.0
    return float(np.rad2deg(np.arctan2(x_axis[1], x_axis[0])))


def place(path: Path, world_from_file: np.ndarray) -> _Placed:
    """A mesh file at a (possibly scaled) world transform, as a rigid pose and a shape."""
    mesh = _joined(load_mesh_parts(path), world_from_file)
    yaw = _yaw_deg(world_from_file[:3, :3])
    rotation = pose_matrix((0.0, 0.0, 0.0), yaw)
    local = mesh.vertices @ rotation[:3, :3]  # world points in the yawed frame
    lo, hi = local.min(axis=0), local.max(axis=0)
    bottom_centre = rotation[:3, :3] @ np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    pose = pose_matrix(bottom_centre, yaw)
    shape = MeshShape(str(path), np.linalg.inv(pose) @ world_from_file)
    world_lo, world_hi = mesh.bounds
    bounds = (tuple(float(v) for v in world_lo), tuple(float(v) for v in world_hi))
    return _Placed(shape, pose, tuple(float(v) for v in hi - lo), bounds, mesh)


@dataclass(frozen=True, eq=False)
class LoadedScene:
    spec: SceneSpec
    problems: tuple[tuple[str, str], ...]  # (item key, reason): objects left as clutter


def _support(
    bottom: float, x: float, y: float, receptacles: Sequence[ReceptacleSpec], room: Room
) -> tuple[int, int] | None:
    """(receptacle id, surface index) of the surface under (x, y) at the height `bottom`; the
    floor is (FLOOR_ID, 0)."""
    candidates = [(abs(bottom), FLOOR_ID, 0)] if room.floor.contains(x, y) else []
    for r in receptacles:
        candidates += [(abs(bottom - s.z), r.id, i) for i, s in enumerate(r.surfaces) if s.contains(x, y)]
    best = min((c for c in candidates if c[0] <= SUPPORT_TOLERANCE), default=None)
    return None if best is None else best[1:]


def assemble_scene(
    scene_id: str,
    structure: Sequence[tuple[Part, StructureLabel]],
    instances: Sequence[Instance],
    *,
    seed: int = 0,
    categories: Iterable[str] | None = None,
    lighting: Lighting = DEFAULT_LIGHTING,
    what: str = "the scene",
) -> LoadedScene:
    """A SceneSpec from world-frame structure parts and placed instances (module docstring)."""
    wanted = set(OBJECT_CATEGORIES if categories is None else categories)
    shell = split_structure(structure, what)
    shift = trimesh.transformations.translation_matrix((0.0, 0.0, -shell.floor_z))
    clutter: list[Body] = []
    receptacles: list[ReceptacleSpec] = []
    object_instances: list[tuple[Instance, str]] = []
    for index, inst in enumerate(instances):
        kind, category = classify(inst.category)
        if kind == "object" and category in wanted:
            object_instances.append((inst, category))
            continue
        placed = place(inst.path, shift @ inst.world_from_file)
        surfaces = receptacle_surfaces(placed.mesh) if kind == "receptacle" else ()
        if surfaces:
            rid = len(receptacles) + 1
            receptacles.append(ReceptacleSpec(rid, category, placed.shape, placed.pose, surfaces, placed.bounds))
        else:
            if kind == "receptacle":
                log.warning(
                    "%s: %s (%s) has no upward surface to hold anything; kept as clutter", what, inst.name, category
                )
            clutter.append(Body(f"clutter-{index}-{category}", LABEL_CLUTTER, placed.shape, placed.pose))
    objects, problems = [], []
    for object_id, (inst, category) in enumerate(object_instances, start=1):
        placed = place(inst.path, shift @ inst.world_from_file)
        (x0, y0, z0), (x1, y1, _) = placed.bounds
        support = _support(z0, (x0 + x1) / 2, (y0 + y1) / 2, receptacles, shell.room)
        valid = VALID_RECEPTACLES[category]
        on = None if support is None else (FLOOR if support[0] == FLOOR_ID else receptacles[support[0] - 1].category)
        if on is not None and on in valid:
            rid, surface = support
            objects.append(
                ObjectSpec(object_id, category, rid, surface, placed.shape, placed.size, placed.pose, placed.bounds)
            )
            continue
        where = "stands on no receptacle surface" if on is None else f"stands on the {on}"
        names = ", ".join("the floor" if v == FLOOR else v for v in valid)
        problems.append(
            (
                f"{scene_id}-o{object_id:02d}",
                f"{category} ({inst.name}) {where}, not on a valid receptacle ({names}); kept as scenery",
            )
        )
        clutter.append(Body(f"clutter-object-{object_id}-{category}", LABEL_CLUTTER, placed.shape, placed.pose))
    spec = SceneSpec(
        scene_id,
        seed,
        shell.room,
        shell.bodies + tuple(clutter),
        tuple(receptacles),
        tuple(objects),
        _shifted(lighting, shell.floor_z),
    )
    return LoadedScene(spec, tuple(problems))


def _shifted(lighting: Lighting, floor_z: float) -> Lighting:
    """Point lights moved with the floor to z = 0."""
    lights = tuple(
        Light(light.kind, (light.vector[0], light.vector[1], light.vector[2] - floor_z), light.color)
        if light.kind == "point"
        else light
        for light in lighting.lights
    )
    return Lighting(lighting.ambient, lights)


# ---------------------------------------------------------------------------------------------
# Transforms.


def _quaternion_matrix(wxyz: Sequence[float]) -> np.ndarray:
    q = np.asarray(wxyz, dtype=np.float64)
    norm = np.linalg.norm(q)
    if len(q) != 4 or norm < 1e-9:
        raise SceneLoadError(f"rotation {list(wxyz)} is not a quaternion [w, x, y, z]")
    return trimesh.transformations.quaternion_matrix(q / norm)  # trimesh's order is [w, x, y, z] too


def _scale_matrix(scale: float | Sequence[float]) -> np.ndarray:
    s = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,))
    if np.any(s <= 0):
        raise SceneLoadError(f"scale {list(s)} must be positive")
    return np.diag([*s, 1.0])


def _orientation(up: Sequence[float], front: Sequence[float]) -> np.ndarray:
    """4x4 turning an asset whose `up` and `front` are given to Habitat's up (+y) and front (-z)."""
    u, f = np.asarray(up, dtype=np.float64), np.asarray(front, dtype=np.float64)
    u, f = u / np.linalg.norm(u), f / np.linalg.norm(f)
    if abs(u @ f) > 1e-6:
        raise SceneLoadError(f"up {list(up)} and front {list(front)} are not perpendicular")
    asset = np.column_stack([np.cross(f, u), u, -f])  # the asset's right, up, back
    turn = np.eye(4)
    turn[:3, :3] = asset.T
    return turn


def _translation(t: Sequence[float]) -> np.ndarray:
    return trimesh.transformations.translation_matrix(np.asarray(t, dtype=np.float64))


# ---------------------------------------------------------------------------------------------
# HSSD / Habitat.


def _read_json(path: Path, what: str) -> dict:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise SceneLoadError(f"{what} {path} does not exist") from None
    except (ValueError, UnicodeDecodeError) as err:
        raise SceneLoadError(f"{what} {path} is not valid JSON: {err}") from None


@functools.lru_cache(maxsize=8)
def _object_configs(root: str) -> dict[str, Path]:
    """template name -> object_config.json path, for every object config under root/objects."""
    base = Path(root) / "objects"
    suffix = ".object_config.json"
    return {p.name[: -len(suffix)]: p for p in sorted((base if base.is_dir() else Path(root)).rglob(f"*{suffix}"))}


@functools.lru_cache(maxsize=8)
def _csv_categories(path: str, id_column: str, category_column: str) -> dict[str, str]:
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        missing = {id_column, category_column} - set(reader.fieldnames or ())
        if missing:
            raise RecipeError(
                f"metadata_csv {path}: no column {', '.join(sorted(missing))}; it has {reader.fieldnames}"
            )
        return {row[id_column]: row[category_column] for row in reader if row[category_column]}


@functools.lru_cache(maxsize=8)
def _lexicon(root: str) -> dict[int, str]:
    """semantic_id -> class name from the dataset's semantic lexicon, if it has one."""
    names = {}
    for path in sorted((Path(root) / "semantics").glob("*semantic_lexicon.json")):
        try:
            names.update({int(c["id"]): c["name"] for c in _read_json(path, "semantic lexicon").get("classes", [])})
        except (KeyError, TypeError, ValueError):
            raise SceneLoadError(f'semantic lexicon {path}: expected {{"classes": [{{"name", "id"}}, ...]}}') from None
    return names


_PART_SUFFIX = re.compile(r"_part_\d+$")


@dataclass(frozen=True)
class HabitatDataset:
    """A Habitat scene dataset folder (HSSD layout) and how its categories are read."""

    root: Path
    scene_dir: str = "scenes"
    metadata_csv: Path | None = None  # None: <root>/semantics/objects.csv when it exists
    id_column: str = "id"
    category_column: str = "main_category"
    category_map: dict[str, str] = field(default_factory=dict)

    def scene_names(self) -> list[str]:
        suffix = ".scene_instance.json"
        return sorted(p.name[: -len(suffix)] for p in (self.root / self.scene_dir).glob(f"*{suffix}"))

    def scene_path(self, name: str) -> Path:
        return self.root / self.scene_dir / f"{name}.scene_instance.json"

    def categories(self) -> dict[str, str]:
        """template id -> raw category, from the metadata CSV (empty without one)."""
        path = self.metadata_csv or self.root / "semantics" / "objects.csv"
        if self.metadata_csv is None and not path.is_file():
            return {}
        return _csv_categories(str(path), self.id_column, self.category_column)

    def category(self, template: str, config: dict) -> str:
        """The raw category of an object template (module docstring: first match wins)."""
        overrides = {normalise_category(k): v for k, v in self.category_map.items()}
        stem = Path(template).name.removesuffix(".object_config.json")
        if normalise_category(stem) in overrides:
            return overrides[normalise_category(stem)]
        rows = self.categories()
        raw = rows.get(stem) or rows.get(_PART_SUFFIX.sub("", stem))
        if raw is None and "semantic_id" in config:
            raw = _lexicon(str(self.root)).get(int(config["semantic_id"]))
        raw = raw or ""
        return overrides.get(normalise_category(raw), raw)

    def _asset(self, config_path: Path, what: str) -> tuple[Path, dict]:
        config = _read_json(config_path, f"{what} config")
        if "render_asset" not in config:
            raise SceneLoadError(f"{what} config {config_path} has no render_asset")
        return config_path.parent / config["render_asset"], config

    def object_asset(self, template: str) -> tuple[Path, dict]:
        """(mesh path, object config) of an object template."""
        if template.lower().endswith(MESH_SUFFIXES):
            return self.root / template, {}
        if template.endswith(".object_config.json") and (self.root / template).is_file():
            return self._asset(self.root / template, "object")
        name = Path(template).name.removesuffix(".object_config.json")
        config = _object_configs(str(self.root)).get(name)
        if config is None:
            raise SceneLoadError(
                f"object template {template!r} not found: no {name}.object_config.json under "
                f"{self.root / 'objects'}; check the dataset root and that the objects are downloaded"
            )
        return self._asset(config, "object")

    def stage_asset(self, template: str) -> tuple[Path, dict]:
        """(mesh path, stage config) of a stage template such as "stages/102344049"."""
        if template.lower().endswith(MESH_SUFFIXES):
            return self.root / template, {}
        name = template.removesuffix(".stage_config.json")
        for candidate in (
            self.root / f"{name}.stage_config.json",
            self.root / "stages" / f"{Path(name).name}.stage_config.json",
        ):
            if candidate.is_file():
                return self._asset(candidate, "stage")
        raise SceneLoadError(f"stage {template!r} not found: no {name}.stage_config.json under {self.root}")

    def load(self, name: str, *, seed: int = 0, categories: Iterable[str] | None = None) -> LoadedScene:
        """The scene `<root>/<scene_dir>/<name>.scene_instance.json`."""
        path = self.scene_path(name)
        doc = _read_json(path, "scene instance")
        stage = doc.get("stage_instance")
        if not stage or not stage.get("template_name"):
            raise SceneLoadError(f"no navigable floor: {path} has no stage_instance (the building shell)")
        stage_path, stage_config = self.stage_asset(stage["template_name"])
        world_from_stage = Z_UP_FROM_Y_UP @ self._instance_transform(stage, stage_config, stage_path, "asset_local")
        structure = [(_placed_part(p, world_from_stage), "auto") for p in load_mesh_parts(stage_path)]
        origin = doc.get("translation_origin", "asset_local")
        instances = []
        for index, entry in enumerate(doc.get("object_instances", [])):
            template = entry.get("template_name")
            if not template:
                raise SceneLoadError(f"{path}: object instance {index} has no template_name")
            asset, config = self.object_asset(template)
            try:
                transform = self._instance_transform(entry, config, asset, entry.get("translation_origin", origin))
            except (TypeError, ValueError) as err:  # a translation of 2 numbers, a scale that is a string, ...
                raise SceneLoadError(f"{path}: object instance {index} ({template}): {err}") from None
            instances.append(Instance(template, asset, Z_UP_FROM_Y_UP @ transform, self.category(template, config)))
        articulated = len(doc.get("articulated_object_instances", []))
        if articulated:
            log.warning(
                "scene %s: %d articulated objects (URDF) are not loaded; their space stays empty", name, articulated
            )
        return assemble_scene(name, structure, instances, seed=seed, categories=categories, what=f"scene {name}")

    @staticmethod
    def _instance_transform(entry: dict, config: dict, asset: Path, origin: str) -> np.ndarray:
        """Habitat-frame T R S O (and the COM offset) of a scene instance."""
        scale = np.asarray(entry.get("non_uniform_scale", (1.0, 1.0, 1.0)), dtype=np.float64)
        scale = scale * float(entry.get("uniform_scale", 1.0))
        orient = _orientation(config.get("up", (0.0, 1.0, 0.0)), config.get("front", (0.0, 0.0, -1.0)))
        if normalise_category(origin) == "com":  # move the bounding-box centre to the origin
            orient = _translation(-_joined(load_mesh_parts(asset), orient).bounds.mean(axis=0)) @ orient
        local = _scale_matrix(scale) @ orient
        rotation = _quaternion_matrix(entry.get("rotation", (1.0, 0.0, 0.0, 0.0)))
        return _translation(entry.get("translation", (0.0, 0.0, 0.0))) @ rotation @ local


def _placed_part(part: Part, transform: np.ndarray) -> Part:
    return Part(part.mesh.copy().apply_transform(transform), part.color, part.collide, part.roughness, part.metallic)


# ---------------------------------------------------------------------------------------------
# The plain format.


class _Placement(BaseModel):
    model_config = ConfigDict(extra="forbid")

    mesh: str = Field(description="mesh file (.glb, .gltf, .obj), relative to the scene JSON")
    translation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_deg: float | None = Field(None, description="rotation about the up axis, degrees")
    rotation: tuple[float, float, float, float] | None = Field(None, description="quaternion [w, x, y, z]")
    scale: float | tuple[float, float, float] = 1.0

    @model_validator(mode="after")
    def _one_rotation(self):
        if self.yaw_deg is not None and self.rotation is not None:
            raise ValueError("give either yaw_deg or rotation, not both")
        return self


class _StructureEntry(_Placement):
    label: StructureLabel = Field("auto", description="floor, wall, ceiling, or auto (split by normals)")


class _InstanceEntry(_Placement):
    category: str = Field(description="object or receptacle category, or anything else (clutter)")


class _LightEntry(BaseModel):
    model_config = ConfigDict(extra="forbid")

    kind: Literal["directional", "point"]
    vector: tuple[float, float, float]
    color: tuple[float, float, float]


class _LightingEntry(BaseModel):
    model_config = ConfigDict(extra="forbid")

    ambient: tuple[float, float, float]
    lights: list[_LightEntry] = []


class PlainScene(BaseModel):
    """One scene of the plain format (see the module docstring)."""

    model_config = ConfigDict(extra="forbid")

    scene_id: str | None = Field(None, pattern=r"^[A-Za-z0-9_.-]+$")
    up: Literal["z", "y"] = "z"
    structure: list[_StructureEntry] = Field(min_length=1)
    instances: list[_InstanceEntry] = []
    lighting: _LightingEntry | None = None


def _plain_transform(entry: _Placement, frame: np.ndarray, up_axis: np.ndarray) -> np.ndarray:
    if entry.rotation is not None:
        rotation = _quaternion_matrix(entry.rotation)
    else:
        rotation = trimesh.transformations.rotation_matrix(np.deg2rad(entry.yaw_deg or 0.0), up_axis)
    return frame @ _translation(entry.translation) @ rotation @ _scale_matrix(entry.scale)


def load_plain_scene(path: str | Path, *, seed: int = 0, categories: Iterable[str] | None = None) -> LoadedScene:
    """A scene from a plain-format JSON file (see the module docstring)."""
    path = Path(path)
    try:
        scene = PlainScene.model_validate(_read_json(path, "scene file"))
    except ValidationError as err:
        raise SceneLoadError(f"scene file {path} does not follow the plain format: {err}") from None
    frame, up_axis = (
        (np.eye(4), np.array([0.0, 0.0, 1.0])) if scene.up == "z" else (Z_UP_FROM_Y_UP, np.array([0.0, 1.0, 0.0]))
    )
    structure = []
    for entry in scene.structure:
        transform = _plain_transform(entry, frame, up_axis)
        structure += [(_placed_part(p, transform), entry.label) for p in load_mesh_parts(path.parent / entry.mesh)]
    instances = [
        Instance(e.mesh, path.parent / e.mesh, _plain_transform(e, frame, up_axis), e.category) for e in scene.instances
    ]
    lighting = DEFAULT_LIGHTING
    if scene.lighting is not None:
        turn = frame[:3, :3]
        lights = tuple(Light(e.kind, tuple(float(v) for v in turn @ e.vector), e.color) for e in scene.lighting.lights)
        lighting = Lighting(scene.lighting.ambient, lights)
    scene_id = scene.scene_id or path.name.removesuffix(".json")
    return assemble_scene(
        scene_id, structure, instances, seed=seed, categories=categories, lighting=lighting, what=f"scene file {path}"
    )


# ---------------------------------------------------------------------------------------------
# Sources.


def _matches(name: str, patterns: Sequence[str]) -> bool:
    return any(fnmatch.fnmatchcase(name, p) for p in patterns)


class _LoadedSource(SceneSource):
    """Loads each scene once per source instance and keeps its problems for `problems()`."""

    def __init__(self, params, recipe):
        super().__init__(params, recipe)
        self._problems: dict[str, tuple[tuple[str, str], ...]] = {}

    def _load(self, scene_id: str) -> LoadedScene:
        raise NotImplementedError

    def scene(self, scene_id: str) -> SceneSpec:
        loaded = self._load(scene_id)
        self._problems[scene_id] = loaded.problems
        return loaded.spec

    def problems(self, scene_id: str) -> list[tuple[str, str]]:
        if scene_id not in self._problems:
            self.scene(scene_id)
        return list(self._problems[scene_id])

    def _splits(self, names: list[str], val: set[str]) -> list[tuple[str, str]]:
        return [(n, "val" if n in val else "train") for n in names]


class HabitatParams(Params):
    root: str = Field(description="the scene dataset folder (holding scenes/, stages/, objects/), e.g. data/hssd-hab")
    scene_dir: str = Field("scenes", description="folder of <name>.scene_instance.json files, relative to root")
    scenes: list[str] = Field(["*"], min_length=1, description="scene names or glob patterns to render")
    val_scenes: list[str] = Field([], description="names or glob patterns of the scenes that form the val split")
    val_last: int = Field(0, ge=0, description="or: this many of the last scenes (sorted by name) form the val split")
    splits_file: str | None = Field(
        None,
        description="or: a YAML file with a `val:` list of scene names (HSSD's scene_splits.yaml), relative to root",
    )
    metadata_csv: str | None = Field(
        None, description="CSV of template id -> category, relative to root; default: semantics/objects.csv if present"
    )
    id_column: str = Field("id", description="the metadata CSV's template id column")
    category_column: str = Field("main_category", description="the metadata CSV's category column")
    category_map: dict[str, str] = Field(
        {}, description="template name or dataset category -> spfactory category (or 'clutter'), before the aliases"
    )

    @model_validator(mode="after")
    def _check(self):
        chosen = [name for name in ("val_scenes", "val_last", "splits_file") if getattr(self, name)]
        if len(chosen) > 1:
            raise ValueError(f"choose one way to pick val scenes, got {' and '.join(chosen)}")
        check_category_map(self.category_map)
        return self


@register("source")
class HabitatScenes(_LoadedSource):
    """Scenes of a Habitat scene dataset (HSSD): scene instances of GLB objects with categories."""

    name = "habitat_scenes"
    Params = HabitatParams

    @property
    def dataset(self) -> HabitatDataset:
        p = self.params
        root = Path(p.root)
        return HabitatDataset(
            root,
            p.scene_dir,
            root / p.metadata_csv if p.metadata_csv else None,
            p.id_column,
            p.category_column,
            p.category_map,
        )

    def scene_ids(self) -> list[tuple[str, str]]:
        p, dataset = self.params, self.dataset
        folder = dataset.root / p.scene_dir
        if not folder.is_dir():
            raise RecipeError(f"source.root: no folder {folder} (expected <root>/{p.scene_dir}/*.scene_instance.json)")
        if p.metadata_csv and not (dataset.root / p.metadata_csv).is_file():
            raise RecipeError(f"source.metadata_csv: no file {dataset.root / p.metadata_csv}")
        dataset.categories()  # a CSV without the columns fails here, before any work
        names = [n for n in dataset.scene_names() if _matches(n, p.scenes)]
        if not names:
            raise RecipeError(f"source.scenes: no scene in {folder} matches {p.scenes}")
        if p.splits_file:
            splits = yaml.safe_load((dataset.root / p.splits_file).read_text()) or {}
            val = {str(n) for n in splits.get("val", [])}
        elif p.val_last:
            val = set(names[len(names) - p.val_last :])
        else:
            val = {n for n in names if _matches(n, p.val_scenes)}
        return self._splits(names, val)

    def _load(self, scene_id: str) -> LoadedScene:
        return self.dataset.load(scene_id, seed=self.recipe.seed, categories=self.recipe.categories)


def _declared_scene_id(path: Path) -> str | None:
    """The scene_id a plain scene file declares; None when it declares none or does not parse
    (loading it then says what is wrong, as a reject of that scene)."""
    try:
        scene_id = json.loads(path.read_text()).get("scene_id")
    except (ValueError, UnicodeDecodeError, AttributeError):
        return None
    return scene_id if isinstance(scene_id, str) else None


class MeshScenesParams(Params):
    folder: str = Field(description="folder of plain-format scene JSON files (see spfactory.sim.loader)")
    pattern: str = Field("*.json", description="which files in the folder are scenes")
    val_scenes: list[str] = Field([], description="scene ids (or glob patterns) that form the val split")


@register("source")
class MeshScenes(_LoadedSource):
    """Scenes written as GLB/OBJ meshes listed in a JSON file per scene (the plain format)."""

    name = "mesh_scenes"
    Params = MeshScenesParams

    def _files(self) -> dict[str, Path]:
        folder = Path(self.params.folder)
        if not folder.is_dir():
            raise RecipeError(f"source.folder: no folder {folder}")
        files = {}
        for path in sorted(folder.glob(self.params.pattern)):
            scene_id = _declared_scene_id(path) or path.name.removesuffix(".json")
            if scene_id in files:
                raise RecipeError(
                    f"source.folder: two scene files with scene id {scene_id!r}: {files[scene_id]} and {path}"
                )
            files[scene_id] = path
        if not files:
            raise RecipeError(f"source.folder: no file in {folder} matches {self.params.pattern!r}")
        return files

    def scene_ids(self) -> list[tuple[str, str]]:
        names = list(self._files())
        return self._splits(names, {n for n in names if _matches(n, self.params.val_scenes)})

    def _load(self, scene_id: str) -> LoadedScene:
        named = Path(self.params.folder) / f"{scene_id}.json"  # the usual case: no need to read every file
        path = (
            named if named.is_file() and _declared_scene_id(named) in (None, scene_id) else self._files().get(scene_id)
        )
        if path is None:
            raise SceneLoadError(f"no scene file with scene id {scene_id!r} in {self.params.folder}")
        return load_plain_scene(path, seed=self.recipe.seed, categories=self.recipe.categories)
