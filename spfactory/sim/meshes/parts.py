"""Materials, primitive shapes and the pieces furniture shares (legs, fronts, boards) of the procedural meshes.

Every model is a list of coloured convex-ish parts in a local frame: z up, bottom at z = 0,
centred in x and y, front towards local -y (receptacles have their back at +y). Receptacles
also report their upward placement surfaces as axis-aligned rectangles in that frame; a
surface under a board has a `clearance`. Builders are pure functions of (size, colours,
variant), so a scene spec that stores those rebuilds identical meshes anywhere. The
collidable parts of a model span exactly its size (width x depth x height); decorations
(handles, taps, screens) are visual only and may stick out a little.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import trimesh

from spfactory.sim.scene import Color, Part, Rect, Size

# ---------------------------------------------------------------------------------------------
# Materials: how rough and how metallic a part's surface renders.


@dataclass(frozen=True)
class Material:
    roughness: float
    metallic: float = 0.0


WOOD = Material(0.6)
FABRIC = Material(0.95)
METAL = Material(0.3, 0.5)
CERAMIC = Material(0.2)
PLASTIC = Material(0.45)
STONE = Material(0.35)
GLASS = Material(0.08)
PAPER = Material(0.9)
LEAF = Material(0.7)
PAINT = Material(0.75)


def part(mesh: trimesh.Trimesh, color: Color, material: Material = WOOD, collide: bool = True) -> Part:
    return Part(mesh, tuple(float(c) for c in color), collide, material.roughness, material.metallic)


def decoration(mesh: trimesh.Trimesh, color: Color, material: Material = PLASTIC) -> Part:
    """A visual-only part (handles, screens, slots)."""
    return part(mesh, color, material, collide=False)


# ---------------------------------------------------------------------------------------------
# Primitive shapes.


def cuboid(extents: Sequence[float], center: Sequence[float]) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents, transform=trimesh.transformations.translation_matrix(center))


def box_on(extents: Sequence[float], x: float, y: float, z0: float) -> trimesh.Trimesh:
    """A box whose bottom face is centred at (x, y, z0)."""
    return cuboid(extents, (x, y, z0 + extents[2] / 2))


def slab(x0: float, x1: float, y0: float, y1: float, z0: float, z1: float) -> trimesh.Trimesh:
    """The box [x0, x1] x [y0, y1] x [z0, z1]."""
    return cuboid((abs(x1 - x0), abs(y1 - y0), abs(z1 - z0)), ((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2))


def hull_mesh(points: Sequence[Sequence[float]]) -> trimesh.Trimesh:
    return trimesh.convex.convex_hull(np.asarray(points, dtype=np.float64))


def revolved(radii: Sequence[float], heights: Sequence[float], sections: int = 24) -> trimesh.Trimesh:
    """A closed solid of revolution about z from a profile of (radius, height) samples; a profile
    that runs up the outside and back down the inside makes an open vessel (a bowl)."""
    profile = np.column_stack([np.r_[0.0, radii, 0.0], np.r_[heights[0], heights, heights[-1]]])
    return trimesh.creation.revolve(profile, sections=sections)


def upright_cylinder(radius: float, height: float, z0: float = 0.0, sections: int = 24) -> trimesh.Trimesh:
    """An upright cylinder on the z axis from z0 to z0 + height."""
    return revolved([radius, radius], [z0, z0 + height], sections)


def along_axis(mesh: trimesh.Trimesh, axis: str) -> trimesh.Trimesh:
    """A z-axis mesh turned so that its axis runs along x or y (about its own origin)."""
    rotation = trimesh.transformations.rotation_matrix(np.pi / 2, (0, 1, 0) if axis == "x" else (1, 0, 0))
    return mesh.apply_transform(rotation)


def superellipsoid(
    extents: Sequence[float], center: Sequence[float], squareness: float, count: Sequence[int] = (12, 16)
) -> trimesh.Trimesh:
    """A rounded box: a sphere pushed towards a cube (squareness 0 = sphere, towards 1 = box)."""
    sphere = trimesh.creation.uv_sphere(radius=1.0, count=list(count))
    v = sphere.vertices
    v = np.sign(v) * np.abs(v) ** (1.0 - squareness)
    sphere.vertices = v * (np.asarray(extents) / 2) + np.asarray(center)
    return sphere


def ellipsoid(extents: Sequence[float], center: Sequence[float], count: Sequence[int] = (10, 16)) -> trimesh.Trimesh:
    return superellipsoid(extents, center, 0.0, count)


def flat_bottomed(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Cut a mesh flat at z = 0 (vertices below are lifted), so it lies still instead of rocking."""
    mesh.vertices[:, 2] = np.maximum(mesh.vertices[:, 2], 0.0)
    return mesh


def tilted(mesh: trimesh.Trimesh, angle_deg: float, axis: Sequence[float], point: Sequence[float]) -> trimesh.Trimesh:
    return mesh.apply_transform(trimesh.transformations.rotation_matrix(np.deg2rad(angle_deg), axis, point))


