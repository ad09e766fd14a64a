"""Flat pieces of a mesh: a receptacle's upward surfaces, and a building shell split into floor,
walls and ceiling."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import trimesh

from spfactory.sim.scene import LABEL_CEILING, LABEL_FLOOR, LABEL_WALL, Body, Part, ReadyParts, Rect, Room
from spfactory.sim.scenes.sources import SceneLoadError

UP_COSINE = 0.9  # a face points up (or down) when its normal is within ~25 deg of the axis
LEVEL_GAP = 0.02  # faces closer than this in height are one level
MIN_SURFACE_AREA = 0.01  # m2 of upward faces for a receptacle surface
MIN_SURFACE_SIDE = 0.08  # m; narrower pieces (trims, leg tops) hold nothing
COVER_FRACTION = 0.5  # a level above covering this much of a surface limits its clearance
SHELL_BAND = 0.3  # m: the floor is searched this close to the shell's bottom, the ceiling to its top
SLAB_TOLERANCE = 0.02  # faces this close to the floor level (or below it) are floor
MIN_FLOOR_AREA = 0.5  # m2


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
