"""Procedural homes: floor plans, doorways, furnished rooms, one walkable floor, exploration."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from spfactory.core.recipe import validate_recipe
from spfactory.sim.catalog import VALID_RECEPTACLES
from spfactory.sim.geometry import exploration, navigation
from spfactory.sim.render.world import SimWorld
from spfactory.sim.rooms.generate import generate_scene
from spfactory.sim.rooms.groups import program_receptacles
from spfactory.sim.rooms.homes import generate_home, home_floor_regions, home_room_types, outer_walls
from spfactory.sim.rooms.types import MAX_ROOMS, belongs
from spfactory.sim.rooms.walls import DOOR_SWING, WALL_THICKNESS
from spfactory.sim.scene import FLOOR_ID, LABEL_CLUTTER, LABEL_FLOOR, LABEL_WALL, Room, SceneSpec
from spfactory.sim.scenes.sources import RoomsParams, scene_source
from spfactory.sim.views import stage  # noqa: F401  (registers render_views)
from spfactory.sim.views.viewpoints import camera_inside_free_space

HOMES = [("home-a", 3), ("home-b", 4), ("home-c", 4), ("home-d", 5), ("home-e", 6), ("home-f", 5)]


@pytest.fixture(scope="module")
def homes() -> list[SceneSpec]:
    return [generate_home(scene_id, 0, num_objects=12, rooms=n) for scene_id, n in HOMES]


def occupancy(spec: SceneSpec) -> navigation.OccupancyGrid:
    with SimWorld(spec, 32, 24, 70.0) as world:
        meshes = world.world_meshes()
    return navigation.OccupancyGrid.from_meshes(
        [m for label, m in meshes if label == LABEL_FLOOR], [m for label, m in meshes if label != LABEL_FLOOR]
    )


def inside(room, x: float, y: float) -> bool:
    return room.x0 - 1e-6 <= x <= room.x1 + 1e-6 and room.y0 - 1e-6 <= y <= room.y1 + 1e-6


def box_gap(a, b) -> float:
    """Distance between two footprints (x0, y0, x1, y1); negative when they overlap."""
    return float(max(b[0] - a[2], a[0] - b[2], b[1] - a[3], a[1] - b[3]))


def footprint(bounds) -> tuple[float, float, float, float]:
    (x0, y0, _), (x1, y1, _) = bounds
    return (x0, y0, x1, y1)


def test_rooms_tile_the_home_without_overlapping(homes):
    for spec, (_, n) in zip(homes, HOMES, strict=True):
        assert spec.room_type == "home" and len([r for r in spec.rooms if r.room_type != "hallway"]) == n
        extent = spec.room
        xs = np.linspace(extent.x0 + 0.01, extent.x1 - 0.01, 200)
        ys = np.linspace(extent.y0 + 0.01, extent.y1 - 0.01, 200)
        x, y = np.meshgrid(xs, ys)
        inside = np.zeros(x.shape, dtype=int)
        near = np.zeros(x.shape, dtype=bool)  # within a wall's thickness of some room's edge
        for r in spec.rooms:
            assert extent.x0 <= r.x0 < r.x1 <= extent.x1 and extent.y0 <= r.y0 < r.y1 <= extent.y1
            inside += (x >= r.x0) & (x <= r.x1) & (y >= r.y0) & (y <= r.y1)
            grown = (x >= r.x0 - WALL_THICKNESS) & (x <= r.x1 + WALL_THICKNESS)
            grown &= (y >= r.y0 - WALL_THICKNESS) & (y <= r.y1 + WALL_THICKNESS)
            near |= grown
        assert inside.max() == 1, "no point of the floor is in two rooms"
        assert np.all((inside == 1) | near), "what is in no room is an inner wall"
        assert (inside == 1).mean() > 0.95


def test_every_room_is_reachable_through_doorways(homes):
    for spec in homes:
        assert home_floor_regions(spec) == 1, spec.scene_id  # the layout's own raster
        assert len(spec.doorways) >= len(spec.rooms) - 1
        grid = occupancy(spec)
        sizes = np.bincount(grid.components.ravel())[1:]
        main = grid.components == 1 + int(np.argmax(sizes))
        assert sizes.max() >= 0.995 * grid.navigable.sum(), (spec.scene_id, sorted(sizes)[-3:])
        cells = grid.cell_to_world(np.argwhere(main))
        for r in spec.rooms:
            mine = (cells[:, 0] > r.x0) & (cells[:, 0] < r.x1) & (cells[:, 1] > r.y0) & (cells[:, 1] < r.y1)
            assert mine.sum() * grid.resolution**2 > 0.25 * r.area, (spec.scene_id, r.room_type)


def test_doorways_are_open_and_their_zones_stay_free(homes):
    for spec in homes:
        walls = [p.mesh.bounds for b in spec.structure if b.name.startswith("wall") for p in b.shape.parts()]
        blockers = [r.bounds for r in spec.receptacles]
        blockers += [b.bounds for b in spec.structure if b.label == LABEL_CLUTTER]
        blockers += [o.bounds for o in spec.objects if o.receptacle_id == FLOOR_ID]
        for d in spec.doorways:
            assert 0.85 <= d.end - d.start <= 1.0 and d.top >= 2.0
            first = spec.rooms[d.rooms[0]]
            if d.wall in ("east", "north"):
                wall_at = first.x1 if d.wall == "east" else first.y1
            else:
                wall_at = first.x0 if d.wall == "west" else first.y0
            # the doorway's hole through the wall, up to 2 m: no wall part in it
            lo, hi = (wall_at, wall_at + WALL_THICKNESS) if d.wall in ("east", "north") else (wall_at - 0.1, wall_at)
            hole = (lo, d.start, hi, d.end) if d.wall in ("east", "west") else (d.start, lo, d.end, hi)
            for (x0, y0, z0), (x1, y1, _) in walls:
                if z0 < 2.0:
                    assert box_gap(hole, (x0, y0, x1, y1)) >= -1e-6, spec.scene_id
            for zone, index in zip(d.keep_clear, d.rooms, strict=True):
                room = spec.rooms[index]
                assert room.x0 - 1e-9 <= zone.x0 and zone.x1 <= room.x1 + 1e-9
                assert room.y0 - 1e-9 <= zone.y0 and zone.y1 <= room.y1 + 1e-9
                depth = zone.x1 - zone.x0 if d.wall in ("east", "west") else zone.y1 - zone.y0
                assert depth == pytest.approx(DOOR_SWING)
                for box in blockers:
                    assert box_gap(footprint(box), (zone.x0, zone.y0, zone.x1, zone.y1)) >= 0, spec.scene_id


def test_doors_and_windows_are_in_outer_walls_and_walls_know_their_boxes(homes):
    for spec in homes:
        assert 1 <= len(spec.doors) <= 2
        extent = spec.room
        for o in (*spec.doors, *spec.windows):
            rooms = [r for r in spec.rooms if o.wall in outer_walls(Room(r.x0, r.y0, r.x1, r.y1, 2.5), extent)]
            along = [(r.x0, r.x1) if o.wall in ("south", "north") else (r.y0, r.y1) for r in rooms]
            assert any(a0 < o.start < o.end < a1 for a0, a1 in along), (spec.scene_id, o)
        walls = [b for b in spec.structure if b.label == LABEL_WALL]
        assert walls and all(b.bounds is not None for b in walls), "every wall, door and window body has its box"
        # a camera in an inner wall beside a doorway is refused, one in the middle of a room is not
        for d in spec.doorways:
            first = spec.rooms[d.rooms[0]]
            assert d.wall in ("east", "north"), "rooms[0] is the west or south one"
            span = (first.y0, first.y1) if d.wall == "east" else (first.x0, first.x1)
            along = d.start - 0.3 if d.start - 0.3 > span[0] + 0.2 else d.end + 0.3
            across = (first.x1 if d.wall == "east" else first.y1) + WALL_THICKNESS / 2
            in_wall = (across, along, 1.2) if d.wall == "east" else (along, across, 1.2)
            assert spec.room_at(*in_wall[:2]) is None
            assert not camera_inside_free_space(in_wall, spec), (spec.scene_id, d)
        for r in spec.rooms:
            middle = ((r.x0 + r.x1) / 2, (r.y0 + r.y1) / 2)
            assert spec.room_at(*middle) == r
            assert camera_inside_free_space((*middle, 2.2), spec), "under the ceiling, over the furniture"


def test_each_room_holds_its_programs_receptacles(homes):
    for spec in homes:
        where = {}
        for r in spec.receptacles:
            (x0, y0, _), (x1, y1, _) = r.bounds
            rooms = [i for i, a in enumerate(spec.rooms) if inside(a, x0, y0) and inside(a, x1, y1)]
            assert len(rooms) == 1, (spec.scene_id, r.category)
            where.setdefault(rooms[0], set()).add(r.category)
        for i, room in enumerate(spec.rooms):
            if room.room_type == "hallway":
                assert i not in where, "a hallway is not furnished"
                continue
            always, maybe = program_receptacles(room.room_type)
            assert always <= where.get(i, set()) <= always | maybe, (spec.scene_id, room.room_type)


def test_objects_stand_on_valid_receptacles_of_rooms_they_belong_in(homes):
    counts = []
    for spec in homes:
        counts.append(len(spec.objects))
        assert [o.id for o in spec.objects] == list(range(1, len(spec.objects) + 1))
        for o in spec.objects:
            room = spec.room_at(*o.position[:2])
            assert room is not None and belongs(o.category, room.room_type), (spec.scene_id, o.category)
            surface = spec.surface_of(o)
            (x0, y0, z0), (x1, y1, _) = o.bounds
            assert surface.contains(x0, y0) and surface.contains(x1, y1) and o.position[2] == surface.z == z0
            if o.receptacle_id != FLOOR_ID:
                assert spec.receptacle(o.receptacle_id).category in VALID_RECEPTACLES[o.category]
                assert inside(room, *spec.receptacle(o.receptacle_id).bounds[0][:2])
        assert len({spec.room_at(*o.position[:2]).room_type for o in spec.objects}) >= 2, "spread over rooms"
    assert min(counts) >= 10


def snapshot(spec: SceneSpec) -> list:
    items = [*spec.receptacles, *spec.objects]
    return [spec.room, spec.rooms, spec.doorways, spec.doors, spec.windows, spec.lighting] + [
        (i.shape, np.round(i.pose, 9).tolist()) for i in items
    ]


def test_a_home_regenerates_from_its_id_and_seed():
    a = snapshot(generate_home("same", 3, rooms=4))
    assert a == snapshot(generate_home("same", 3, rooms=4))
    assert a != snapshot(generate_home("same", 4, rooms=4))
    assert a != snapshot(generate_home("other", 3, rooms=4))
    listed = generate_home("same", 3, rooms=["kitchen", "dining room"], categories=("toaster",), num_objects=3)
    assert sorted(r.room_type for r in listed.rooms) == ["dining room", "kitchen"]
    assert [o.category for o in listed.objects] == ["toaster"] * 3
    assert {listed.room_at(*o.position[:2]).room_type for o in listed.objects} == {"kitchen"}


def test_room_types_of_a_home():
    rng = np.random.default_rng(0)
    assert home_room_types(4, None, rng) == ["living room", "kitchen", "bedroom", "bathroom"]
    six = home_room_types(6, {"living room": 1, "kitchen": 1, "office": 1}, rng)
    assert six == ["living room", "kitchen", "office", "office", "office", "office"]
    assert 3 <= len(home_room_types(None, None, rng)) <= 5
    with pytest.raises(ValueError, match="rooms"):
        home_room_types(MAX_ROOMS + 1, None, rng)
    with pytest.raises(ValueError, match="rooms"):
        home_room_types(["garage"], None, rng)
    with pytest.raises(ValueError, match="no room of this home"):
        generate_home("x", 0, rooms=["bathroom", "dining room"], categories=("toaster",))


def test_a_frontier_run_explores_a_home_room_to_room():
    home = occupancy(generate_home("explore", 0, rooms=4))
    room = occupancy(generate_scene("explore", 0))
    steps = {}
    for name, grid in (("home", home), ("room", room)):
        rng = np.random.default_rng(0)
        run = exploration.explore(grid, exploration.random_start(grid, rng), 0.0, rng, fov_deg=80.0)
        assert run.stop_reason == "coverage" and run.coverage >= 0.9
        steps[name] = len(run.poses)
    assert steps["home"] > 2 * steps["room"], steps


def test_the_sim_rooms_source_takes_a_room_count(tmp_path):
    assert RoomsParams().rooms == 1
    assert RoomsParams(rooms=4).rooms == 4 and RoomsParams(rooms=[2, 5]).rooms == (2, 5)
    for bad in (0, MAX_ROOMS + 1, [4, 3]):
        with pytest.raises(ValidationError, match="rooms"):
            RoomsParams(rooms=bad)
    recipe = validate_recipe(
        {
            "name": "homes-test",
            "output": str(tmp_path / "out"),
            "categories": ["vase", "book"],
            "source": {"kind": "sim_rooms", "scenes": 6, "rooms": [1, 3], "objects_per_scene": 5},
            "stages": [{"stage": "render_views"}],
        }
    )
    source = scene_source(recipe)
    counts = []
    for scene_id, _ in source.scene_ids():
        spec = source.scene(scene_id)
        assert snapshot(spec) == snapshot(source.scene(scene_id)), "a scene id regenerates its scene"
        counts.append(len(spec.rooms))
        assert spec.room_type == ("home" if len(spec.rooms) > 1 else spec.rooms[0].room_type)
    assert set(counts) >= {1, 3} and set(counts) <= {1, 2, 3, 4}, counts  # 3 rooms may come with a hallway
