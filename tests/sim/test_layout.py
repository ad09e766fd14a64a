"""The procedural scene library: catalog tables, furniture and object variants, room programs,
walls, doors and windows, the walkable floor, objects, clutter, lighting, determinism."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from spfactory.sim.catalog import (
    FLOOR,
    OBJECT_CATEGORIES,
    RECEPTACLE_ALIASES,
    RECEPTACLE_CATEGORIES,
    SURFACE_CLUTTER,
    TABLE5_RECEPTACLES,
    TABLE6_RECEPTACLES,
    TRASH_CAN_ROOMS,
    VALID_RECEPTACLES,
    canonical_receptacle,
)
from spfactory.sim.meshes.models import ProceduralShape, sample_colors, sample_size
from spfactory.sim.meshes.objects import build_object
from spfactory.sim.meshes.receptacles import build_receptacle
from spfactory.sim.render.world import SimWorld
from spfactory.sim.rooms.floor import ROBOT_RADIUS
from spfactory.sim.rooms.furnish import WALKING_CLEARANCE
from spfactory.sim.rooms.generate import generate_scene
from spfactory.sim.rooms.groups import program_receptacles
from spfactory.sim.rooms.lighting import LAMP_DROP
from spfactory.sim.rooms.types import ROOM_TYPES, belongs
from spfactory.sim.rooms.walls import DOOR_SWING
from spfactory.sim.scene import (
    FLOOR_ID,
    LABEL_CLUTTER,
    LABEL_WALL,
    ReceptacleSpec,
    Room,
    SceneSpec,
    parts_bounds,
    pose_matrix,
)
from spfactory.sim.scenes.sources import RoomsParams
from spfactory.sim.views.viewpoints import look_at

SEEDS = range(5)  # scenes per room type
ROBOT_BAND = (0.03, 1.4)


@pytest.fixture(scope="module")
def scenes() -> list[SceneSpec]:
    return [generate_scene(f"layout-{seed}", seed, room_type=rt) for rt in ROOM_TYPES for seed in SEEDS]


def world_bounds(shape, pose: np.ndarray) -> np.ndarray:
    """(2, 3) bounds of a shape's parts at a pose, from its meshes."""
    vertices = np.concatenate([p.mesh.vertices for p in shape.parts()])
    world = vertices @ pose[:3, :3].T + pose[:3, 3]
    return np.stack([world.min(axis=0), world.max(axis=0)])


def overlap(a, b) -> bool:
    """Whether two (2, 3) boxes intersect."""
    return bool(np.all(np.asarray(a[0]) < np.asarray(b[1])) and np.all(np.asarray(b[0]) < np.asarray(a[1])))


def gap(a, b) -> float:
    """Distance between two boxes' footprints ((2, 3) bounds); negative when they overlap."""
    return float(max(b[0][0] - a[1][0], a[0][0] - b[1][0], b[0][1] - a[1][1], a[0][1] - b[1][1]))


def furniture(spec: SceneSpec) -> list[np.ndarray]:
    """World bounds (from the meshes) of every piece of furniture and clutter, receptacles included."""
    bodies = [b for b in spec.structure if b.label == LABEL_CLUTTER]
    return [world_bounds(b.shape, b.pose) for b in bodies] + [world_bounds(r.shape, r.pose) for r in spec.receptacles]


def walkable(room: Room, boxes: list[np.ndarray], cell: float = 0.05) -> np.ndarray:
    """Cells whose centre is at least ROBOT_RADIUS from the walls and from every box footprint."""
    xs = (np.arange(int(np.ceil(room.width / cell))) + 0.5) * cell
    ys = (np.arange(int(np.ceil(room.depth / cell))) + 0.5) * cell
    x, y = np.meshgrid(xs, ys)
    free = (
        (x >= ROBOT_RADIUS) & (x <= room.width - ROBOT_RADIUS) & (y >= ROBOT_RADIUS) & (y <= room.depth - ROBOT_RADIUS)
    )
    for (x0, y0, _), (x1, y1, _) in boxes:
        dx = np.maximum(np.maximum(x0 - x, x - x1), 0.0)
        dy = np.maximum(np.maximum(y0 - y, y - y1), 0.0)
        free &= np.hypot(dx, dy) >= ROBOT_RADIUS
    return free


