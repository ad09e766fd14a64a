"""What a scene is, whoever made it: the description SimWorld builds and the labels read.

Two kinds of source make SceneSpecs: `spfactory.sim.rooms` (procedural rooms and homes, regenerated
from a scene id and a seed) and `spfactory.sim.scenes` (user scenes: HSSD / Habitat scene instances,
or GLB/OBJ files listed in a JSON). World frame: z up, metres, the floor at z = 0.

Label values (the `label` of a Body, and what SimWorld's label pictures hold): receptacle id
(1, 2, ...) for receptacles, OBJECT_LABEL_OFFSET + object id for placeable objects, and the
negative LABEL_* values below for the rest of the scene.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    import trimesh

Color = tuple[float, float, float]  # linear RGB in [0, 1]
Size = tuple[float, float, float]  # width (x), depth (y), height (z) in metres
Colors = tuple[Color, Color]  # primary, secondary
Bounds = tuple[tuple[float, float, float], tuple[float, float, float]]  # ((x0,y0,z0), (x1,y1,z1))

FLOOR_ID = 0  # receptacle id of the floor
LABEL_NOTHING = 0
LABEL_FLOOR = -1
LABEL_WALL = -2
LABEL_CEILING = -3
LABEL_CLUTTER = -4  # distractors and any other furniture that is neither receptacle nor object
LABEL_ROBOT = -5  # a robot drawn in the scene (eval-embodied's Stretch)
OBJECT_LABEL_OFFSET = 1000


def object_label(object_id: int) -> int:
    return OBJECT_LABEL_OFFSET + object_id


@dataclass
class Part:
    """One coloured piece of a model, in the model's local frame."""

    mesh: trimesh.Trimesh
    color: Color
    collide: bool = True  # decorations (clock hands, slots, handles) are visual only
    roughness: float = 0.8
    metallic: float = 0.0


@dataclass(frozen=True)
class Rect:
    """An upward placement surface: the rectangle [x0, x1] x [y0, y1] at height z."""

    x0: float
    y0: float
    x1: float
    y1: float
    z: float
    clearance: float | None = None  # free height above the surface; None = open above

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        return self.x0 + margin <= x <= self.x1 - margin and self.y0 + margin <= y <= self.y1 - margin

    def rotated_translated(self, yaw_deg: int, dx: float, dy: float) -> Rect:
        """This rectangle after a rotation about z by a multiple of 90 degrees, then a shift."""
        corners = rotate_xy(np.array([[self.x0, self.y0], [self.x1, self.y1]]), yaw_deg)
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        return Rect(float(lo[0] + dx), float(lo[1] + dy), float(hi[0] + dx), float(hi[1] + dy), self.z, self.clearance)


class Shape(Protocol):
    """Anything that can list its parts: a procedural model, a loaded mesh file."""

    def parts(self) -> list[Part]: ...


@dataclass(frozen=True, eq=False)
class ReadyParts:
    """A shape whose parts are already built (room shells, clutter)."""

    items: tuple[Part, ...]

    def parts(self) -> list[Part]:
        return list(self.items)


def rotate_xy(points: np.ndarray, yaw_deg: float) -> np.ndarray:
    """Rotate (n, 2) points about the origin by yaw_deg (counter-clockwise seen from above)."""
    c, s = np.cos(np.deg2rad(yaw_deg)), np.sin(np.deg2rad(yaw_deg))
    return points @ np.array([[c, s], [-s, c]])


def parts_bounds(parts: Sequence[Part]) -> np.ndarray:
    """(2, 3) axis-aligned bounds [min, max] of all parts."""
    b = np.array([p.mesh.bounds for p in parts])
    return np.stack([b[:, 0].min(axis=0), b[:, 1].max(axis=0)])


def pose_matrix(position: Sequence[float], yaw_deg: float) -> np.ndarray:
    """4x4 pose: rotation about world z by yaw_deg, then translation."""
    c, s = np.cos(np.deg2rad(yaw_deg)), np.sin(np.deg2rad(yaw_deg))
    pose = np.eye(4)
    pose[:2, :2] = [[c, -s], [s, c]]
    pose[:3, 3] = position
    return pose


def scene_rng(scene_id: str, seed: int, stream: int = 0) -> np.random.Generator:
    """A generator that depends only on (scene_id, seed, stream); Python's hash() is salted per
    process. Stream 0 lays a procedural scene out; others serve later random choices."""
    digest = int.from_bytes(hashlib.sha256(scene_id.encode()).digest()[:8], "little")
    return np.random.default_rng([seed, digest] if stream == 0 else [seed, digest, stream])


def yaw_of(pose: np.ndarray) -> float:
    """The rotation about world z of a pose, degrees in (-180, 180]."""
    return float(np.rad2deg(np.arctan2(pose[1, 0], pose[0, 0])))


@dataclass(frozen=True, eq=False)
class Body:
    """Static scenery: floor, walls, ceiling, doors, distractor clutter."""

    name: str
    label: int
    shape: Shape
    pose: np.ndarray = field(default_factory=lambda: np.eye(4))  # world-from-local
    bounds: Bounds | None = None  # world axis-aligned bounding box, when the scene source knows it


