"""Procedural receptacles: parts and upward placement surfaces from (size, colours, variant).

Rule for receptacles: every upward-facing face that can be seen from above a surface
rectangle lies at that rectangle's height (or is itself a surface), so upward pixels of a
receptacle over its surfaces are the surfaces: lower shelves are surfaces too, and parts
under a surface (a fireplace floor, table feet) slope instead of facing up.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from spfactory.sim.meshes.parts import (
    CERAMIC,
    CORNERS,
    DARK,
    FABRIC,
    GLASS,
    GREY_METAL,
    METAL,
    PAINT,
    PLASTIC,
    STONE,
    WHITE,
    WOOD,
    along_axis,
    box_on,
    cabinet_fronts,
    decoration,
    drawer_rows,
    even_tops,
    hull_mesh,
    part,
    revolved,
    scaled_color,
    shelf_boards,
    slab,
    superellipsoid,
    table_legs,
    tilted,
    top_rect,
    upright_cylinder,
)
from spfactory.sim.scene import Colors, Part, Rect, Size


@dataclass
class ReceptacleModel:
    parts: list[Part]
    surfaces: list[Rect]


def table(size: Size, colors: Colors, variant: int) -> ReceptacleModel:
    w, d, h = size
    top_t, wood, legs = 0.04, colors[0], colors[1]
    leg_top = h - top_t
    parts = [part(slab(-w / 2, w / 2, -d / 2, d / 2, leg_top, h), wood)]
    if variant == 0:  # square legs and an apron
        parts += table_legs(w, d, leg_top, 0.05, 0.06, legs)
        ax, ay = w / 2 - 0.08, d / 2 - 0.08
        for sy in (-1, 1):
            parts.append(part(slab(-ax, ax, sy * ay - 0.01, sy * ay + 0.01, leg_top - 0.08, leg_top), legs))
        for sx in (-1, 1):
            parts.append(part(slab(sx * ax - 0.01, sx * ax + 0.01, -ay, ay, leg_top - 0.08, leg_top), legs))
    elif variant == 1:  # tapered round legs
        parts += table_legs(w, d, leg_top, 0.07, 0.055, legs, round_legs=True)
    else:  # trestle: two panels on sloped feet, a beam between them
        for sx in (-1, 1):
            x = sx * (w / 2 - 0.25)
            yd = d / 2 - 0.08
            foot = hull_mesh(
                [[x + a, y, 0] for a in (-0.06, 0.06) for y in (-yd, yd)]
                + [[x + a, y, 0.07] for a in (-0.025, 0.025) for y in (-yd, yd)]
            )
            parts += [part(foot, legs), part(slab(x - 0.025, x + 0.025, -yd, yd, 0.07, leg_top), legs)]
        parts.append(part(slab(-(w / 2 - 0.25), w / 2 - 0.25, -0.03, 0.03, leg_top - 0.1, leg_top), legs))
    return ReceptacleModel(parts, [top_rect(w, d, h)])


def coffee_table(size: Size, colors: Colors, variant: int) -> ReceptacleModel:
    w, d, h = size
    top_t, wood, legs = 0.04, colors[0], colors[1]
    leg_top = h - top_t
    if variant == 0:  # legs and a lower shelf, which is a surface too
        leg_w, inset = 0.05, 0.03
        parts = [
            part(slab(-w / 2, w / 2, -d / 2, d / 2, leg_top, h), wood),
            *table_legs(w, d, leg_top, inset, leg_w, legs),
        ]
        sx, sy = w / 2 - inset - leg_w, d / 2 - inset - leg_w
        parts.append(part(slab(-sx, sx, -sy, sy, 0.10, 0.12), wood))
        return ReceptacleModel(parts, [Rect(-sx, -sy, sx, sy, 0.12, leg_top - 0.12), top_rect(w, d, h)])
    if variant == 1:  # a block on a recessed plinth
        parts = [
            part(slab(-w / 2, w / 2, -d / 2, d / 2, leg_top, h), wood),
            part(slab(-w / 2 + 0.03, w / 2 - 0.03, -d / 2 + 0.03, d / 2 - 0.03, 0.05, leg_top), legs),
            part(slab(-w / 2 + 0.08, w / 2 - 0.08, -d / 2 + 0.08, d / 2 - 0.08, 0.0, 0.05), DARK),
        ]
        return ReceptacleModel(parts, [top_rect(w, d, h)])
    # round: a disc on four round legs; the surface is the square inside the disc
    r = w / 2
    parts = [part(upright_cylinder(r, top_t, leg_top, 36), wood)]
    for angle in (45, 135, 225, 315):
        a = np.deg2rad(angle)
        leg = revolved([0.018, 0.026], [0.0, leg_top], 10).apply_translation(
            (0.62 * r * np.cos(a), 0.62 * r * np.sin(a), 0)
        )
        parts.append(part(leg, legs))
    half = 0.98 * r / np.sqrt(2)
    return ReceptacleModel(parts, [Rect(-half, -half, half, half, h)])


def end_table(size: Size, colors: Colors, variant: int) -> ReceptacleModel:
    w, d, h = size
    top_t, wood, legs = 0.03, colors[0], colors[1]
    leg_top = h - top_t
    if variant == 0:  # thin legs and a lower shelf
        leg_w, inset = 0.035, 0.02
        sx, sy = w / 2 - inset - leg_w, d / 2 - inset - leg_w
        parts = [
            part(slab(-w / 2, w / 2, -d / 2, d / 2, leg_top, h), wood),
            *table_legs(w, d, leg_top, inset, leg_w, legs),
            part(slab(-sx, sx, -sy, sy, 0.16, 0.18), wood),
        ]
        return ReceptacleModel(parts, [Rect(-sx, -sy, sx, sy, 0.18, leg_top - 0.18), top_rect(w, d, h)])
    if variant == 1:  # round top on a stem and a sloped base
        r = w / 2
        parts = [
            part(upright_cylinder(r, top_t, leg_top, 32), wood),
            part(upright_cylinder(0.025, leg_top, 0.0, 12), legs),
            part(revolved([0.5 * r, 0.02], [0.0, 0.5 * r - 0.02], 24), legs),  # steep: not a surface
        ]
        half = 0.98 * r / np.sqrt(2)
        return ReceptacleModel(parts, [Rect(-half, -half, half, half, h)])
    # an open cube: top, sides, back and a floor board inside, which is a surface
    t = 0.02
    parts = [
        part(slab(-w / 2, w / 2, -d / 2, d / 2, leg_top, h), wood),
        part(slab(-w / 2, -w / 2 + t, -d / 2, d / 2, 0.0, leg_top), wood),
        part(slab(w / 2 - t, w / 2, -d / 2, d / 2, 0.0, leg_top), wood),
        part(slab(-w / 2 + t, w / 2 - t, d / 2 - t, d / 2, 0.0, leg_top), legs),
        part(slab(-w / 2 + t, w / 2 - t, -d / 2, d / 2 - t, 0.0, t), wood),
    ]
    inner = Rect(-w / 2 + t, -d / 2, w / 2 - t, d / 2 - t, t, leg_top - t)
    return ReceptacleModel(parts, [inner, top_rect(w, d, h)])


def desk(size: Size, colors: Colors, variant: int) -> ReceptacleModel:
    w, d, h = size
    top_t, wood, frame = 0.03, colors[0], colors[1]
    leg_top = h - top_t
    parts = [part(slab(-w / 2, w / 2, -d / 2, d / 2, leg_top, h), wood)]
    if variant == 0:  # two legs on the left, a drawer pedestal on the right
        for sy in (-1, 1):
            parts.append(part(box_on((0.05, 0.05, leg_top), -w / 2 + 0.06, sy * (d / 2 - 0.06), 0), frame))
        ped_w, ped_x0 = 0.40, w / 2 - 0.43
        parts.append(part(slab(ped_x0, ped_x0 + ped_w, -d / 2 + 0.03, d / 2 - 0.03, 0.0, leg_top), frame))
        parts += drawer_rows(ped_x0, ped_x0 + ped_w, 0.02, leg_top, -d / 2 + 0.03, 3, wood)
    elif variant == 1:  # a writing desk: tapered legs, an apron with a drawer
        parts += table_legs(w, d, leg_top, 0.03, 0.045, frame, round_legs=True)
        ax, ay = w / 2 - 0.06, d / 2 - 0.06
        parts.append(part(slab(-ax, ax, -ay, ay, leg_top - 0.1, leg_top), frame))
        parts += cabinet_fronts(-0.3 * w, 0.3 * w, leg_top - 0.1, leg_top, -ay, 1, wood, "knob")
    else:  # two side panels and a modesty panel at the back
        for sx in (-1, 1):
            parts.append(part(slab(sx * (w / 2 - 0.03), sx * w / 2, -d / 2 + 0.02, d / 2, 0.0, leg_top), frame))
        parts.append(part(slab(-w / 2 + 0.03, w / 2 - 0.03, d / 2 - 0.05, d / 2 - 0.03, leg_top - 0.4, leg_top), frame))
    return ReceptacleModel(parts, [top_rect(w, d, h)])


def nightstand(size: Size, colors: Colors, variant: int) -> ReceptacleModel:
    w, d, h = size
    top_t, t, wood, body = 0.025, 0.02, colors[0], colors[1]
    under = h - top_t
    parts = [part(slab(-w / 2, w / 2, -d / 2, d / 2, under, h), wood)]
    front = -d / 2 + 0.01
    if variant == 0:  # a drawer over an open niche; the niche floor is a surface
        drawer_z = under - 0.17
        parts += [
            part(slab(-w / 2 + 0.01, -w / 2 + 0.01 + t, front, d / 2 - 0.01, 0.0, under), body),
            part(slab(w / 2 - 0.01 - t, w / 2 - 0.01, front, d / 2 - 0.01, 0.0, under), body),
            part(slab(-w / 2 + 0.01 + t, w / 2 - 0.01 - t, d / 2 - 0.01 - t, d / 2 - 0.01, 0.0, under), body),
            part(slab(-w / 2 + 0.01 + t, w / 2 - 0.01 - t, front, d / 2 - 0.01 - t, 0.0, 0.08), body),
            part(slab(-w / 2 + 0.01 + t, w / 2 - 0.01 - t, front, d / 2 - 0.01 - t, drawer_z, under), body),
        ]
        parts += cabinet_fronts(-w / 2 + 0.01, w / 2 - 0.01, drawer_z, under, front, 1, wood, "knob")
        niche = Rect(-w / 2 + 0.01 + t, front, w / 2 - 0.01 - t, d / 2 - 0.01 - t, 0.08, drawer_z - 0.08)
        return ReceptacleModel(parts, [niche, top_rect(w, d, h)])
    base = 0.0 if variant == 1 else 0.18
    parts.append(part(slab(-w / 2 + 0.01, w / 2 - 0.01, front, d / 2 - 0.01, base, under), body))
    if variant == 1:  # two drawers
        parts += drawer_rows(-w / 2 + 0.01, w / 2 - 0.01, 0.04, under, front, 2, wood)
    else:  # one drawer on legs
        parts += table_legs(w - 0.02, d - 0.02, base, 0.01, 0.03, body, round_legs=True)
        parts += cabinet_fronts(-w / 2 + 0.01, w / 2 - 0.01, base, under, front, 1, wood, "knob")
    return ReceptacleModel(parts, [top_rect(w, d, h)])


def chest_of_drawers(size: Size, colors: Colors, variant: int) -> ReceptacleModel:
    w, d, h = size
    top_t, wood, body = 0.025, colors[0], colors[1]
    under, front = h - top_t, -d / 2 + 0.01
    parts = [part(slab(-w / 2, w / 2, -d / 2, d / 2, under, h), wood)]
    x0, x1 = -w / 2 + 0.01, w / 2 - 0.01
    if variant == 2:  # a sideboard on legs with doors
        base = 0.14
        parts.append(part(slab(x0, x1, front, d / 2 - 0.01, base, under), body))
        parts += table_legs(w - 0.02, d - 0.02, base, 0.02, 0.04, body, round_legs=True)
        parts += cabinet_fronts(x0, x1, base, under, front, 2 if w < 1.0 else 3, wood, "door")
        return ReceptacleModel(parts, [top_rect(w, d, h)])
    plinth = 0.07
    parts += [
        part(slab(x0, x1, front, d / 2 - 0.01, plinth, under), body),
        part(slab(x0 + 0.03, x1 - 0.03, front + 0.03, d / 2 - 0.01, 0.0, plinth), scaled_color(body, 0.6)),
    ]
    rows = max(3, min(5, round((under - plinth) / 0.2)))
    row_h = (under - plinth) / rows
    if variant == 1:  # the top row is two small drawers
        parts += drawer_rows(x0, x1, plinth, under - row_h, front, rows - 1, wood)
        parts += cabinet_fronts(x0, x1, under - row_h, under, front, 2, wood, "knob")
    else:
        parts += drawer_rows(x0, x1, plinth, under, front, rows, wood)
    return ReceptacleModel(parts, [top_rect(w, d, h)])


def bench(size: Size, colors: Colors, variant: int) -> ReceptacleModel:
    w, d, h = size
    pad, wood = colors[0], colors[1]
    if variant == 0:  # an upholstered pad on legs
        parts = [part(slab(-w / 2, w / 2, -d / 2, d / 2, h - 0.08, h), pad, FABRIC)]
        parts += table_legs(w, d, h - 0.08, 0.04, 0.045, wood, round_legs=True)
    elif variant == 1:  # a wooden slab on two panels
        parts = [part(slab(-w / 2, w / 2, -d / 2, d / 2, h - 0.05, h), wood)]
        for sx in (-1, 1):
            x = sx * (w / 2 - 0.12)
            parts.append(part(slab(x - 0.025, x + 0.025, -d / 2 + 0.02, d / 2 - 0.02, 0.0, h - 0.05), wood))
    else:  # a storage box with a cushioned lid
        parts = [
            part(slab(-w / 2 + 0.01, w / 2 - 0.01, -d / 2 + 0.01, d / 2 - 0.01, 0.0, h - 0.05), wood),
            part(slab(-w / 2, w / 2, -d / 2, d / 2, h - 0.05, h), pad, FABRIC),
        ]
        parts += cabinet_fronts(
            -w / 2 + 0.01, w / 2 - 0.01, 0.03, h - 0.06, -d / 2 + 0.01, 2, scaled_color(wood, 1.1), "knob"
        )
    return ReceptacleModel(parts, [top_rect(w, d, h)])


def _seating(size: Size, colors: Colors, variant: int, seats: int) -> ReceptacleModel:
    """A couch (seats > 1) or an armchair: base, back, arms, seat cushions (the surface)."""
    w, d, h = size
    fabric, legs = colors
    seat_z = float(np.clip(0.5 * h, 0.40, 0.47))
    seat_t = 0.12
    arm_w = {0: 0.16, 1: 0.19, 2: 0.08}[variant] if seats > 1 else {0: 0.15, 1: 0.12, 2: 0.07}[variant]
    leg_h = 0.16 if variant == 2 else 0.06
    back_d = 0.12 if variant == 2 else 0.18
    cushion_d = 0.0 if variant == 2 else 0.15
    arm_top = seat_z + (0.14 if variant == 2 else 0.20)
    base_z = seat_z - seat_t
    parts = [
        part(slab(-w / 2, w / 2, -d / 2, d / 2, leg_h, base_z), fabric, FABRIC),
        part(slab(-w / 2, w / 2, d / 2 - back_d, d / 2, base_z, h), fabric, FABRIC),
    ]
    for sx in (-1, 1):
        x_in, x_out = sx * (w / 2 - arm_w), sx * w / 2
        if variant == 2:  # thin arms
            parts.append(part(slab(x_in, x_out, -d / 2, d / 2 - back_d, base_z, arm_top), fabric, FABRIC))
        else:
            roll = arm_w / 2 if variant == 1 else 0.0
            parts.append(part(slab(x_in, x_out, -d / 2, d / 2 - back_d, base_z, arm_top - roll), fabric, FABRIC))
            if roll:
                cylinder = along_axis(upright_cylinder(roll, d - back_d, -(d - back_d) / 2, 16), "y")
                cylinder.apply_translation(((x_in + x_out) / 2, -back_d / 2, arm_top - roll))
                parts.append(part(cylinder, fabric, FABRIC))
        for sy in (-1, 1):
            leg = box_on((0.05, 0.05, leg_h), sx * (w / 2 - 0.06), sy * (d / 2 - 0.06), 0)
            parts.append(part(leg, legs, METAL if variant == 2 else WOOD))
    if variant == 1 and seats == 1:  # wings beside the head
        for sx in (-1, 1):
            wing = slab(sx * (w / 2 - arm_w), sx * w / 2, d / 2 - back_d - 0.28, d / 2 - back_d, arm_top, h - 0.08)
            parts.append(part(wing, fabric, FABRIC))
    inner = w / 2 - arm_w
    back_y = d / 2 - back_d - cushion_d
    cushion_w = 2 * inner / seats
    seat_color = scaled_color(fabric, 1.12)
    for i in range(seats):
        x0 = -inner + i * cushion_w
        parts.append(part(slab(x0, x0 + cushion_w, -d / 2, back_y, base_z, seat_z), seat_color, FABRIC))
        if i:  # a seam between cushions
            parts.append(
                decoration(
                    slab(x0 - 0.003, x0 + 0.003, -d / 2, back_y, seat_z, seat_z + 0.002),
                    scaled_color(fabric, 0.7),
                    FABRIC,
                )
            )
        if cushion_d:
            back = superellipsoid(
                (cushion_w - 0.02, cushion_d, h - seat_z - 0.05),
                (x0 + cushion_w / 2, back_y + cushion_d / 2, (seat_z + h - 0.05) / 2),
                0.75,
            )
            parts.append(part(tilted(back, -8, (1, 0, 0), (0, back_y, seat_z)), seat_color, FABRIC))
    return ReceptacleModel(parts, [Rect(-inner, -d / 2, inner, back_y, seat_z)])


def couch(size: Size, colors: Colors, variant: int) -> ReceptacleModel:
    return _seating(size, colors, variant, 2 if size[0] < 1.8 else 3)


def armchair(size: Size, colors: Colors, variant: int) -> ReceptacleModel:
    return _seating(size, colors, variant, 1)


def bed(size: Size, colors: Colors, variant: int) -> ReceptacleModel:
    w, d, h = size
    frame, bedding = colors
    top = float(np.clip(0.5 * h, 0.45, 0.65))  # the duvet's top: the surface
    duvet_t, mattress_t = 0.03, 0.20
    mattress_top = top - duvet_t
    frame_top = mattress_top - mattress_t
    head_t = 0.10 if variant == 1 else 0.05
    foot_t = 0.05 if variant == 2 else 0.0
    y_foot, y_head = -d / 2 + foot_t, d / 2 - head_t
    material = FABRIC if variant == 1 else WOOD
    parts = [part(slab(-w / 2, w / 2, y_head, d / 2, 0.0, h), frame, material)]
    frame_z = 0.0 if variant == 1 else 0.10
    parts.append(part(slab(-w / 2, w / 2, y_foot, y_head, frame_z, frame_top), frame, material))
    if variant != 1:
        parts += table_legs(w, d - head_t - foot_t, frame_z, 0.02, 0.06, scaled_color(frame, 0.8))
        for p in parts[-4:]:
            p.mesh.apply_translation((0, (foot_t - head_t) / 2, 0))
    if variant == 2:
        parts.append(part(slab(-w / 2, w / 2, -d / 2, y_foot, 0.0, top + 0.12), frame))
    mx, m_y0 = w / 2 - 0.025, y_foot + 0.015
    sheet = scaled_color(bedding, 1.15) if max(bedding) < 0.8 else (0.94, 0.94, 0.92)
    parts.append(part(slab(-mx, mx, m_y0, y_head - 0.01, frame_top, mattress_top), sheet, FABRIC))
    # The duvet covers all but the pillows' end and drapes over the sides and the foot.
    y_fold, dx, d_y0 = y_head - 0.52, mx + 0.012, m_y0 - 0.012
    parts.append(part(slab(-dx, dx, d_y0, y_fold, mattress_top, top), bedding, FABRIC))
    parts.append(part(slab(-dx, dx, d_y0, m_y0, mattress_top - 0.17, mattress_top), bedding, FABRIC))
    for sx in (-1, 1):
        parts.append(part(slab(sx * mx, sx * dx, d_y0, y_fold, mattress_top - 0.17, mattress_top), bedding, FABRIC))
    parts.append(part(slab(-dx, dx, y_fold, y_fold + 0.12, mattress_top, top + 0.012), sheet, FABRIC))
    pillows = 1 if w < 1.25 else 2
    pillow_w = min(0.65, (2 * mx - 0.06) / pillows - 0.04)
    for i in range(pillows):
        x = (i - (pillows - 1) / 2) * (pillow_w + 0.04)
        pillow = superellipsoid((pillow_w, 0.36, 0.16), (x, y_head - 0.22, mattress_top + 0.05), 0.7)
        parts.append(part(pillow, sheet, FABRIC))
    surface = Rect(-mx + 0.04, m_y0 + 0.03, mx - 0.04, y_fold - 0.02, top)
    return ReceptacleModel(parts, [surface])


def kitchen_counter(size: Size, colors: Colors, variant: int) -> ReceptacleModel:
    """Cabinets under a worktop; variants with a sink, a hob, or a bathroom vanity's basin.
    The worktop's surfaces leave out the sink, hob or basin."""
    w, d, h = size
    fronts, worktop = colors
    top_t = 0.03 if variant == 3 else 0.04
    plinth, under, front = 0.1, h - top_t, -d / 2 + 0.03  # handles stay within the worktop
    parts = [
        part(slab(-w / 2, w / 2, front + 0.05, d / 2, 0.0, plinth), DARK, PLASTIC),
        part(slab(-w / 2, w / 2, front, d / 2, plinth, under), fronts, PAINT),
        part(slab(-w / 2, w / 2, -d / 2, d / 2, under, h), worktop, STONE),
    ]
    doors = max(1, round(w / 0.55))
    if variant == 3:
        parts += cabinet_fronts(-w / 2, w / 2, plinth, under, front, doors, fronts, "door", PAINT)
    else:
        parts += cabinet_fronts(-w / 2, w / 2, under - 0.16, under, front, doors, fronts, "bar", PAINT)
        parts += cabinet_fronts(-w / 2, w / 2, plinth, under - 0.16, front, doors, fronts, "door", PAINT)
    if variant == 0:
        return ReceptacleModel(parts, [top_rect(w, d, h)])
    # The fixture's span along x; the surfaces are the worktop left and right of it.
    if variant == 3:  # the basin to the left, the rest of the top free
        span = min(0.44, 0.5 * w)
        cx = -w / 2 + 0.06 + span / 2
    else:
        span = 0.6 if variant == 2 else min(0.6, 0.3 * w)
        cx = w / 4 if w >= 1.6 else 0.0
    x0, x1 = cx - span / 2, cx + span / 2
    y0, y1 = -d / 2 + 0.06, d / 2 - 0.08
    if variant == 1:  # a steel sink and a tap
        parts += [
            decoration(slab(x0, x1, y0, y1, h, h + 0.002), GREY_METAL, METAL),
            decoration(
                slab(x0 + 0.03, x1 - 0.03, y0 + 0.03, y1 - 0.03, h + 0.002, h + 0.003), (0.32, 0.33, 0.35), METAL
            ),
        ]
    elif variant == 2:  # a glass hob with four rings
        parts.append(decoration(slab(x0, x1, y0, y1, h, h + 0.004), DARK, GLASS))
        for rx in (-1, 1):
            for ry in (-1, 1):
                ring = upright_cylinder(0.075, 0.001, h + 0.004, 20).apply_translation(
                    (cx + rx * span / 4, (y0 + y1) / 2 + ry * (y1 - y0) / 4, 0)
                )
                parts.append(decoration(ring, (0.25, 0.25, 0.27), GLASS))
    else:  # a vessel basin on the vanity
        r = min(span / 2, d / 2 - 0.05)
        basin = revolved([0.6 * r, r, r - 0.012, 0.55 * r], [h, h + 0.13, h + 0.13, h + 0.02], 28)
        parts.append(decoration(basin.apply_translation((cx, -0.01, 0)), WHITE, CERAMIC))
    tap_y = y1 + 0.03 if variant != 3 else d / 2 - 0.06
    if variant != 2:
        parts += [
            decoration(
                upright_cylinder(0.014, 0.3 if variant == 1 else 0.22, h, 12).apply_translation((cx, tap_y, 0)),
                GREY_METAL,
                METAL,
            ),
            decoration(slab(cx - 0.012, cx + 0.012, tap_y - 0.16, tap_y, h + 0.2, h + 0.225), GREY_METAL, METAL),
        ]
    rects = [Rect(-w / 2, -d / 2, x0 - 0.02, d / 2, h), Rect(x1 + 0.02, -d / 2, w / 2, d / 2, h)]
    return ReceptacleModel(parts, [r for r in rects if r.x1 - r.x0 >= 0.2])