def components(free: np.ndarray) -> int:
    """4-connected regions of a boolean raster, by flood fill."""
    seen = np.zeros_like(free)
    count = 0
    for start in zip(*np.nonzero(free), strict=True):
        if seen[start]:
            continue
        count += 1
        stack = [start]
        seen[start] = True
        while stack:
            i, j = stack.pop()
            for a, b in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
                if 0 <= a < free.shape[0] and 0 <= b < free.shape[1] and free[a, b] and not seen[a, b]:
                    seen[a, b] = True
                    stack.append((a, b))
    return count


# -- catalog -----------------------------------------------------------------------------------


def test_tables_are_the_papers_rows_in_canonical_names():
    assert TABLE5_RECEPTACLES["cushion"] == ("couch", "bed", "armchair")  # Couch, Bed, Sofa, Armchair
    assert TABLE5_RECEPTACLES["book"] == ("coffee table", "table", "shelf", "couch")  # ..., Shelves, Couch, Sofa
    assert TABLE5_RECEPTACLES["trash can"] == ()
    assert TABLE6_RECEPTACLES["potted plant"] == ("window sill", "table", "chest of drawers", "shelf", "balcony")
    assert TABLE6_RECEPTACLES["alarm clock"] == ("nightstand", "desk", "shelf")  # Bedside Table = Nightstand
    assert TABLE6_RECEPTACLES["laptop"] == ("desk", "table")  # Workstation = Desk
    assert TABLE6_RECEPTACLES["toaster"] == ("kitchen counter", "shelf", "pantry")
    assert TRASH_CAN_ROOMS == ("kitchen", "bathroom", "bedroom", "office")
    assert set(TABLE5_RECEPTACLES) == set(TABLE6_RECEPTACLES) == set(OBJECT_CATEGORIES)


def test_valid_receptacles_are_table5_with_bookshelves_as_shelves():
    assert VALID_RECEPTACLES["potted plant"] == (
        "coffee table",
        "table",
        "chest of drawers",
        "shelf",
        "bookshelf",
        "kitchen counter",
    )
    assert VALID_RECEPTACLES["laptop"] == ("bed", "desk", "coffee table", "table")
    assert "mantle" not in VALID_RECEPTACLES["vase"]  # Table 6 only: the LLM's guess, not the data
    assert VALID_RECEPTACLES["trash can"] == (FLOOR,)
    named = {r for row in (*TABLE5_RECEPTACLES.values(), *TABLE6_RECEPTACLES.values()) for r in row}
    assert named - set(RECEPTACLE_CATEGORIES) == {"balcony"}
    assert named - {"balcony"} == set(RECEPTACLE_CATEGORIES), "every receptacle the tables name is built"


def test_aliases_map_names_to_canonical_categories():
    assert canonical_receptacle("Sofa") == "couch"
    assert canonical_receptacle("bedside_table") == "nightstand"
    assert canonical_receptacle("Shelves") == canonical_receptacle("shelve") == "shelf"
    assert canonical_receptacle("Workstation") == "desk"
    assert canonical_receptacle("chest_of_drawers") == "chest of drawers"
    assert canonical_receptacle("Kitchen  Counter") == "kitchen counter"
    assert canonical_receptacle("piano") is None
    assert all(alias == alias.lower() for alias in RECEPTACLE_ALIASES)
    assert set(RECEPTACLE_ALIASES.values()) <= set(RECEPTACLE_CATEGORIES)


# -- meshes ------------------------------------------------------------------------------------


def collidable_extent(parts) -> np.ndarray:
    lo, hi = parts_bounds([p for p in parts if p.collide])
    assert np.allclose([lo[0] + hi[0], lo[1] + hi[1]], 0.0, atol=2e-3), "centred in x and y"
    return np.array([hi[0] - lo[0], hi[1] - lo[1], hi[2]])


