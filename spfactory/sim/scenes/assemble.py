"""User-provided scenes as SceneSpecs: HSSD / Habitat scene datasets (`spfactory.sim.scenes.habitat`),
and GLB/OBJ meshes listed in a JSON (`spfactory.sim.scenes.plain`).

Both formats become the same SceneSpec (`spfactory.sim.scene`): the building shell split into
floor, walls and ceiling; every placed mesh classified by its category as a receptacle (its
upward surfaces found in the mesh), an object of the 9 categories (static, on the receptacle
it stands on) or clutter. World frame: z up, metres, the floor moved to z = 0.

Shared rules
------------
- Structure: upward faces (cos > 0.9) near the shell's bottom give the floor level (the height
  with the most such area); faces at or below it are floor, downward faces near the top give
  the ceiling, the rest is walls; each is split into connected pieces (one convex collision hull
  each). The room extent is the floor faces' xy bounds, the wall height the ceiling's (else the
  shell's top). Less than 0.5 m2 of floor: SceneLoadError("no navigable floor ...").
- Categories are lower-cased, `_`/`-` read as spaces; receptacles go through catalog
  RECEPTACLE_ALIASES, objects through OBJECT_ALIASES (spfactory.sim.scenes.categories).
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
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from spfactory.sim.catalog import FLOOR, OBJECT_CATEGORIES, VALID_RECEPTACLES
from spfactory.sim.scene import (
    DEFAULT_LIGHTING,
    FLOOR_ID,
    LABEL_CLUTTER,
    Body,
    Light,
    Lighting,
    ObjectSpec,
    Part,
    ReceptacleSpec,
    Room,
    SceneSpec,
    pose_matrix,
)
from spfactory.sim.scenes.categories import classify
from spfactory.sim.scenes.meshfiles import MeshShape, joined_mesh, load_mesh_parts
from spfactory.sim.scenes.sources import SceneLoadError
from spfactory.sim.scenes.surfaces import StructureLabel, receptacle_surfaces, split_structure

log = logging.getLogger(__name__)


SUPPORT_TOLERANCE = 0.03  # an object's bottom this close to a surface stands on it

# Habitat (y up, -z forward) to this world (z up): (x, y, z) -> (x, -z, y).
Z_UP_FROM_Y_UP = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])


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
    mesh = joined_mesh(load_mesh_parts(path), world_from_file)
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


def quaternion_transform(wxyz: Sequence[float]) -> np.ndarray:
    q = np.asarray(wxyz, dtype=np.float64)
    norm = np.linalg.norm(q)
    if len(q) != 4 or norm < 1e-9:
        raise SceneLoadError(f"rotation {list(wxyz)} is not a quaternion [w, x, y, z]")
    return trimesh.transformations.quaternion_matrix(q / norm)  # trimesh's order is [w, x, y, z] too


def scale_transform(scale: float | Sequence[float]) -> np.ndarray:
    s = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,))
    if np.any(s <= 0):
        raise SceneLoadError(f"scale {list(s)} must be positive")
    return np.diag([*s, 1.0])


def orientation_transform(up: Sequence[float], front: Sequence[float]) -> np.ndarray:
    """4x4 turning an asset whose `up` and `front` are given to Habitat's up (+y) and front (-z)."""
    u, f = np.asarray(up, dtype=np.float64), np.asarray(front, dtype=np.float64)
    u, f = u / np.linalg.norm(u), f / np.linalg.norm(f)
    if abs(u @ f) > 1e-6:
        raise SceneLoadError(f"up {list(up)} and front {list(front)} are not perpendicular")
    asset = np.column_stack([np.cross(f, u), u, -f])  # the asset's right, up, back
    turn = np.eye(4)
    turn[:3, :3] = asset.T
    return turn


def translation_transform(t: Sequence[float]) -> np.ndarray:
    return trimesh.transformations.translation_matrix(np.asarray(t, dtype=np.float64))


# ---------------------------------------------------------------------------------------------
# HSSD / Habitat.


def read_json(path: Path, what: str) -> dict:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise SceneLoadError(f"{what} {path} does not exist") from None
    except (ValueError, UnicodeDecodeError) as err:
        raise SceneLoadError(f"{what} {path} is not valid JSON: {err}") from None


def placed_part(part: Part, transform: np.ndarray) -> Part:
    return Part(part.mesh.copy().apply_transform(transform), part.color, part.collide, part.roughness, part.metallic)