@dataclass(frozen=True, eq=False)
class ReceptacleSpec:
    id: int  # 1, 2, ...
    category: str
    shape: Shape
    pose: np.ndarray  # 4x4 world-from-local; the local origin is the bottom centre
    surfaces: tuple[Rect, ...]  # upward placement surfaces, world frame
    bounds: Bounds  # world axis-aligned bounding box of the meshes
    group: int | None = None  # receptacles arranged together (a bed and its nightstands) share a group id

    @property
    def yaw_deg(self) -> float:
        return yaw_of(self.pose)


@dataclass(frozen=True, eq=False)
class ObjectSpec:
    id: int  # 1, 2, ...; label pictures show it as OBJECT_LABEL_OFFSET + id
    category: str
    receptacle_id: int  # FLOOR_ID (0) for the floor
    surface_index: int  # index into the receptacle's surfaces (0 for the floor)
    shape: Shape
    size: Size  # extent of the model along its local axes
    pose: np.ndarray  # intended 4x4 world-from-object; the local origin is the bottom centre
    bounds: Bounds  # intended world axis-aligned bounding box
    mass_kg: float | None = None  # None: a static object, it stays where it was put

    @property
    def position(self) -> tuple[float, float, float]:
        return tuple(float(v) for v in self.pose[:3, 3])


@dataclass(frozen=True)
class Light:
    kind: str  # "directional" (vector = direction) or "point" (vector = position)
    vector: tuple[float, float, float]
    color: Color


@dataclass(frozen=True)
class Lighting:
    ambient: Color
    lights: tuple[Light, ...]


DEFAULT_LIGHTING = Lighting(
    ambient=(0.35, 0.35, 0.35),
    lights=(
        Light("directional", (0.3, 0.6, -1.0), (0.8, 0.78, 0.72)),
        Light("directional", (-0.5, -0.3, -0.6), (0.3, 0.32, 0.35)),
    ),
)


@dataclass(frozen=True)
class Opening:
    """A door, a doorway or a window in one of the four walls of a box room.

    `wall` is "south" (y = y0), "north" (y = y1), "west" (x = x0) or "east" (x = x1); the
    opening spans [start, end] along it (world x for south/north, world y for west/east) and
    [bottom, top] in height. `keep_clear` is the floor in front of a door or doorway that
    furniture leaves free (its swing zone), None for windows.
    """

    kind: str  # "door" (a closed leaf), "doorway" (open, to another room of a home) or "window"
    wall: str
    start: float
    end: float
    bottom: float
    top: float
    keep_clear: Rect | None = None


@dataclass(frozen=True)
class Doorway:
    """An open doorway (no leaf) in the wall between two rooms of a home.

    `wall` is the side of rooms[0] it is in ("north": rooms[1] lies north of rooms[0], ...); it
    spans [start, end] along that wall (world x for south/north, world y for west/east) and
    [0, top] in height. `keep_clear` is the floor kept free on each side: in rooms[0], in rooms[1].
    """

    rooms: tuple[int, int]  # indices into SceneSpec.rooms
    wall: str
    start: float
    end: float
    top: float
    keep_clear: tuple[Rect, Rect]


@dataclass(frozen=True)
class RoomArea:
    """One room of a scene: its type and its floor rectangle [x0, x1] x [y0, y1] (inside its walls)."""

    room_type: str
    x0: float
    y0: float
    x1: float
    y1: float

    def contains(self, x: float, y: float) -> bool:
        return self.x0 <= x <= self.x1 and self.y0 <= y <= self.y1

    @property
    def area(self) -> float:
        return (self.x1 - self.x0) * (self.y1 - self.y0)


@dataclass(frozen=True)
class Room:
    """The scene's extent: the floor rectangle and the height of its walls (for a home of several
    rooms, the rectangle that holds them all)."""

    x0: float
    y0: float
    x1: float
    y1: float
    wall_height: float

    @property
    def width(self) -> float:
        return self.x1 - self.x0

    @property
    def depth(self) -> float:
        return self.y1 - self.y0

    @property
    def floor(self) -> Rect:
        return Rect(self.x0, self.y0, self.x1, self.y1, 0.0)


@dataclass(frozen=True, eq=False)
class SceneSpec:
    scene_id: str
    seed: int
    room: Room
    structure: tuple[Body, ...]  # floor, walls, ceiling, ... (static)
    receptacles: tuple[ReceptacleSpec, ...]
    objects: tuple[ObjectSpec, ...]
    lighting: Lighting = DEFAULT_LIGHTING
    room_type: str = "room"
    doors: tuple[Opening, ...] = ()  # in the outer walls (walls named as the extent's)
    windows: tuple[Opening, ...] = ()  # in the outer walls
    rooms: tuple[RoomArea, ...] = ()  # the rooms (one for a single room); room_type is "home" for several
    doorways: tuple[Doorway, ...] = ()  # open doorways between rooms

    def room_at(self, x: float, y: float) -> RoomArea | None:
        """The room whose floor holds the point (None: in a wall, a doorway or outside)."""
        return next((r for r in self.rooms if r.contains(x, y)), None)

    def receptacle(self, receptacle_id: int) -> ReceptacleSpec:
        return next(r for r in self.receptacles if r.id == receptacle_id)

    def object(self, object_id: int) -> ObjectSpec:
        return next(o for o in self.objects if o.id == object_id)

    def surface_of(self, obj: ObjectSpec) -> Rect:
        """The world-frame surface an object was placed on (the floor for FLOOR_ID)."""
        if obj.receptacle_id == FLOOR_ID:
            return self.room.floor
        return self.receptacle(obj.receptacle_id).surfaces[obj.surface_index]
