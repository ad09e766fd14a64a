"""Occupancy grid and Stretch reachability on hand-made box scenes with known answers.

The scene builders here are shared with test_exploration.py.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from spfactory.sim.geometry.navigation import NoNavigableFloor, NoPath, OccupancyGrid, StretchReach, reachable

RES, RADIUS = 0.05, 0.18
CELL_AREA = RES * RES
WALL, WALL_HEIGHT = 0.1, 2.5
TABLE = (1.5, 1.7, 2.5, 2.3)  # x0, y0, x1, y1 of the table top in the table room
TABLE_TOP = 0.75
DOOR = (1.5, 2.4)  # y range of the doorway in the wall x in [4, 4.1]

Scene = tuple[list[trimesh.Trimesh], list[trimesh.Trimesh]]  # floor meshes, obstacle meshes


def box(x0: float, y0: float, z0: float, x1: float, y1: float, z1: float) -> trimesh.Trimesh:
    return trimesh.creation.box(bounds=[[x0, y0, z0], [x1, y1, z1]])


def wall(x0: float, y0: float, x1: float, y1: float) -> trimesh.Trimesh:
    return box(x0, y0, 0.0, x1, y1, WALL_HEIGHT)


def slab(x0: float, y0: float, x1: float, y1: float) -> trimesh.Trimesh:
    """A floor slab whose top is at z = 0."""
    return box(x0, y0, -0.1, x1, y1, 0.0)


def square_room(size: float = 4.0) -> Scene:
    """An empty size x size room, inner wall faces at 0 and size."""
    s, t = size, WALL
    walls = [wall(-t, -t, s + t, 0), wall(-t, s, s + t, s + t), wall(-t, 0, 0, s), wall(s, 0, s + t, s)]
    return [slab(-t, -t, s + t, s + t)], walls


def l_room() -> Scene:
    """[0, 6] x [0, 3] joined with [0, 3] x [3, 6]: the quadrant [3, 6] x [3, 6] is missing."""
    t = WALL
    floors = [slab(-t, -t, 6 + t, 3 + t), slab(-t, 3, 3 + t, 6 + t)]
    walls = [
        wall(-t, -t, 6 + t, 0),  # south
        wall(6, 0, 6 + t, 3 + t),  # east
        wall(3, 3, 6 + t, 3 + t),  # inner, facing north-east
        wall(3, 3, 3 + t, 6 + t),  # inner, facing north-east
        wall(-t, 6, 3 + t, 6 + t),  # north
        wall(-t, 0, 0, 6 + t),  # west
    ]
    return floors, walls


def table(x0: float, y0: float, x1: float, y1: float, top: float = TABLE_TOP) -> list[trimesh.Trimesh]:
    leg = 0.05
    legs = [box(x, y, 0, x + leg, y + leg, top - 0.04) for x in (x0, x1 - leg) for y in (y0, y1 - leg)]
    return [box(x0, y0, top - 0.04, x1, y1, top), *legs]


def two_rooms(door: bool = True, with_table: bool = True) -> Scene:
    """Room A [0, 4]^2 (a table in the middle) and room B [4.1, 8.1] x [0, 4], sharing the wall
    x in [4, 4.1], with a 0.9 m doorway at y in DOOR."""
    t = WALL
    walls = [wall(-t, -t, 8.1 + t, 0), wall(-t, 4, 8.1 + t, 4 + t), wall(-t, 0, 0, 4), wall(8.1, 0, 8.1 + t, 4)]
    if door:
        walls += [wall(4, 0, 4 + t, DOOR[0]), wall(4, DOOR[1], 4 + t, 4)]
    else:
        walls += [wall(4, 0, 4 + t, 4)]
    furniture = table(*TABLE) if with_table else []
    return [slab(-t, -t, 8.1 + t, 4 + t)], walls + furniture


def build(scene: Scene, **kw) -> OccupancyGrid:
    floors, obstacles = scene
    return OccupancyGrid.from_meshes(floors, obstacles, resolution=RES, robot_radius=RADIUS, **kw)


@pytest.fixture(scope="module")
def room() -> OccupancyGrid:
    return build(square_room())


@pytest.fixture(scope="module")
def lroom() -> OccupancyGrid:
    return build(l_room())


@pytest.fixture(scope="module")
def rooms() -> OccupancyGrid:
    return build(two_rooms())


def test_square_room_navigable_area(room):
    expected = (4 - 2 * RADIUS) ** 2 / CELL_AREA
    assert room.navigable.sum() == pytest.approx(expected, rel=0.04)
    assert room.floor.sum() * CELL_AREA == pytest.approx(4.2**2, rel=0.04)  # the slab under the walls too
    assert room.is_navigable(np.array([2.0, 2.0]))
    assert not room.is_navigable(np.array([0.1, 2.0]))  # 0.1 m from the wall: the base would hit it
    assert room.is_navigable(np.array([0.25, 2.0]))
    assert not room.is_navigable(np.array([-5.0, 2.0]))  # outside the grid
    np.testing.assert_array_equal(room.is_navigable(np.array([[2.0, 2.0], [0.1, 2.0]])), [True, False])


def test_l_room_area_and_missing_quadrant(lroom):
    r = RADIUS
    expected = (2 * (6 - 2 * r) * (3 - 2 * r) - (3 - 2 * r) ** 2) / CELL_AREA  # the L eroded by the radius
    assert lroom.navigable.sum() == pytest.approx(expected, rel=0.03)
    assert not lroom.is_navigable(np.array([4.5, 4.5]))
    assert lroom.components.max() == 1
    assert lroom.is_navigable(np.array([5.5, 1.5])) and lroom.is_navigable(np.array([1.5, 5.5]))


def test_cell_conversions_round_trip(lroom):
    cells = np.array([[0, 0], [10, 37], [lroom.shape[0] - 1, lroom.shape[1] - 1]])
    np.testing.assert_array_equal(lroom.world_to_cell(lroom.cell_to_world(cells)), cells)
    np.testing.assert_allclose(lroom.cell_to_world(np.array([0, 0])), lroom.origin + RES / 2)
    # rows grow with y, columns with x
    a, b = lroom.world_to_cell(np.array([[1.01, 1.01], [2.01, 1.51]]))
    assert b[1] - a[1] == 20 and b[0] - a[0] == 10


def test_table_blocks_the_floor_under_it_but_its_top_is_in_reach(rooms):
    centre = np.array([(TABLE[0] + TABLE[2]) / 2, (TABLE[1] + TABLE[3]) / 2])
    r, c = rooms.world_to_cell(centre)
    assert rooms.floor[r, c] and rooms.obstacle[r, c] and not rooms.navigable[r, c]
    # the robot keeps its radius from the table's edge
    assert not rooms.is_navigable(np.array([centre[0], TABLE[1] - 0.1]))
    assert rooms.is_navigable(np.array([centre[0], TABLE[1] - 0.25]))
    # the middle of the top is 0.3 m + the radius from navigable floor: within the arm's reach
    assert reachable(rooms, [[*centre, TABLE_TOP]])[0]
    assert rooms.distance_to_navigable(centre)[0] == pytest.approx(0.3 + RADIUS, abs=RES)


def test_obstacles_count_only_inside_the_height_band():
    floors, walls = square_room()
    rug = box(0.5, 0.5, 0.0, 1.5, 1.5, 0.02)  # below the step height
    lamp = box(2.5, 2.5, 1.8, 3.0, 3.0, 2.0)  # above the robot
    bed = box(0.5, 2.5, 0.0, 1.5, 3.5, 0.5)
    grid = build((floors, walls + [rug, lamp, bed]))
    assert grid.is_navigable(np.array([1.0, 1.0]))
    assert grid.is_navigable(np.array([2.75, 2.75]))
    assert not grid.is_navigable(np.array([1.0, 3.0]))
    assert grid.obstacle[tuple(grid.world_to_cell(np.array([1.0, 3.0])))]


def test_sloped_geometry_blocks_only_where_it_is_inside_the_band():
    """A slope z = x over x in [1, 3]: it blocks the robot for z in the band (x < 1.4) only."""
    floors, walls = square_room()
    v = [[1.0, 1.0, 1.0], [3.0, 1.0, 3.0], [3.0, 2.0, 3.0], [1.0, 2.0, 1.0]]
    slope = trimesh.Trimesh(vertices=v, faces=[[0, 1, 2], [0, 2, 3]])
    grid = build((floors, walls + [slope]))

    def blocked(x):
        return grid.obstacle[tuple(grid.world_to_cell(np.array([x, 1.5])))]

    # cell centres (the grid starts at -0.2): a cell within half a cell of the slice is blocked
    assert blocked(1.075) and blocked(1.325)
    assert not blocked(0.925) and not blocked(1.475) and not blocked(2.525)
    # one shell mesh as floor and obstacle: the same grid as separate floor and wall meshes
    shell = trimesh.util.concatenate([*floors, *walls])
    np.testing.assert_array_equal(build(([shell], [shell])).navigable, build((floors, walls)).navigable)


def test_tall_solids_are_filled_not_just_outlined():
    """A wardrobe and a thick pillar rise above the robot: no face of theirs lies inside the
    band except the sides, yet no cell inside them is free (else it would be navigable)."""
    floors, walls = square_room()
    wardrobe = box(0.5, 2.5, 0.0, 1.5, 3.3, 2.0)  # 1 m x 0.8 m, 2 m high
    pillar = trimesh.creation.cylinder(radius=0.4, height=2.5, sections=24)
    pillar.apply_translation([3.0, 1.2, 1.25])
    grid = build((floors, walls + [wardrobe, pillar]))
    x, y = np.meshgrid(np.arange(0.525, 1.5, RES), np.arange(2.525, 3.3, RES))
    assert grid.obstacle[tuple(grid.world_to_cell(np.stack([x, y], axis=-1)).transpose(2, 0, 1))].all()
    assert grid.obstacle[tuple(grid.world_to_cell(np.array([3.0, 1.2])))]
    assert grid.obstacle.sum() - build(square_room()).obstacle.sum() == pytest.approx(
        (1.0 * 0.8 + np.pi * 0.4**2) / CELL_AREA, rel=0.15
    )
    assert grid.components.max() == 1


def test_thin_vertical_geometry_still_blocks():
    """A 1 cm pole and a zero-thickness vertical panel project to less than a cell."""
    floors, walls = square_room()
    pole = box(1.0, 1.0, 0.0, 1.01, 1.01, 1.0)
    panel = trimesh.Trimesh(vertices=[[3.0, 0.5, 0.0], [3.0, 1.5, 0.0], [3.0, 1.5, 1.0]], faces=[[0, 1, 2]])
    grid = build((floors, walls + [pole, panel]))
    assert grid.obstacle[tuple(grid.world_to_cell(np.array([1.005, 1.005])))]
    assert grid.obstacle[tuple(grid.world_to_cell(np.array([3.0, 1.2])))]
    assert not grid.is_navigable(np.array([1.1, 1.1]))


def test_path_goes_around_the_table(rooms):
    start, goal = np.array([2.0, 1.0]), np.array([2.0, 3.0])
    path = rooms.shortest_path(start, goal)
    np.testing.assert_allclose(path[0], start)
    np.testing.assert_allclose(path[-1], goal)
    # every point along the path (sampled each cm) is navigable
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    assert seg[1:-1].max() <= RES * np.sqrt(2) + 1e-9 and seg.max() <= 2 * RES  # the ends are off-centre
    s = np.concatenate([[0], np.cumsum(seg)])
    dense = np.stack([np.interp(np.arange(0, s[-1], 0.01), s, path[:, k]) for k in range(2)], axis=1)
    assert rooms.is_navigable(dense).all()
    # around the blocked band (table + radius) on one side: about 0.86 + 1.0 + 0.86 m
    assert 2.5 < s[-1] < 3.1
    assert path[:, 0].min() < TABLE[0] - RADIUS or path[:, 0].max() > TABLE[2] + RADIUS


def test_doorway_connects_the_rooms(rooms):
    a, b = np.array([1.0, 1.0]), np.array([6.0, 3.0])
    assert rooms.components.max() == 1
    path = rooms.shortest_path(a, b)
    crossing = path[np.argmin(np.abs(path[:, 0] - 4.05))]
    assert DOOR[0] + RADIUS - RES <= crossing[1] <= DOOR[1] - RADIUS + RES
    assert rooms.component_of(a)[tuple(rooms.world_to_cell(b))]


def test_closed_rooms_are_two_components():
    grid = build(two_rooms(door=False))
    assert grid.components.max() == 2
    with pytest.raises(NoPath, match="different connected components"):
        grid.shortest_path(np.array([1.0, 1.0]), np.array([6.0, 3.0]))
    with pytest.raises(NoPath, match="not on navigable floor"):
        grid.shortest_path(np.array([1.0, 1.0]), np.array([2.0, 2.0]))  # the goal is under the table


def test_random_navigable_points(rooms):
    pts = np.array([rooms.random_navigable_point(np.random.default_rng(s)) for s in range(200)])
    assert rooms.is_navigable(pts).all()
    np.testing.assert_array_equal(pts[0], rooms.random_navigable_point(np.random.default_rng(0)))
    in_b = rooms.component_of(np.array([6.0, 2.0])) & (
        rooms.cell_to_world(np.indices(rooms.shape).transpose(1, 2, 0))[..., 0] > 4.1
    )
    pts_b = np.array([rooms.random_navigable_point(np.random.default_rng(s), mask=in_b) for s in range(50)])
    assert (pts_b[:, 0] > 4.1).all()


def test_scenes_without_navigable_floor_are_clear_errors():
    floors, walls = square_room()
    with pytest.raises(NoNavigableFloor, match="no floor to navigate"):
        OccupancyGrid.from_meshes([], walls)
    with pytest.raises(NoNavigableFloor, match="no floor to navigate"):  # only a table-high "floor"
        OccupancyGrid.from_meshes([box(0, 0, 0.7, 2, 2, 0.8)], walls)
    corridor = [wall(-0.1, -0.1, 3, 0), wall(-0.1, 0.3, 3, 0.4)]  # 0.3 m wide: narrower than the robot
    with pytest.raises(NoNavigableFloor, match="fits nowhere"):
        OccupancyGrid.from_meshes([slab(0, 0, 3, 0.3)], corridor, robot_radius=RADIUS)


def test_distance_to_navigable(room):
    d = room.distance_to_navigable(np.array([[2.0, 2.0], [2.0, -1.0], [2.0, 4.0]]))
    first = RADIUS + RES / 2  # the first navigable cell centre is about this far from the inner wall face
    assert d[0] == pytest.approx(0.0, abs=RES)
    assert d[1] == pytest.approx(1.0 + first, abs=RES)  # outside the grid
    assert d[2] == pytest.approx(first, abs=RES)


def test_stretch_constants():
    reach = StretchReach()
    assert reach.horizontal_reach == pytest.approx(0.665)
    assert reach.max_surface_height == pytest.approx(0.95)


def test_reachability_known_answers(lroom):
    # the navigable edge towards the missing quadrant, at x = 4.5: about 3 - radius
    column = lroom.navigable[:, lroom.world_to_cell(np.array([4.5, 0.0]))[1]]
    edge_y = lroom.cell_to_world(np.array([np.nonzero(column)[0].max(), 0]))[1]
    assert edge_y == pytest.approx(3 - RADIUS, abs=RES)
    points = np.array(
        [
            [4.5, edge_y + 0.3, 0.8],  # 0.3 m beyond the navigable edge, at table height
            [4.5, edge_y + 1.5, 0.8],  # 1.5 m beyond: out of the arm's reach
            [4.5, edge_y + 0.3, 1.8],  # a 1.8 m shelf: above the lift
            [4.5, edge_y + 0.3, 0.95],  # the highest surface the place policy reaches
            [4.5, edge_y + 0.3, 0.0],  # the floor
            [4.5, edge_y + 0.3, -0.2],  # below the floor
        ]
    )
    np.testing.assert_array_equal(reachable(lroom, points), [True, False, False, True, True, False])
    assert not reachable(lroom, [[4.5, edge_y + 0.3, 0.8]], StretchReach(arm_extension=0.1))[0]


def test_to_image(rooms):
    img = rooms.to_image()
    assert img.shape == (*rooms.shape, 3) and img.dtype == np.uint8
    white = np.all(img == 255, axis=-1)
    assert white.sum() == rooms.navigable.sum()
    np.testing.assert_array_equal(white[::-1], rooms.navigable)  # +y is up in the picture