def fit_to_size(parts: list[Part], size: Size) -> list[Part]:
    """Scale and shift parts so their collidable parts span exactly the size box (bottom at 0)."""
    solid = [p.mesh for p in parts if p.collide]
    lo = np.min([m.bounds[0] for m in solid], axis=0)
    hi = np.max([m.bounds[1] for m in solid], axis=0)
    scale = np.asarray(size) / (hi - lo)
    offset = -np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]]) * scale
    transform = np.diag([*scale, 1.0])
    transform[:3, 3] = offset
    for p in parts:
        p.mesh.apply_transform(transform)
    return parts


def scaled_color(color: Color, factor: float) -> Color:
    return tuple(float(c) for c in np.clip(np.asarray(color) * factor, 0.0, 1.0))


DARK: Color = (0.06, 0.06, 0.07)
GREY_METAL: Color = (0.62, 0.63, 0.65)
WHITE: Color = (0.92, 0.92, 0.90)
PAGES: Color = (0.92, 0.90, 0.84)
SOIL: Color = (0.22, 0.15, 0.10)

# ---------------------------------------------------------------------------------------------
# Receptacle helpers.

CORNERS = ((-1, -1), (-1, 1), (1, -1), (1, 1))


def table_legs(
    w: float, d: float, top: float, inset: float, leg_w: float, color: Color, round_legs: bool = False
) -> list[Part]:
    """Four legs from the floor to `top`, their outer faces `inset` in from the edges."""
    parts = []
    for sx, sy in CORNERS:
        x, y = sx * (w / 2 - inset - leg_w / 2), sy * (d / 2 - inset - leg_w / 2)
        if round_legs:
            leg = revolved([0.35 * leg_w, leg_w / 2], [0.0, top], 10).apply_translation((x, y, 0))
        else:
            leg = box_on((leg_w, leg_w, top), x, y, 0)
        parts.append(part(leg, color))
    return parts


def top_rect(w: float, d: float, z: float, clearance: float | None = None) -> Rect:
    return Rect(-w / 2, -d / 2, w / 2, d / 2, z, clearance)


def cabinet_fronts(
    x0: float,
    x1: float,
    z0: float,
    z1: float,
    y_front: float,
    columns: int,
    color: Color,
    handle: str = "bar",
    material: Material = WOOD,
) -> list[Part]:
    """Door or drawer fronts over [x0, x1] x [z0, z1] on the face y = y_front, with handles."""
    parts = []
    gap, width = 0.004, (x1 - x0) / columns
    for i in range(columns):
        a, b = x0 + i * width + gap, x0 + (i + 1) * width - gap
        parts.append(decoration(slab(a, b, y_front - 0.006, y_front, z0 + gap, z1 - gap), color, material))
        cx, top = (a + b) / 2, z1 - min(0.05, (z1 - z0) / 3)
        if handle == "bar":
            bar = slab(
                cx - min(0.07, width / 4), cx + min(0.07, width / 4), y_front - 0.026, y_front - 0.006, top - 0.012, top
            )
        elif handle == "door":  # a vertical bar beside the opening edge
            hx = b - 0.04 if i % 2 == 0 else a + 0.04
            bar = slab(
                hx - 0.006, hx + 0.006, y_front - 0.026, y_front - 0.006, (z0 + z1) / 2 - 0.08, (z0 + z1) / 2 + 0.08
            )
        else:  # knob
            bar = slab(cx - 0.012, cx + 0.012, y_front - 0.024, y_front - 0.006, top - 0.024, top)
        parts.append(decoration(bar, GREY_METAL, METAL))
    return parts


def drawer_rows(x0: float, x1: float, z0: float, z1: float, y_front: float, rows: int, color: Color) -> list[Part]:
    parts = []
    height = (z1 - z0) / rows
    for r in range(rows):
        parts += cabinet_fronts(x0, x1, z0 + r * height, z0 + (r + 1) * height, y_front, 1, color)
    return parts


def shelf_boards(
    x_half: float, y0: float, y1: float, tops: Sequence[float], t: float, color: Color, material: Material = WOOD
) -> tuple[list[Part], list[Rect]]:
    """Horizontal boards with their tops at `tops` (ascending); each is a surface, all but the
    highest with the clearance up to the next board."""
    parts, rects = [], []
    for i, z in enumerate(tops):
        parts.append(part(slab(-x_half, x_half, y0, y1, z - t, z), color, material))
        clearance = tops[i + 1] - t - z if i + 1 < len(tops) else None
        rects.append(Rect(-x_half, y0, x_half, y1, z, clearance))
    return parts, rects


def even_tops(bottom: float, top: float, spacing: float) -> list[float]:
    """Board tops from `bottom` to `top`, about `spacing` apart."""
    n = max(1, round((top - bottom) / spacing))
    return [float(z) for z in np.linspace(bottom, top, n + 1)]