@pytest.mark.parametrize("name", sorted(RECEPTACLE_CATEGORIES))
def test_receptacle_variants_build_at_their_sizes_with_surfaces(name):
    category = RECEPTACLE_CATEGORIES[name]
    assert len(category.variants) >= 2
    rng = np.random.default_rng(0)
    for variant in range(len(category.variants)):
        ranges = category.size_ranges(variant)
        for low, high, whole in zip(
            *zip(*ranges, strict=True), (category.width, category.depth, category.height), strict=True
        ):
            assert whole[0] <= low <= high <= whole[1], "a variant's sizes lie within the category's"
        for size in (tuple(r[0] for r in ranges), tuple(r[1] for r in ranges), sample_size(category, rng, variant)):
            model = build_receptacle(name, size, sample_colors(name, rng), variant)
            np.testing.assert_allclose(collidable_extent(model.parts), size, atol=3e-3)
            assert model.surfaces, "it has somewhere to put things"
            assert sum(len(p.mesh.faces) for p in model.parts) < 2500
            w, d, h = size
            for s in model.surfaces:
                assert -w / 2 - 1e-9 <= s.x0 < s.x1 <= w / 2 + 1e-9 and -d / 2 - 1e-9 <= s.y0 < s.y1 <= d / 2 + 1e-9
                assert 0 < s.z <= h + 1e-9
                assert s.clearance is None or 0.1 < s.clearance < h
            assert max(s.z for s in model.surfaces) == pytest.approx(h, abs=0.02) or name in (
                "couch",
                "armchair",
                "bed",
            )


@pytest.mark.parametrize("name", sorted(OBJECT_CATEGORIES))
def test_object_variants_build_at_sizes_in_their_ranges(name):
    category = OBJECT_CATEGORIES[name]
    assert len(category.variants) >= 3
    rng = np.random.default_rng(1)
    meshes = []
    for variant in range(len(category.variants)):
        ranges = category.size_ranges(variant)
        for r, whole in zip(ranges, (category.width, category.depth, category.height), strict=True):
            assert whole[0] <= r[0] <= r[1] <= whole[1]
        for _ in range(3):
            size = sample_size(category, rng, variant)
            assert all(lo <= v <= hi for v, (lo, hi) in zip(size, ranges, strict=True))
            parts = build_object(name, size, sample_colors(name, rng), variant)
            np.testing.assert_allclose(collidable_extent(parts), size, rtol=0.02, atol=2e-3)
            assert sum(len(p.mesh.faces) for p in parts) < 2500
        meshes.append(np.concatenate([p.mesh.vertices for p in parts]) / size)
    # Variants differ in shape, not just in size: compare their normalised vertex clouds.
    for i in range(len(meshes)):
        for j in range(i + 1, len(meshes)):
            assert meshes[i].shape != meshes[j].shape or not np.allclose(meshes[i], meshes[j], atol=0.02)


def test_materials_vary_by_part():
    couch = build_receptacle("couch", (2.0, 0.9, 0.85), ((0.4, 0.4, 0.5), (0.4, 0.3, 0.2)), 2)
    assert {p.roughness for p in couch.parts} >= {0.95}, "fabric is rough"
    assert any(p.metallic > 0 for p in couch.parts), "the modern couch has metal legs"
    vase = build_object("vase", (0.12, 0.12, 0.3), ((0.8, 0.2, 0.1), (0.8, 0.2, 0.1)), 0)
    assert vase[0].roughness < 0.3, "ceramic is glossy"