def shelf(size: Size, colors: Colors, variant: int) -> ReceptacleModel:
    """Open shelving: boards between posts (ladder, metal frame) or low side panels."""
    w, d, h = size
    wood, frame = colors
    if variant == 2:  # low: side panels, boards between them, the top board over all
        t = 0.02
        parts = [part(slab(sx * (w / 2 - t), sx * w / 2, -d / 2, d / 2, 0.0, h - t), wood) for sx in (-1, 1)]
        boards, rects = shelf_boards(w / 2 - t, -d / 2, d / 2, even_tops(0.06, h, 0.36), t, wood)
        boards[-1] = part(slab(-w / 2, w / 2, -d / 2, d / 2, h - t, h), wood)  # the top board covers the sides
        rects[-1] = top_rect(w, d, h)
        return ReceptacleModel(parts + boards, rects)
    metal = variant == 1
    post, t = (0.025, 0.015) if metal else (0.035, 0.025)
    material = METAL if metal else WOOD
    post_color = frame if not metal else GREY_METAL
    parts = []
    for sx, sy in CORNERS:
        x, y = sx * (w / 2 - post / 2), sy * (d / 2 - post / 2)
        mesh = (
            upright_cylinder(post / 2, h, 0.0, 10).apply_translation((x, y, 0))
            if metal
            else box_on((post, post, h), x, y, 0)
        )
        parts.append(part(mesh, post_color, material))
    board_color = GREY_METAL if metal else wood
    boards, rects = shelf_boards(w / 2 - post, -d / 2, d / 2, even_tops(0.10, h, 0.38), t, board_color, material)
    return ReceptacleModel(parts + boards, rects)


