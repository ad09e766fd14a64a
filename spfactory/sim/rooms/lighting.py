"""Lighting of procedural rooms: ambient light, directional lights from above, ceiling lamps."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from spfactory.sim.rooms.floor import PLACEMENT_TRIES, box_gap
from spfactory.sim.scene import Color, Light, Lighting, Room

LAMP_WALL_DISTANCE = 0.9
LAMP_DROP = 0.65  # ceiling lamps hang this far below the ceiling (closer, they glare on it)


_TINTS = {"warm": (1.0, 0.9, 0.76), "neutral": (1.0, 0.98, 0.95), "cool": (0.86, 0.93, 1.0)}


def random_lighting(
    room: Room, rng: np.random.Generator, tall: Sequence[np.ndarray] = (), rooms: Sequence[Room] = ()
) -> Lighting:
    """Ambient light, one or two directional lights from above at random azimuths, and one or
    two ceiling lamps in each of `rooms` (default: in `room`), tinted warm, neutral or cool,
    within levels that keep renders exposed. Lamps hang at least LAMP_WALL_DISTANCE from the
    walls (or in the middle of a narrower room) and away from the `tall` footprints (wardrobes,
    shelves), which would otherwise glare right under them."""
    tint_names = list(_TINTS)

    def tinted(level: float) -> Color:
        tint = np.array(_TINTS[tint_names[rng.integers(len(tint_names))]])
        return tuple(float(c) for c in np.clip(level * tint, 0.0, 1.5))

    ambient = tinted(float(rng.uniform(0.24, 0.34)))
    lights = []
    for i in range(int(rng.integers(1, 3))):
        azimuth, elevation = rng.uniform(0, 2 * np.pi), rng.uniform(np.deg2rad(35), np.deg2rad(75))
        direction = (np.cos(azimuth) * np.cos(elevation), np.sin(azimuth) * np.cos(elevation), -np.sin(elevation))
        level = float(rng.uniform(0.55, 0.9) if i == 0 else rng.uniform(0.2, 0.4))
        lights.append(Light("directional", tuple(float(v) for v in direction), tinted(level)))
    for lamp_room in rooms or (room,):
        lights += _ceiling_lamps(lamp_room, rng, tall, tinted)
    return Lighting(ambient, tuple(lights))


def _ceiling_lamps(
    room: Room, rng: np.random.Generator, tall: Sequence[np.ndarray], tinted: Callable[[float], Color]
) -> list[Light]:
    """One lamp near the middle of a room, or one in each half along its long side."""
    lights = []
    lamps = int(rng.integers(1, 3))
    long_axis = 0 if room.width >= room.depth else 1
    margin = np.minimum(LAMP_WALL_DISTANCE, np.array([room.width, room.depth]) / 2)
    for i in range(lamps):
        # One lamp near the middle, or one in each half of the room along its long side.
        for _ in range(PLACEMENT_TRIES):
            f = rng.uniform(0.35, 0.65, size=2)
            if lamps == 2:
                f[long_axis] = rng.uniform(0.2, 0.4) if i == 0 else rng.uniform(0.6, 0.8)
            x = float(np.clip(room.x0 + f[0] * room.width, room.x0 + margin[0], room.x1 - margin[0]))
            y = float(np.clip(room.y0 + f[1] * room.depth, room.y0 + margin[1], room.y1 - margin[1]))
            if all(box_gap(np.array([x, y, x, y]), box) > 0.5 for box in tall):
                break
        position = (x, y, room.wall_height - LAMP_DROP)
        lights.append(Light("point", position, tinted(float(rng.uniform(0.5, 0.8) / np.sqrt(lamps)))))
    return lights
