"""Procedural clutter: distractors on surfaces (never one of the 9 object categories) and the
furniture and fixtures that are not receptacles."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh

from spfactory.sim.meshes.parts import (
    CERAMIC,
    DARK,
    FABRIC,
    GLASS,
    GREY_METAL,
    LEAF,
    METAL,
    PAINT,
    PAPER,
    PLASTIC,
    WHITE,
    cabinet_fronts,
    decoration,
    ellipsoid,
    flat_bottomed,
    hull_mesh,
    part,
    revolved,
    scaled_color,
    slab,
    superellipsoid,
    table_legs,
    tilted,
    upright_cylinder,
)
from spfactory.sim.scene import Colors, Part, Size

# ---------------------------------------------------------------------------------------------
# Distractors on surfaces (never one of the 9 object categories).


def mug(size: Size, colors: Colors) -> list[Part]:
    w, d, h = size
    r = d / 2
    x = -(w - d) / 2  # the body on the left, the handle on the right
    parts = [
        part(upright_cylinder(r, h, 0.0, 20).apply_translation((x, 0, 0)), colors[0], CERAMIC),
        decoration(
            upright_cylinder(r - 0.005, 0.002, h - 0.001, 16).apply_translation((x, 0, 0)), scaled_color(colors[0], 0.4)
        ),
    ]
    hx0, hx1 = x + r - 0.004, w / 2
    for z0, z1, xa, xb in (
        (0.2 * h, 0.28 * h, hx0, hx1),
        (0.72 * h, 0.8 * h, hx0, hx1),
        (0.2 * h, 0.8 * h, hx1 - 0.008, hx1),
    ):
        parts.append(part(slab(xa, xb, -0.005, 0.005, z0, z1), colors[0], CERAMIC))
    return parts


def bowl(size: Size, colors: Colors) -> list[Part]:
    w, _, h = size
    r = w / 2
    return [
        part(
            revolved([0.5 * r, 0.85 * r, r, r - 0.006, 0.8 * r, 0.45 * r], [0.0, 0.5 * h, h, h, 0.5 * h, 0.12 * h], 24),
            colors[0],
            CERAMIC,
        )
    ]


def fruit_bowl(size: Size, colors: Colors) -> list[Part]:
    w, _, h = size
    r, bowl_h = w / 2, 0.55 * h
    parts = bowl((w, w, bowl_h), colors)
    fruit_r = min(0.045, h - bowl_h + 0.02)
    fruit_colors = [(0.75, 0.12, 0.08), (0.90, 0.55, 0.10), (0.55, 0.70, 0.15), (0.85, 0.75, 0.20), (0.70, 0.15, 0.10)]
    for i, (fx, fy) in enumerate([(0.0, 0.0), (0.45, 0.1), (-0.4, 0.25), (-0.15, -0.45), (0.3, -0.4)]):
        z = h - fruit_r if i == 0 else max(h - fruit_r - 0.015, fruit_r + 0.002)
        parts.append(part(ellipsoid([2 * fruit_r] * 3, (fx * r, fy * r, z), (8, 12)), fruit_colors[i], LEAF))
    return parts


def box(size: Size, colors: Colors) -> list[Part]:
    w, d, h = size
    return [
        part(slab(-w / 2 + 0.004, w / 2 - 0.004, -d / 2 + 0.004, d / 2 - 0.004, 0.0, h - 0.03), colors[0], PAPER),
        part(slab(-w / 2, w / 2, -d / 2, d / 2, h - 0.03, h), colors[1], PAPER),
    ]


def picture_frame(size: Size, colors: Colors) -> list[Part]:
    w, d, h = size
    lean = np.rad2deg(np.arctan2(d - 0.015, h))
    pivot = (0, -d / 2 + 0.015, 0)
    frame = tilted(
        slab(-w / 2, w / 2, -d / 2, -d / 2 + 0.015, 0.0, h / np.cos(np.deg2rad(lean))), -lean, (1, 0, 0), pivot
    )
    photo = tilted(slab(-w / 2 + 0.02, w / 2 - 0.02, -d / 2 - 0.001, -d / 2, 0.02, h - 0.02), -lean, (1, 0, 0), pivot)
    strut = slab(-0.01, 0.01, -d / 2 + 0.02, d / 2, 0.0, 0.006)
    frame.vertices[:, 2] = np.clip(frame.vertices[:, 2], 0.0, h)
    return [part(frame, colors[0]), decoration(photo, colors[1], PAPER), part(strut, colors[0])]


def candle(size: Size, colors: Colors) -> list[Part]:
    w, _, h = size
    return [
        part(upright_cylinder(w / 2, 0.015, 0.0, 16), GREY_METAL, METAL),
        part(upright_cylinder(0.38 * w, h - 0.03, 0.015, 16), colors[0], PAPER),
        part(upright_cylinder(0.004, 0.015, h - 0.015, 6), DARK),
    ]


def bottle(size: Size, colors: Colors) -> list[Part]:
    w, _, h = size
    r = w / 2
    return [
        part(
            revolved([0.95 * r, r, r, 0.45 * r, 0.35 * r], [0.0, 0.05 * h, 0.62 * h, 0.8 * h, 0.92 * h], 20),
            colors[0],
            GLASS,
        ),
        part(upright_cylinder(0.4 * r, 0.08 * h, 0.92 * h, 12), colors[1], PLASTIC),
    ]


def jar(size: Size, colors: Colors) -> list[Part]:
    w, _, h = size
    r = w / 2
    return [
        part(revolved([0.95 * r, r, r, 0.85 * r], [0.0, 0.05 * h, 0.8 * h, 0.85 * h], 20), colors[0], GLASS),
        part(upright_cylinder(0.88 * r, 0.15 * h, 0.85 * h, 20), colors[1], METAL),
    ]


def monitor(size: Size, colors: Colors) -> list[Part]:
    w, d, h = size
    screen_h = 0.62 * h
    shell = colors[0]
    return [
        part(slab(-0.12, 0.12, -d / 2, d / 2, 0.0, 0.015), shell, PLASTIC),
        part(slab(-0.025, 0.025, 0.02, 0.05, 0.015, h - screen_h / 2), shell, PLASTIC),
        part(slab(-w / 2, w / 2, -0.01, 0.02, h - screen_h, h), shell, PLASTIC),
        decoration(slab(-w / 2 + 0.01, w / 2 - 0.01, -0.012, -0.01, h - screen_h + 0.01, h - 0.01), colors[1], GLASS),
    ]


# ---------------------------------------------------------------------------------------------
# Furniture and fixtures that are not receptacles.


def dining_chair(size: Size, colors: Colors) -> list[Part]:
    w, d, h = size
    wood, seat = colors
    seat_z = 0.45
    parts = [
        part(slab(-w / 2, w / 2, -d / 2, d / 2 - 0.02, seat_z - 0.04, seat_z), seat, FABRIC),
        *table_legs(w, d, seat_z - 0.04, 0.01, 0.035, wood),
    ]
    for sx in (-1, 1):  # back posts
        parts.append(part(slab(sx * (w / 2 - 0.045), sx * (w / 2 - 0.01), d / 2 - 0.045, d / 2, seat_z, h), wood))
    parts.append(part(slab(-w / 2 + 0.045, w / 2 - 0.045, d / 2 - 0.035, d / 2 - 0.01, h - 0.22, h - 0.02), wood))
    return parts


def office_chair(size: Size, colors: Colors) -> list[Part]:
    w, d, h = size
    shell, frame = colors
    seat_z = 0.48
    parts = []
    for i in range(5):  # star base
        a = 2 * np.pi * i / 5 + np.pi / 2
        arm = slab(0.0, w / 2 - 0.03, -0.02, 0.02, 0.04, 0.07)
        arm.apply_transform(trimesh.transformations.rotation_matrix(a, (0, 0, 1)))
        caster = upright_cylinder(0.025, 0.04, 0.0, 8).apply_translation(
            ((w / 2 - 0.04) * np.cos(a), (w / 2 - 0.04) * np.sin(a), 0)
        )
        parts += [part(arm, frame, METAL), part(caster, DARK, PLASTIC)]
    parts.append(part(upright_cylinder(0.025, seat_z - 0.12, 0.07, 10), GREY_METAL, METAL))
    parts.append(
        part(
            flat_bottomed(superellipsoid((w - 0.08, d - 0.12, 0.1), (0, -0.03, 0.05), 0.8)).apply_translation(
                (0, 0, seat_z - 0.1)
            ),
            shell,
            FABRIC,
        )
    )
    parts.append(part(slab(-0.03, 0.03, d / 2 - 0.08, d / 2 - 0.05, seat_z - 0.05, seat_z + 0.15), frame, METAL))
    back = superellipsoid((w - 0.14, 0.07, h - seat_z - 0.12), (0, d / 2 - 0.035, (h + seat_z + 0.12) / 2), 0.8)
    parts.append(part(back, shell, FABRIC))
    return parts


def tv_stand(size: Size, colors: Colors) -> list[Part]:
    w, d, h = size
    body, fronts = colors
    parts = [
        part(slab(-w / 2, w / 2, -d / 2, d / 2, 0.06, h), body),
        part(slab(-w / 2 + 0.04, w / 2 - 0.04, -d / 2 + 0.04, d / 2, 0.0, 0.06), DARK, PLASTIC),
    ]
    return parts + cabinet_fronts(
        -w / 2 + 0.01, w / 2 - 0.01, 0.07, h - 0.01, -d / 2, 3 if w > 1.4 else 2, fronts, "bar"
    )


def tv(size: Size, colors: Colors) -> list[Part]:
    w, d, h = size
    panel_h = h - 0.06
    return [
        part(slab(-0.18, 0.18, -d / 2, d / 2, 0.0, 0.012), colors[0], METAL),
        part(slab(-0.03, 0.03, -0.01, 0.03, 0.012, 0.1), colors[0], METAL),
        part(slab(-w / 2, w / 2, -0.02, 0.02, 0.06, 0.06 + panel_h), colors[0], PLASTIC),
        decoration(slab(-w / 2 + 0.01, w / 2 - 0.01, -0.022, -0.02, 0.07, 0.05 + panel_h), colors[1], GLASS),
    ]


def wardrobe(size: Size, colors: Colors) -> list[Part]:
    w, d, h = size
    body, fronts = colors
    return [
        part(slab(-w / 2, w / 2, -d / 2 + 0.01, d / 2, 0.08, h - 0.03), body),
        part(slab(-w / 2, w / 2, -d / 2, d / 2, h - 0.03, h), body),
        part(slab(-w / 2 + 0.03, w / 2 - 0.03, -d / 2 + 0.04, d / 2, 0.0, 0.08), scaled_color(body, 0.6)),
        *cabinet_fronts(-w / 2, w / 2, 0.08, h - 0.03, -d / 2 + 0.01, 2 if w < 1.2 else 3, fronts, "door"),
    ]


def fridge(size: Size, colors: Colors) -> list[Part]:
    w, d, h = size
    split = 0.62 * h
    shell = colors[0]
    return [
        part(slab(-w / 2, w / 2, -d / 2 + 0.05, d / 2, 0.0, h), shell, METAL),
        part(slab(-w / 2 + 0.005, w / 2 - 0.005, -d / 2, -d / 2 + 0.05, 0.02, split - 0.005), shell, METAL),
        part(slab(-w / 2 + 0.005, w / 2 - 0.005, -d / 2, -d / 2 + 0.05, split + 0.005, h - 0.01), shell, METAL),
        decoration(
            slab(w / 2 - 0.06, w / 2 - 0.045, -d / 2 - 0.03, -d / 2, split - 0.45, split - 0.1), GREY_METAL, METAL
        ),
        decoration(
            slab(w / 2 - 0.06, w / 2 - 0.045, -d / 2 - 0.03, -d / 2, split + 0.08, split + 0.35), GREY_METAL, METAL
        ),
    ]


def upper_cabinet(size: Size, colors: Colors) -> list[Part]:
    """Wall cabinets over a counter; the local origin is at their bottom."""
    w, d, h = size
    doors = max(1, round(w / 0.5))
    parts = [part(slab(-w / 2, w / 2, -d / 2 + 0.01, d / 2, 0.0, h), colors[0], PAINT)]
    for i in range(doors):
        a, b = -w / 2 + i * w / doors + 0.003, -w / 2 + (i + 1) * w / doors - 0.003
        parts.append(decoration(slab(a, b, -d / 2 - 0.005, -d / 2 + 0.01, 0.004, h - 0.004), colors[0], PAINT))
        hx = b - 0.04 if i % 2 == 0 else a + 0.04
        parts.append(
            decoration(slab(hx - 0.006, hx + 0.006, -d / 2 - 0.025, -d / 2 - 0.005, 0.03, 0.16), GREY_METAL, METAL)
        )
    return parts


def toilet(size: Size, colors: Colors) -> list[Part]:
    w, d, h = size
    seat_z = 0.41
    tank_d = 0.18
    bowl_len = d - tank_d + 0.14  # its back end hides in the tank
    bowl_y = -d / 2 + bowl_len / 2
    pedestal = hull_mesh(
        [[sx * 0.12, y, 0.0] for sx in (-1, 1) for y in (bowl_y - 0.12, d / 2 - tank_d)]
        + [[sx * 0.15, y, 0.22] for sx in (-1, 1) for y in (bowl_y - 0.2, d / 2 - tank_d)]
    )
    bowl_mesh = ellipsoid((w - 0.02, bowl_len, 0.44), (0, bowl_y, seat_z - 0.02))
    bowl_mesh.vertices[:, 2] = np.minimum(bowl_mesh.vertices[:, 2], seat_z - 0.02)  # cut flat under the seat
    return [
        part(pedestal, WHITE, CERAMIC),
        part(bowl_mesh, WHITE, CERAMIC),
        part(ellipsoid((w, bowl_len - 0.01, 0.05), (0, bowl_y, seat_z), (6, 20)), colors[0], PLASTIC),
        part(slab(-w / 2 + 0.01, w / 2 - 0.01, d / 2 - tank_d, d / 2, seat_z, h - 0.02), WHITE, CERAMIC),
        part(slab(-w / 2, w / 2, d / 2 - tank_d - 0.01, d / 2, h - 0.02, h), WHITE, CERAMIC),
    ]


def bathtub(size: Size, colors: Colors) -> list[Part]:
    w, d, h = size
    rim = 0.08
    return [
        part(slab(-w / 2, w / 2, -d / 2, d / 2, 0.0, 0.12), colors[0], CERAMIC),
        part(slab(-w / 2, w / 2, -d / 2, -d / 2 + rim, 0.12, h), colors[0], CERAMIC),
        part(slab(-w / 2, w / 2, d / 2 - rim, d / 2, 0.12, h), colors[0], CERAMIC),
        part(slab(-w / 2, -w / 2 + rim, -d / 2 + rim, d / 2 - rim, 0.12, h), colors[0], CERAMIC),
        part(slab(w / 2 - rim, w / 2, -d / 2 + rim, d / 2 - rim, 0.12, h), colors[0], CERAMIC),
        decoration(
            slab(-w / 2 + rim, w / 2 - rim, -d / 2 + rim, d / 2 - rim, 0.12, 0.121),
            scaled_color(colors[0], 0.93),
            CERAMIC,
        ),
        decoration(upright_cylinder(0.02, 0.12, h, 10).apply_translation((w / 2 - rim / 2, 0, 0)), GREY_METAL, METAL),
    ]


def mirror(size: Size, colors: Colors) -> list[Part]:
    w, d, h = size
    return [
        part(slab(-w / 2, w / 2, -d / 2 + 0.01, d / 2, 0.0, h), colors[0]),
        decoration(slab(-w / 2 + 0.03, w / 2 - 0.03, -d / 2, -d / 2 + 0.01, 0.03, h - 0.03), (0.42, 0.50, 0.56), GLASS),
    ]


def rug(size: Size, colors: Colors) -> list[Part]:
    w, d, h = size
    return [
        part(slab(-w / 2, w / 2, -d / 2, d / 2, 0.0, h), colors[1], FABRIC),
        decoration(slab(-w / 2 + 0.08, w / 2 - 0.08, -d / 2 + 0.08, d / 2 - 0.08, h, h + 0.0005), colors[0], FABRIC),
    ]


CLUTTER_BUILDERS: dict[str, Callable[[Size, Colors], list[Part]]] = {
    "mug": mug,
    "bowl": bowl,
    "fruit bowl": fruit_bowl,
    "box": box,
    "picture frame": picture_frame,
    "candle": candle,
    "bottle": bottle,
    "jar": jar,
    "monitor": monitor,
    "dining chair": dining_chair,
    "office chair": office_chair,
    "tv stand": tv_stand,
    "tv": tv,
    "wardrobe": wardrobe,
    "fridge": fridge,
    "upper cabinet": upper_cabinet,
    "toilet": toilet,
    "bathtub": bathtub,
    "mirror": mirror,
    "rug": rug,
}