def bookshelf(size: Size, colors: Colors, variant: int) -> ReceptacleModel:
    """A bookcase: side panels, a back, closely spaced boards; one variant has a cupboard base."""
    w, d, h = size
    wood, back = colors
    t = 0.02
    parts = [part(slab(sx * (w / 2 - t), sx * w / 2, -d / 2, d / 2, 0.0, h - t), wood) for sx in (-1, 1)]
    parts.append(part(slab(-w / 2 + t, w / 2 - t, d / 2 - 0.01, d / 2, 0.0, h - t), back))
    parts.append(part(slab(-w / 2 + t, w / 2 - t, -d / 2 + 0.02, d / 2 - 0.01, 0.0, 0.06), scaled_color(wood, 0.8)))
    bottom = 0.08
    if variant == 1:
        bottom = 0.72
        parts.append(part(slab(-w / 2 + t, w / 2 - t, -d / 2 + 0.01, d / 2 - 0.01, 0.06, bottom - t), wood))
        parts += cabinet_fronts(-w / 2 + t, w / 2 - t, 0.06, bottom - t, -d / 2 + 0.01, 2, wood, "knob")
    boards, rects = shelf_boards(
        w / 2 - t, -d / 2, d / 2 - 0.01, even_tops(bottom, h, 0.30 if variant == 2 else 0.34), t, wood
    )
    boards[-1] = part(slab(-w / 2, w / 2, -d / 2, d / 2, h - t, h), wood)  # the top board covers the sides
    rects[-1] = top_rect(w, d, h)
    return ReceptacleModel(parts + boards, rects)


