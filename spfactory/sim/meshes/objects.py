"""Procedural objects of the 9 categories: parts from (size, colours, variant), standing on z = 0."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh

from spfactory.sim.meshes.parts import (
    CERAMIC,
    CORNERS,
    DARK,
    FABRIC,
    GLASS,
    GREY_METAL,
    LEAF,
    METAL,
    PAGES,
    PAPER,
    PLASTIC,
    SOIL,
    WHITE,
    along_axis,
    box_on,
    cuboid,
    decoration,
    ellipsoid,
    fit_to_size,
    flat_bottomed,
    hull_mesh,
    part,
    revolved,
    scaled_color,
    slab,
    superellipsoid,
    tilted,
    upright_cylinder,
)
from spfactory.sim.scene import Color, Colors, Part, Size


def cushion(size: Size, colors: Colors, variant: int) -> list[Part]:
    w, d, h = size
    if variant == 2:  # round, with a button in the middle
        angles = np.linspace(-np.pi / 2, np.pi / 2, 9)
        body = revolved(w / 2 * (0.8 + 0.2 * np.cos(angles)), h / 2 * (1 + np.sin(angles)), 28)
        button = ellipsoid((0.03, 0.03, 0.012), (0, 0, h), (6, 8))
        return [part(body, colors[0], FABRIC), decoration(button, colors[1], FABRIC)]
    # A rounded box cut flat at the bottom: it lies still instead of rocking on a curve.
    cut = 0.15 * h
    mesh = flat_bottomed(superellipsoid((w, d, h + cut), (0, 0, (h - cut) / 2), 0.7 if variant == 0 else 0.8))
    return [part(mesh, colors[0], FABRIC)]


def potted_plant(size: Size, colors: Colors, variant: int) -> list[Part]:
    w, _, h = size
    pot_color, green = colors
    if variant == 0:  # a round pot and a bushy crown
        pot_h, pot_r = 0.38 * h, 0.34 * w
        parts = [part(revolved([0.75 * pot_r, pot_r, pot_r], [0.0, 0.9 * pot_h, pot_h]), pot_color, CERAMIC)]
        crown_h = h - 0.8 * pot_h
        parts.append(part(ellipsoid((0.8 * w, 0.8 * w, crown_h), (0, 0, h - crown_h / 2)), green, LEAF))
        for angle in (30, 150, 270):
            a = np.deg2rad(angle)
            blob = ellipsoid(
                (0.5 * w, 0.5 * w, 0.5 * crown_h), (0.25 * w * np.cos(a), 0.25 * w * np.sin(a), h - 0.6 * crown_h)
            )
            parts.append(part(blob, scaled_color(green, 0.85), LEAF))
        return fit_to_size(parts, size)
    if variant == 1:  # a tall square pot and long leaves fanning out
        pot_h, pot_w = 0.35 * h, 0.45 * w
        pot = hull_mesh(
            [[sx * 0.4 * pot_w, sy * 0.4 * pot_w, 0] for sx, sy in CORNERS]
            + [[sx * pot_w / 2, sy * pot_w / 2, pot_h] for sx, sy in CORNERS]
        )
        parts = [
            part(pot, pot_color, CERAMIC),
            decoration(
                slab(-0.45 * pot_w, 0.45 * pot_w, -0.45 * pot_w, 0.45 * pot_w, pot_h, pot_h + 0.003), SOIL, PAPER
            ),
        ]
        leaf_len = h - pot_h
        for i, (angle, tilt) in enumerate([(0, 10), (72, 28), (144, 22), (216, 30), (288, 18), (36, 40), (180, 38)]):
            length = leaf_len * (1.0 if i < 5 else 0.7)
            leaf = ellipsoid((0.07 * length, 0.025, length), (0, 0, length / 2), (6, 10))
            tilted(leaf, tilt, (np.cos(np.deg2rad(angle)), np.sin(np.deg2rad(angle)), 0), (0, 0, 0))
            parts.append(part(leaf.apply_translation((0, 0, pot_h - 0.02)), scaled_color(green, 1.0 - 0.05 * i), LEAF))
        return fit_to_size(parts, size)
    # a succulent: a low bowl pot and a rosette of plump leaves
    pot_h, pot_r = 0.45 * h, 0.5 * w
    parts = [
        part(revolved([0.7 * pot_r, pot_r, pot_r], [0.0, 0.85 * pot_h, pot_h]), pot_color, CERAMIC),
        decoration(upright_cylinder(0.92 * pot_r, 0.003, pot_h, 20), SOIL, PAPER),
    ]
    for ring, (count, radius, tilt, scale) in enumerate([(8, 0.28, 68, 1.0), (6, 0.15, 42, 0.85), (3, 0.05, 15, 0.7)]):
        for i in range(count):
            a = 2 * np.pi * (i + 0.5 * ring) / count
            leaf = ellipsoid((0.3 * w * scale, 0.16 * w * scale, 0.4 * h * scale), (0, 0, 0.2 * h * scale), (5, 8))
            tilted(leaf, tilt, (-np.sin(a), np.cos(a), 0), (0, 0, 0))
            parts.append(
                part(
                    leaf.apply_translation((radius * w * np.cos(a), radius * w * np.sin(a), pot_h - 0.01)),
                    scaled_color(green, 1.1 - 0.1 * ring),
                    LEAF,
                )
            )
    return fit_to_size(parts, size)


def _one_book(w: float, d: float, h: float, cover: Color) -> list[Part]:
    cover_t = min(0.003, h / 6)
    return [
        part(box_on((w, d, cover_t), 0, 0, 0), cover, PAPER),
        part(box_on((w, d, cover_t), 0, 0, h - cover_t), cover, PAPER),
        part(box_on((cover_t, d, h - 2 * cover_t), -w / 2 + cover_t / 2, 0, cover_t), cover, PAPER),
        part(box_on((w - 0.006, d - 0.006, h - 2 * cover_t), -0.001, 0, cover_t), PAGES, PAPER),
    ]


def book(size: Size, colors: Colors, variant: int) -> list[Part]:
    w, d, h = size
    if variant == 0:
        return _one_book(w, d, h, colors[0])
    if variant == 1:  # a stack of three, each a little smaller and turned
        parts, z = [], 0.0
        for i, (shrink, turn, share) in enumerate([(1.0, 0.0, 0.4), (0.92, 5.0, 0.32), (0.84, -4.0, 0.28)]):
            color = (colors[0], colors[1], scaled_color(colors[0], 0.6))[i]
            layer = _one_book(w * shrink, d * shrink, h * share, color)
            for p in layer:
                p.mesh.apply_transform(trimesh.transformations.rotation_matrix(np.deg2rad(turn), (0, 0, 1)))
                p.mesh.apply_translation((0, 0, z))
            parts += layer
            z += h * share
        return fit_to_size(parts, size)
    # upright, its spine to the front (-y): the lying book turned on its side
    parts = _one_book(d, h, w, colors[0])
    turn = np.eye(4)
    turn[:3, :3] = [[0, 0, 1], [1, 0, 0], [0, 1, 0]]  # lying x (spine side) -> y, y -> z, thickness -> x
    for p in parts:
        p.mesh.apply_transform(turn)
    return fit_to_size(parts, size)


_VASE_PROFILES = {  # (radius / max radius, height / total height)
    0: ([0.6, 1.0, 0.9, 0.42, 0.55], [0.0, 0.35, 0.6, 0.85, 1.0]),
    1: ([0.92, 1.0, 1.0, 0.96, 1.0], [0.0, 0.04, 0.9, 0.96, 1.0]),
    2: ([0.65, 1.0, 0.95, 0.32, 0.3, 0.38], [0.0, 0.3, 0.55, 0.75, 0.95, 1.0]),
    3: ([0.55, 0.9, 1.0, 0.97], [0.0, 0.35, 0.8, 1.0]),
}


def vase(size: Size, colors: Colors, variant: int) -> list[Part]:
    w, _, h = size
    radii, heights = _VASE_PROFILES[variant]
    r = w / 2
    body = revolved(r * np.array(radii), h * np.array(heights), 28)
    mouth = upright_cylinder(0.8 * r * radii[-1], 0.002, h - 0.001, 16)
    return [part(body, colors[0], CERAMIC), decoration(mouth, scaled_color(colors[0], 0.3), CERAMIC)]


def _clock_face(radius: float, y: float, z: float, x: float = 0.0) -> list[Part]:
    """A white dial facing -y with two hands."""
    face = along_axis(upright_cylinder(radius, 0.003, 0.0, 20), "y").apply_translation((x, y, z))
    hand_y = y - 0.004
    return [
        decoration(face, WHITE, CERAMIC),
        decoration(cuboid((0.005, 0.002, 0.75 * radius), (x, hand_y, z + 0.375 * radius)), DARK),
        decoration(cuboid((0.6 * radius, 0.002, 0.005), (x + 0.3 * radius, hand_y, z)), DARK),
    ]


def alarm_clock(size: Size, colors: Colors, variant: int) -> list[Part]:
    w, d, h = size
    if variant == 0:  # twin bells on a box
        bell_r = 0.12 * h
        body_h = h - 1.6 * bell_r
        parts = [part(box_on((w, d, body_h), 0, 0, 0), colors[0], PLASTIC)]
        parts += _clock_face(0.4 * min(w, body_h), -d / 2, body_h / 2)
        for sx in (-1, 1):
            parts.append(part(ellipsoid([2 * bell_r] * 3, (sx * 0.3 * w, 0, h - bell_r)), colors[1], METAL))
        return parts
    if variant == 1:  # digital: a wedge-topped box with a glowing display
        body = hull_mesh(
            [[sx * w / 2, y, 0] for sx in (-1, 1) for y in (-d / 2, d / 2)]
            + [[sx * w / 2, -d / 2 + 0.2 * d, h] for sx in (-1, 1)]
            + [[sx * w / 2, d / 2, h] for sx in (-1, 1)]
        )
        tilt = np.arctan2(0.2 * d, h)
        display = cuboid((0.8 * w, 0.002, 0.55 * h), (0, 0, 0))
        display.apply_transform(trimesh.transformations.rotation_matrix(-tilt, (1, 0, 0)))
        display.apply_translation((0, -d / 2 + 0.1 * d - 0.002, 0.5 * h))
        digits = cuboid((0.6 * w, 0.001, 0.25 * h), (0, 0, 0))
        digits.apply_transform(trimesh.transformations.rotation_matrix(-tilt, (1, 0, 0)))
        digits.apply_translation((0, -d / 2 + 0.1 * d - 0.0035, 0.5 * h))
        return [
            part(body, colors[0], PLASTIC),
            decoration(display, DARK, GLASS),
            decoration(digits, (0.95, 0.25, 0.15)),
        ]
    # round: a disc standing on two feet
    feet_h = 0.1 * h
    r = min(w / 2, (h - feet_h) / 2)
    body = along_axis(upright_cylinder(r, d, -d / 2, 28), "y").apply_translation((0, 0, feet_h + r))
    parts = [part(body, colors[0], METAL)]
    for sx in (-1, 1):
        parts.append(part(box_on((0.15 * w, 0.6 * d, feet_h + 0.2 * r), sx * 0.5 * r, 0, 0), colors[1], PLASTIC))
    parts += _clock_face(0.82 * r, -d / 2, feet_h + r)
    return fit_to_size(parts, size)


def laptop(size: Size, colors: Colors, variant: int) -> list[Part]:
    w, d, h = size
    shell, screen = colors
    if variant == 2:  # closed
        return [
            part(box_on((w, d, 0.55 * h), 0, 0, 0), shell, METAL),
            part(box_on((w, d, 0.45 * h), 0, 0, 0.55 * h), scaled_color(shell, 1.08), METAL),
            decoration(ellipsoid((0.04, 0.04, 0.001), (0, 0.02, h)), scaled_color(shell, 1.3), METAL),
        ]
    base_t, lid_t = 0.018, 0.007
    tilt = np.deg2rad(15 if variant == 0 else 35)
    base_d = d - (h - base_t) * np.tan(tilt)  # the lid leans back past the base
    lid_h = (h - base_t) / np.cos(tilt)
    y_hinge = -d / 2 + base_d
    base = box_on((w, base_d, base_t), 0, y_hinge - base_d / 2, 0)
    keyboard = box_on((w - 0.04, 0.45 * base_d, 0.002), 0, y_hinge - 0.38 * base_d, base_t - 0.001)
    hinge = trimesh.transformations.translation_matrix((0, y_hinge, base_t))
    lean = trimesh.transformations.rotation_matrix(-tilt, (1, 0, 0))
    lid = box_on((w, lid_t, lid_h), 0, -lid_t / 2, 0).apply_transform(hinge @ lean)
    display = box_on((w - 0.03, 0.002, lid_h - 0.03), 0, -lid_t - 0.0005, 0.015).apply_transform(hinge @ lean)
    parts = [
        part(base, shell, METAL),
        decoration(keyboard, DARK),
        part(lid, shell, METAL),
        decoration(display, screen, GLASS),
    ]
    return fit_to_size(parts, size)


def table_lamp(size: Size, colors: Colors, variant: int) -> list[Part]:
    w, _, h = size
    base_color, shade_color = colors
    if variant == 0:  # a cone shade on a thin stem
        shade_h = 0.38 * h
        return [
            part(revolved([0.3 * w, 0.27 * w, 0.05 * w], [0.0, 0.04, 0.06]), base_color, METAL),
            part(upright_cylinder(0.012, h - shade_h / 2 - 0.05, z0=0.05, sections=10), base_color, METAL),
            part(revolved([w / 2, 0.32 * w], [h - shade_h, h]), shade_color, FABRIC),
        ]
    if variant == 1:  # a drum shade on a ceramic body
        shade_h = 0.34 * h
        body_h = h - shade_h - 0.06
        body = revolved(0.24 * w * np.array([0.6, 1.0, 0.9, 0.35]), body_h * np.array([0.0, 0.35, 0.75, 1.0]), 24)
        return [
            part(body, base_color, CERAMIC),
            part(upright_cylinder(0.01, 0.06 + shade_h / 2, body_h, 8), GREY_METAL, METAL),
            part(upright_cylinder(w / 2, shade_h, h - shade_h, 28), shade_color, FABRIC),
        ]
    # a glass globe on a round foot
    foot_h = 0.3 * h
    return [
        part(revolved([0.34 * w, 0.3 * w, 0.22 * w], [0.0, 0.5 * foot_h, foot_h], 24), base_color, METAL),
        part(ellipsoid((w, w, h - foot_h + 0.01), (0, 0, (h + foot_h - 0.01) / 2), (12, 20)), shade_color, GLASS),
    ]


def toaster(size: Size, colors: Colors, variant: int) -> list[Part]:
    w, d, h = size
    body_color, trim = colors
    if variant == 2:  # retro: a rounded chrome body on feet
        body = superellipsoid((w, d, h - 0.012), (0, 0, 0.012 + (h - 0.012) / 2), 0.82, (12, 20))
        parts = [part(body, body_color, METAL)]
        parts += [
            part(box_on((0.03, 0.03, 0.02), sx * (w / 2 - 0.04), sy * (d / 2 - 0.03), 0), DARK, PLASTIC)
            for sx, sy in CORNERS
        ]
        slots = [(0.0, sy * 0.2 * d, 0.6 * w) for sy in (-1, 1)]
    else:
        parts = [part(box_on((w - 0.02, d, h - 0.002), 0, 0, 0), body_color, METAL if variant == 0 else PLASTIC)]
        parts.append(
            part(
                box_on((w, d - 0.02, h - 0.01), 0, 0, 0),
                scaled_color(body_color, 0.92),
                METAL if variant == 0 else PLASTIC,
            )
        )
        if variant == 0:
            slots = [(0.0, sy * 0.2 * d, 0.7 * w) for sy in (-1, 1)]
        else:
            slots = [(sx * 0.23 * w, sy * 0.2 * d, 0.38 * w) for sx in (-1, 1) for sy in (-1, 1)]
    for x, y, length in slots:
        parts.append(decoration(box_on((length, 0.03, 0.003), x, y, h - 0.0025), DARK))
    parts.append(decoration(box_on((0.02, 0.025, 0.02), w / 2 + 0.005, -0.1 * d, 0.6 * h), trim))
    return parts


def trash_can(size: Size, colors: Colors, variant: int) -> list[Part]:
    w, d, h = size
    body_color, trim = colors
    rim_h = 0.025
    if variant == 1:  # square, tapering to the bottom
        body = hull_mesh(
            [[sx * 0.42 * w, sy * 0.42 * d, 0.0] for sx, sy in CORNERS]
            + [[sx * (w / 2 - 0.008), sy * (d / 2 - 0.008), h - rim_h] for sx, sy in CORNERS]
        )
        return [
            part(body, body_color, PLASTIC),
            part(slab(-w / 2, w / 2, -d / 2, d / 2, h - rim_h, h), trim, PLASTIC),
            decoration(slab(-w / 2 + 0.02, w / 2 - 0.02, -d / 2 + 0.02, d / 2 - 0.02, h, h + 0.001), DARK),
        ]
    r = w / 2
    if variant == 2:  # a pedal bin: straight sides, a domed lid, a pedal at the front
        lid_h = 0.08 * h
        angles = np.linspace(0, np.pi / 2, 6)[:-1]
        return [
            part(upright_cylinder(r - 0.004, h - lid_h, 0.0, 28), body_color, METAL),
            part(revolved(r * np.cos(angles), (h - lid_h) + lid_h * np.sin(angles), 28), trim, METAL),
            decoration(slab(-0.05, 0.05, -r - 0.05, -r + 0.01, 0.01, 0.03), DARK),
        ]
    body = revolved([0.84 * r, r - 0.01], [0.0, h - rim_h])
    return [
        part(body, body_color, PLASTIC),
        part(upright_cylinder(r, rim_h, z0=h - rim_h), trim, PLASTIC),
        decoration(upright_cylinder(r - 0.02, 0.002, z0=h - 0.001), DARK),
    ]


OBJECT_BUILDERS: dict[str, Callable[[Size, Colors, int], list[Part]]] = {
    "cushion": cushion,
    "potted plant": potted_plant,
    "book": book,
    "vase": vase,
    "alarm clock": alarm_clock,
    "laptop": laptop,
    "table lamp": table_lamp,
    "toaster": toaster,
    "trash can": trash_can,
}


def build_object(category: str, size: Size, colors: Colors, variant: int = 0) -> list[Part]:
    return OBJECT_BUILDERS[category](size, colors, variant)
