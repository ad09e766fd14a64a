"""Placement labels on hand-made geometry: where a footprint fits, back-projection."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from spfactory.sim.geometry import raster
from spfactory.sim.render.world import intrinsics_matrix
from spfactory.sim.views.labels import FitMaps, SceneTriangles, back_project
from spfactory.sim.views.viewpoints import look_at

TABLE = 1
TOP_Z = 0.75


def box(extents, center) -> trimesh.Trimesh:
    return trimesh.creation.box(extents, trimesh.transformations.translation_matrix(center))


def table_scene(board_z: float | None = None, clutter_xy: tuple[float, float] | None = None):
    """A 1.0 x 0.6 m table top (top at 0.75 m) centred at the origin, optionally a board above
    its left half and a 10 cm clutter cube on it."""
    meshes = [(TABLE, box((1.0, 0.6, 0.04), (0, 0, TOP_Z - 0.02)))]
    if board_z is not None:
        meshes.append((-2, box((0.5, 0.6, 0.02), (-0.25, 0, board_z + 0.01))))
    if clutter_xy is not None:
        meshes.append((-4, box((0.1, 0.1, 0.1), (*clutter_xy, TOP_Z + 0.05))))
    return meshes


def fits_at(maps: FitMaps, xy) -> bool:
    return bool(maps.fits(np.array([[*xy, TOP_Z]]), np.array([TABLE]))[0])


def test_a_footprint_fits_where_the_whole_of_it_is_on_the_top():
    maps = FitMaps(SceneTriangles(table_scene()), [TABLE], (0.3, 0.2, 0.2))
    assert fits_at(maps, (0.0, 0.0))
    assert fits_at(maps, (0.33, 0.18))  # 0.3 x 0.2 still inside 1.0 x 0.6 (yaw 0)
    assert not fits_at(maps, (0.45, 0.0))  # half of it over the edge at every yaw
    assert not fits_at(maps, (0.0, 0.29))
    # the area where it fits: (1.0 - 0.3) x (0.6 - 0.2) at yaw 0 plus what the other yaws add
    level = maps._levels_of(TABLE)[0]
    area = level.fits.sum() * 0.01**2
    assert 0.7 * 0.4 * 0.95 < area < 0.7 * 0.4 + 0.05


def test_something_in_the_way_blocks_only_objects_that_reach_it():
    low_board = FitMaps(SceneTriangles(table_scene(board_z=TOP_Z + 0.25)), [TABLE], (0.2, 0.2, 0.3))
    assert not fits_at(low_board, (-0.25, 0.0)), "a 30 cm object under a board 25 cm above"
    assert fits_at(low_board, (0.25, 0.0)), "beside the board there is room"
    short = FitMaps(SceneTriangles(table_scene(board_z=TOP_Z + 0.25)), [TABLE], (0.2, 0.2, 0.1))
    assert fits_at(short, (-0.25, 0.0)), "a 10 cm object fits under it"
    clutter = FitMaps(SceneTriangles(table_scene(clutter_xy=(0.2, 0.0))), [TABLE], (0.2, 0.2, 0.1))
    assert not fits_at(clutter, (0.2, 0.0)) and not fits_at(clutter, (0.2, 0.1))
    assert fits_at(clutter, (-0.2, 0.0))


def test_hidden_objects_are_not_in_the_way():
    scene = SceneTriangles(table_scene(clutter_xy=(0.2, 0.0)))
    assert not fits_at(FitMaps(scene, [TABLE], (0.2, 0.2, 0.1)), (0.2, 0.0))
    assert fits_at(FitMaps(scene, [TABLE], (0.2, 0.2, 0.1), hidden=[-4]), (0.2, 0.0))


def test_a_point_at_another_height_does_not_count_as_on_the_level():
    maps = FitMaps(SceneTriangles(table_scene()), [TABLE], (0.2, 0.2, 0.1))
    assert not maps.fits(np.array([[0.0, 0.0, TOP_Z + 0.1]]), np.array([TABLE])).any()


def test_grid_fill_marks_the_cells_a_triangle_covers():
    grid = raster.Grid(0.0, 0.0, 0.1, 10, 10)
    cells = grid.fill(np.array([[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]]))
    assert 45 <= cells.sum() <= 65  # half of 100 cells, give or take the diagonal
    assert cells[0, 9] and not cells[9, 0]  # row = y: the triangle is below the diagonal y = x


@pytest.mark.parametrize("pixel", [(0, 0), (159, 119), (80, 60)])
def test_back_projection_inverts_projection(pixel):
    K = intrinsics_matrix(160, 120, 60.0)
    pose = look_at([1.0, -2.0, 1.5], [0.0, 0.0, 0.5])
    depth = np.full((120, 160), 2.5, np.float32)
    u, v = pixel
    only = np.zeros((120, 160), bool)
    only[v, u] = True
    camera = np.linalg.inv(pose) @ np.array([*back_project(depth, K, pose, only)[0], 1.0])
    assert camera[2] == pytest.approx(2.5)
    assert (K @ (camera[:3] / camera[2]))[:2] == pytest.approx([u, v])