def pantry(size: Size, colors: Colors, variant: int) -> ReceptacleModel:
    """A tall larder cabinet: closed doors with an open niche, or open shelves inside."""
    w, d, h = size
    fronts, inside = colors
    t = 0.02
    parts = [part(slab(sx * (w / 2 - t), sx * w / 2, -d / 2, d / 2, 0.0, h), fronts, PAINT) for sx in (-1, 1)]
    parts += [
        part(slab(-w / 2 + t, w / 2 - t, d / 2 - 0.015, d / 2, 0.0, h - t), inside),
        part(slab(-w / 2 + t, w / 2 - t, -d / 2, d / 2, h - t, h), fronts, PAINT),
        part(slab(-w / 2 + t, w / 2 - t, -d / 2 + 0.04, d / 2 - 0.015, 0.0, 0.08), DARK, PLASTIC),
    ]
    x_half, y0, y1 = w / 2 - t, -d / 2, d / 2 - 0.015
    if variant == 0:
        niche0 = round(0.45 * h, 3)
        niche1 = niche0 + 0.5
        parts += [
            part(slab(-x_half, x_half, y0 + 0.01, y1, 0.08, niche0), fronts, PAINT),
            part(slab(-x_half, x_half, y0 + 0.01, y1, niche1, h - t), fronts, PAINT),
        ]
        parts += cabinet_fronts(-x_half, x_half, 0.08, niche0, y0 + 0.01, 2 if w > 0.6 else 1, fronts, "door", PAINT)
        parts += cabinet_fronts(-x_half, x_half, niche1, h - t, y0 + 0.01, 2 if w > 0.6 else 1, fronts, "door", PAINT)
        return ReceptacleModel(parts, [Rect(-x_half, y0, x_half, y1, niche0, niche1 - niche0), top_rect(w, d, h)])
    boards, rects = shelf_boards(x_half, y0, y1, even_tops(0.10, h, 0.38), t, inside)
    rects[-1] = top_rect(w, d, h)  # the cabinet's top board is the last one
    return ReceptacleModel(parts + boards[:-1], rects)