def test_upward_pixels_of_receptacles_lie_on_their_surfaces():
    """Every receptacle variant, rendered from around and above: where its upward-facing pixels
    are over one of its surface rectangles, they are at that rectangle's height."""
    rng = np.random.default_rng(2)
    room = Room(0.0, 0.0, 30.0, 30.0, 3.0)
    receptacles, spots = [], []
    for name, category in sorted(RECEPTACLE_CATEGORIES.items()):
        for variant in range(len(category.variants)):
            shape = ProceduralShape(name, sample_size(category, rng, variant), sample_colors(name, rng), variant)
            model = build_receptacle(name, shape.size, shape.colors, variant)
            x, y = 2.0 + 4.0 * (len(spots) % 7), 2.0 + 4.0 * (len(spots) // 7)
            surfaces = tuple(s.rotated_translated(0, x, y) for s in model.surfaces)
            receptacles.append(
                ReceptacleSpec(
                    len(spots) + 1, name, shape, pose_matrix((x, y, 0.0), 0), surfaces, ((x, y, 0), (x, y, 0))
                )
            )
            spots.append((x, y, shape.size[2]))
    spec = SceneSpec("variants", 0, room, (), tuple(receptacles), ())
    with SimWorld(spec, 96, 72, 60.0) as world:
        K = world.intrinsics()
        for r, (x, y, h) in zip(receptacles, spots, strict=True):
            for azimuth in (-120, -60, -30, 30, 60):
                a = np.deg2rad(azimuth - 90)  # around the front (-y)
                eye = [x + 1.6 * np.cos(a), y + 1.6 * np.sin(a), min(h + 0.9, 2.6)]
                pose = look_at(eye, [x, y, 0.6 * h])
                frame = world.render(pose, outputs=["label", "depth_m", "normals_world"])
                mine = (frame["label"] == r.id) & (frame["normals_world"][..., 2] > 0.9)
                v, u = np.nonzero(mine)
                d = frame["depth_m"][v, u]
                cam = np.stack([(u - K[0, 2]) / K[0, 0] * d, (v - K[1, 2]) / K[1, 1] * d, d], axis=-1)
                points = cam @ pose[:3, :3].T + pose[:3, 3]
                for px, py, pz in points:
                    over = [s for s in r.surfaces if s.x0 + 0.03 < px < s.x1 - 0.03 and s.y0 + 0.03 < py < s.y1 - 0.03]
                    if over:
                        error = min(abs(pz - s.z) for s in r.surfaces if s.x0 <= px <= s.x1 and s.y0 <= py <= s.y1)
                        assert error < 0.02, (r.category, r.shape.variant, azimuth, pz)


# -- rooms -------------------------------------------------------------------------------------


def test_every_room_type_has_its_programs_receptacles(scenes):
    seen = set()
    for spec in scenes:
        rt = ROOM_TYPES[spec.room_type]
        assert rt.width[0] <= spec.room.width <= rt.width[1] and rt.depth[0] <= spec.room.depth <= rt.depth[1]
        assert 2.4 <= spec.room.wall_height <= 2.7
        always, maybe = program_receptacles(spec.room_type)
        categories = {r.category for r in spec.receptacles}
        assert always <= categories, (spec.room_type, spec.scene_id)
        assert categories <= always | maybe
        seen |= categories
    assert seen == set(RECEPTACLE_CATEGORIES), "every receptacle category turns up in some room"
    assert program_receptacles("bedroom")[0] == {"bed", "nightstand", "chest of drawers"}
    assert program_receptacles("kitchen")[0] == {"kitchen counter"}
    assert program_receptacles("living room")[0] == {"couch", "coffee table"}


def test_receptacles_stay_inside_the_walls_and_apart(scenes):
    for spec in scenes:
        room = spec.room
        assert [r.id for r in spec.receptacles] == list(range(1, len(spec.receptacles) + 1))
        boxes = {r.id: world_bounds(r.shape, r.pose) for r in spec.receptacles}
        for r in spec.receptacles:
            assert round(r.yaw_deg) % 90 == 0
            (x0, y0, z0), (x1, y1, z1) = boxes[r.id]
            assert -1e-9 <= x0 < x1 <= room.width + 1e-9 and -1e-9 <= y0 < y1 <= room.depth + 1e-9
            assert 0 <= z0 < z1 < room.wall_height
            np.testing.assert_allclose(boxes[r.id], r.bounds, atol=1e-6)
        for i, a in enumerate(spec.receptacles):
            for b in spec.receptacles[i + 1 :]:
                if a.group != b.group:
                    assert gap(boxes[a.id], boxes[b.id]) >= WALKING_CLEARANCE - 1e-9, (
                        spec.scene_id,
                        a.category,
                        b.category,
                    )
                else:
                    assert gap(boxes[a.id], boxes[b.id]) >= -1e-9, "pieces of a group do not overlap"


def test_doors_are_closed_in_their_walls_and_their_swing_zones_stay_free(scenes):
    for spec in scenes:
        assert 1 <= len(spec.doors) <= 2
        doors = [b for b in spec.structure if b.name.startswith("door")]
        assert len(doors) == len(spec.doors) and all(b.label == LABEL_WALL for b in doors)
        for door, body in zip(spec.doors, doors, strict=True):
            zone = door.keep_clear
            assert door.kind == "door" and door.top - door.bottom >= 2.0 and 0.7 <= door.end - door.start <= 0.9
            across = zone.y1 - zone.y0 if door.wall in ("south", "north") else zone.x1 - zone.x0
            assert across == pytest.approx(DOOR_SWING)
            (_, _, _), (_, _, top) = world_bounds(body.shape, body.pose)
            assert top == pytest.approx(door.top + 0.07), "frame above the leaf"
            for box in furniture(spec) + [o.bounds for o in spec.objects]:
                assert gap(np.array(box), [[zone.x0, zone.y0, 0], [zone.x1, zone.y1, 0]]) >= 0, spec.scene_id


def test_windows_sit_in_walls_over_free_wall_and_sills_under_them(scenes):
    with_windows = 0
    for spec in scenes:
        for w in spec.windows:
            length = spec.room.width if w.wall in ("south", "north") else spec.room.depth
            assert 0 < w.start < w.end < length and 0.8 <= w.bottom < w.top <= spec.room.wall_height - 0.2
            with_windows += 1
        for r in spec.receptacles:
            if r.category == "window sill":
                top = r.surfaces[0]
                under = [w for w in spec.windows if w.bottom == pytest.approx(top.z)]
                assert len(under) == 1, "a sill is at the bottom of its window"
                w = under[0]
                centre = (top.x0 + top.x1) / 2 if w.wall in ("south", "north") else (top.y0 + top.y1) / 2
                assert centre == pytest.approx((w.start + w.end) / 2)
    assert with_windows >= len(scenes) // 2


def test_the_free_floor_is_one_region(scenes):
    for spec in scenes:
        boxes = [b for b in furniture(spec) if b[0][2] < ROBOT_BAND[1] and b[1][2] > ROBOT_BAND[0]]
        boxes += [world_bounds(o.shape, o.pose) for o in spec.objects if o.receptacle_id == FLOOR_ID]
        free = walkable(spec.room, boxes)
        assert free.sum() * 0.05**2 > 0.3 * spec.room.width * spec.room.depth * 0.5, "plenty of free floor"
        assert components(free) == 1, spec.scene_id


def test_objects_stand_on_valid_receptacles_of_their_room(scenes):
    full = 0
    for spec in scenes:
        full += len(spec.objects) == 6
        assert len(spec.objects) >= 2
        for o in spec.objects:
            assert belongs(o.category, spec.room_type)
            surface = spec.surface_of(o)
            if o.receptacle_id == FLOOR_ID:
                assert o.category == "trash can" and spec.room_type in TRASH_CAN_ROOMS
            else:
                assert spec.receptacle(o.receptacle_id).category in VALID_RECEPTACLES[o.category]
            (x0, y0, z0), (x1, y1, z1) = o.bounds
            assert surface.contains(x0, y0) and surface.contains(x1, y1)
            assert o.position[2] == surface.z == z0
            assert surface.clearance is None or z1 - z0 <= surface.clearance
        trash = [o for o in spec.objects if o.category == "trash can"]
        assert len(trash) <= 1
    assert full >= 0.8 * len(scenes)
    rooms_with_trash = {s.room_type for s in scenes if any(o.category == "trash can" for o in s.objects)}
    assert rooms_with_trash <= set(TRASH_CAN_ROOMS) and len(rooms_with_trash) >= 3


def test_clutter_stands_on_free_surface_spots(scenes):
    counted = 0
    for spec in scenes:
        clutter = [b for b in spec.structure if b.name.startswith(("clutter", "monitor"))]
        counted += len(clutter)
        surfaces = [s for r in spec.receptacles for s in r.surfaces]
        for b in clutter:
            assert b.label == LABEL_CLUTTER and b.shape.category in SURFACE_CLUTTER
            box = world_bounds(b.shape, b.pose)
            assert any(
                abs(box[0][2] - s.z) < 1e-3 and s.contains(box[0][0], box[0][1]) and s.contains(box[1][0], box[1][1])
                for s in surfaces
            ), "on a receptacle surface"
            assert not any(overlap(box, world_bounds(o.shape, o.pose)) for o in spec.objects)
        boxes = [world_bounds(b.shape, b.pose) for b in clutter]
        for i, a in enumerate(boxes):
            assert not any(overlap(a, b) for b in boxes[i + 1 :])
    assert counted >= len(scenes)
    bare = generate_scene("layout-0", 0, room_type="living room", clutter=0.0)
    assert not [b for b in bare.structure if b.name.startswith("clutter")]
    busy = generate_scene("layout-0", 0, room_type="living room", clutter=3.0)
    assert len([b for b in busy.structure if b.name.startswith("clutter")]) > len(
        [b for b in scenes[0].structure if b.name.startswith("clutter")]
    )


def test_lighting_is_randomised_within_range(scenes):
    ambients = set()
    for spec in scenes:
        room, lighting = spec.room, spec.lighting
        assert all(0.15 <= c <= 0.4 for c in lighting.ambient)
        ambients.add(lighting.ambient)
        directional = [light for light in lighting.lights if light.kind == "directional"]
        points = [light for light in lighting.lights if light.kind == "point"]
        assert 1 <= len(directional) <= 2 and 1 <= len(points) <= 2
        for light in directional:
            assert light.vector[2] < -0.5, "from above"
        for light in points:
            x, y, z = light.vector
            assert 0.9 - 1e-9 <= x <= room.width - 0.9 + 1e-9 and 0.9 - 1e-9 <= y <= room.depth - 0.9 + 1e-9
            assert z == pytest.approx(room.wall_height - LAMP_DROP)
    assert len(ambients) == len(scenes)


# -- choosing scenes -----------------------------------------------------------------------------


def layout(spec: SceneSpec) -> list:
    """What a scene's layout is made of, comparable with ==."""
    items = [*spec.receptacles, *spec.objects, *[b for b in spec.structure if isinstance(b.shape, ProceduralShape)]]
    parts = [(i.shape, np.round(i.pose, 9).tolist()) for i in items]
    return [spec.room, spec.room_type, spec.lighting, spec.doors, spec.windows, *parts]


def test_a_scene_id_regenerates_the_same_scene():
    a = layout(generate_scene("room-a", 5))
    assert a == layout(generate_scene("room-a", 5))
    assert a != layout(generate_scene("room-a", 6))
    assert a != layout(generate_scene("room-b", 5))
    office = layout(generate_scene("room-a", 5, room_type="office"))
    assert office == layout(generate_scene("room-a", 5, room_type="office")) and office[1] == "office"
    assert layout(generate_scene("room-a", 5, categories=("vase",))) == layout(
        generate_scene("room-a", 5, categories=("vase",))
    )


def test_room_types_are_drawn_where_the_categories_fit():
    drawn = {generate_scene(f"draw-{i}", 0, num_objects=1, clutter=0).room_type for i in range(30)}
    assert len(drawn) >= 5
    assert {generate_scene(f"draw-{i}", 0, num_objects=4, categories=("toaster",)).room_type for i in range(4)} == {
        "kitchen"
    }
    spec = generate_scene("draw-0", 0, num_objects=4, categories=("toaster",))
    placed = [o.category for o in spec.objects]  # toasters go on kitchen counters only (Table 5)
    assert 2 <= len(placed) <= 4 and set(placed) == {"toaster"}
    assert generate_scene("draw-1", 0, room_type_weights={"office": 1.0}).room_type == "office"
    with pytest.raises(ValueError, match="no place"):
        generate_scene("draw-0", 0, categories=("toaster",), room_type="bedroom")
    with pytest.raises(ValueError, match="unknown room type"):
        generate_scene("draw-0", 0, room_type="garage")
    with pytest.raises(ValueError):
        generate_scene("draw-0", 0, categories=("piano",))


def test_the_sim_rooms_source_takes_room_types_and_clutter():
    params = RoomsParams()
    assert params.room_types == {name: t.weight for name, t in ROOM_TYPES.items()} and params.clutter == 1.0
    assert RoomsParams(room_types={"kitchen": 1.0, "bathroom": 0.0}, clutter=0).room_types["kitchen"] == 1.0
    for bad in ({"garage": 1.0}, {"kitchen": 0.0}, {"kitchen": -1.0}):
        with pytest.raises(ValidationError, match="room_types"):
            RoomsParams(room_types=bad)