def window_sill(size: Size, colors: Colors, variant: int) -> ReceptacleModel:
    """A sill board under a window, its back against the wall; its top is at the size's height."""
    w, d, h = size
    board_t = 0.035 if variant == 0 else 0.05
    material = PAINT if variant == 0 else STONE
    parts = [part(slab(-w / 2, w / 2, -d / 2, d / 2, h - board_t, h), colors[0], material)]
    if variant == 0:  # an apron on the wall under the board
        parts.append(
            part(
                slab(-w / 2 + 0.05, w / 2 - 0.05, d / 2 - 0.02, d / 2, h - board_t - 0.07, h - board_t),
                colors[0],
                PAINT,
            )
        )
    return ReceptacleModel(parts, [top_rect(w, d, h)])


def mantle(size: Size, colors: Colors, variant: int) -> ReceptacleModel:
    """A fireplace against the wall: a surround, a dark firebox, the mantel shelf on top."""
    w, d, h = size
    surround, shelf_color = colors
    shelf_t = 0.05 if variant == 0 else 0.08
    overhang = 0.04 if variant == 0 else 0.03
    under = h - shelf_t
    side = 0.18 if variant == 0 else 0.30
    frieze = 0.20 if variant == 0 else 0.28
    x_in, x_out = w / 2 - overhang - side, w / 2 - overhang
    y_front = -d / 2 + overhang
    material = STONE if variant == 1 else PAINT
    parts = [part(slab(-w / 2, w / 2, -d / 2, d / 2, under, h), shelf_color if variant == 1 else surround, WOOD)]
    for sx in (-1, 1):
        parts.append(part(slab(sx * x_in, sx * x_out, y_front, d / 2, 0.0, under), surround, material))
    opening_top = under - frieze
    parts.append(part(slab(-x_in, x_in, y_front, d / 2, opening_top, under), surround, material))
    # The firebox: a black back, black cheeks, and a floor that slopes up to the back.
    back_y = d / 2 - 0.03
    parts.append(part(slab(-x_in, x_in, back_y, d / 2, 0.0, opening_top), DARK, STONE))
    for sx in (-1, 1):
        parts.append(
            decoration(slab(sx * (x_in - 0.004), sx * x_in, y_front + 0.01, back_y, 0.0, opening_top), DARK, STONE)
        )
    depth = back_y - (y_front + 0.01)
    floor = hull_mesh(
        [[x, y, 0.0] for x in (-x_in, x_in) for y in (y_front + 0.01, back_y)]
        + [[x, back_y, 0.8 * depth] for x in (-x_in, x_in)]
    )
    parts.append(part(floor, (0.12, 0.11, 0.10), STONE))
    return ReceptacleModel(parts, [top_rect(w, d, h)])


RECEPTACLE_BUILDERS: dict[str, Callable[[Size, Colors, int], ReceptacleModel]] = {
    "couch": couch,
    "armchair": armchair,
    "bed": bed,
    "bench": bench,
    "coffee table": coffee_table,
    "table": table,
    "desk": desk,
    "end table": end_table,
    "nightstand": nightstand,
    "chest of drawers": chest_of_drawers,
    "shelf": shelf,
    "bookshelf": bookshelf,
    "pantry": pantry,
    "kitchen counter": kitchen_counter,
    "window sill": window_sill,
    "mantle": mantle,
}


def build_receptacle(category: str, size: Size, colors: Colors, variant: int = 0) -> ReceptacleModel:
    return RECEPTACLE_BUILDERS[category](size, colors, variant)
