"""The SP metrics on hand-made masks whose answers are worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from spfactory.eval.metrics import (
    components,
    mask_change,
    min_component_pixels,
    pixel_score,
    receptacle_surface_map,
    semantic_score,
    upward_surface_from_depth,
)
from spfactory.eval.priors import canonical, has_receptacles, valid_receptacles


def box(shape, y0, y1, x0, x1) -> np.ndarray:
    mask = np.zeros(shape, bool)
    mask[y0:y1, x0:x1] = True
    return mask


SHAPE = (100, 100)  # 0.5% of the image = 50 pixels


def test_one_component_exactly_on_the_target_is_perfect():
    # the public code scores exactly one component as P = R = 0
    target = box(SHAPE, 10, 30, 10, 30).astype(int)
    score = semantic_score(target > 0, target)
    assert (score.covered, score.false_positives, score.labels) == (1, 0, 1)
    assert score.precision == 1.0 and score.recall == 1.0


def test_a_component_off_the_labels_is_a_false_positive():
    # the public code never counts a component that does not touch T
    target = box(SHAPE, 10, 30, 10, 30).astype(int)
    prediction = (target > 0) | box(SHAPE, 60, 80, 60, 80)
    score = semantic_score(prediction, target)
    assert (score.covered, score.false_positives) == (1, 1)
    assert score.precision == 0.5 and score.recall == 1.0
    alone = semantic_score(box(SHAPE, 60, 80, 60, 80), target)
    assert alone.precision == 0.0 and alone.recall == 0.0


def test_components_under_half_a_percent_of_the_image_are_ignored():
    target = box(SHAPE, 10, 30, 10, 30).astype(int)
    speck = box(SHAPE, 70, 77, 70, 77)  # 49 pixels < 50
    assert semantic_score((target > 0) | speck, target).false_positives == 0
    blob = box(SHAPE, 70, 75, 70, 80)  # exactly 50 pixels: kept
    assert semantic_score((target > 0) | blob, target).false_positives == 1


LOW = (120, 160)  # 0.5% of the image = 96 pixels


def test_a_component_the_size_of_the_target_always_counts():
    small = box(LOW, 50, 54, 60, 65)  # 20 pixels
    assert min_component_pixels(small) == 20
    exact = semantic_score(small, small.astype(int), min_pixels=min_component_pixels(small))
    assert exact.precision == 1.0 and exact.recall == 1.0
    assert semantic_score(small, small.astype(int)).precision == 0.0  # the image-share rule alone drops it
    speck = box(LOW, 5, 9, 140, 145)  # 20 pixels off the target
    large = box(LOW, 40, 50, 40, 60)  # 200 pixels: the 96-pixel share is the smaller
    assert min_component_pixels(large) == 96
    assert semantic_score(large | speck, large.astype(int), min_pixels=96).false_positives == 0
    tiny = box(LOW, 50, 52, 60, 65)  # 10 pixels: the speck is not smaller than the target
    assert min_component_pixels(tiny) == 10
    beside_tiny = semantic_score(tiny | speck, tiny.astype(int), min_pixels=10)
    assert (beside_tiny.covered, beside_tiny.false_positives, beside_tiny.precision) == (1, 1, 0.5)
    # the largest piece counts, not the total: two pieces of 10 and 30 pixels give 30
    assert min_component_pixels(tiny | box(LOW, 80, 85, 10, 16)) == 30
    assert min_component_pixels(np.zeros(LOW, bool)) == 96  # no target: the image share alone


def test_mask_change_between_two_masks():
    left, right = box(SHAPE, 0, 10, 0, 10), box(SHAPE, 0, 10, 5, 15)  # centroids 5 columns apart
    iou, move = mask_change(left, right)
    assert iou == pytest.approx(50 / 150) and move == pytest.approx(5 / np.hypot(100, 100))
    assert mask_change(left, left) == (1.0, 0.0)
    assert mask_change(left, np.zeros(SHAPE, bool)) == (0.0, None)  # nothing to move to
    assert mask_change(np.zeros(SHAPE, bool), np.zeros(SHAPE, bool)) == (None, None)


def test_iot_must_exceed_the_threshold():
    target = box(SHAPE, 0, 100, 0, 50).astype(int)
    half = box(SHAPE, 0, 10, 40, 60)  # 10 of 20 columns on the label: IoT 0.5 exactly
    assert semantic_score(half, target).covered == 0
    more = box(SHAPE, 0, 10, 38, 58)  # 12 of 20: IoT 0.6
    assert semantic_score(more, target).covered == 1


def test_a_component_straddling_two_receptacles_is_one_verdict():
    labels = np.zeros(SHAPE, int)
    labels[:, :50] = 3
    labels[:, 50:] = 7
    spill = box(SHAPE, 0, 10, 38, 58)  # 60% on 3, 40% on 7: covers 3, no false positive
    score = semantic_score(spill, labels)
    assert (score.covered, score.false_positives, score.labels) == (1, 0, 2)
    assert score.precision == 1.0 and score.recall == 0.5
    even = box(SHAPE, 0, 10, 40, 60)  # 50/50: covers nothing, one false positive (not two)
    assert (semantic_score(even, labels).covered, semantic_score(even, labels).false_positives) == (0, 1)


def test_labels_count_once_however_many_components_cover_them():
    labels = box(SHAPE, 0, 100, 0, 100).astype(int) * 5
    two = box(SHAPE, 0, 10, 0, 10) | box(SHAPE, 50, 60, 50, 60)
    score = semantic_score(two, labels)
    assert (score.covered, score.false_positives, score.labels) == (1, 0, 1)


def test_empty_predictions_and_empty_label_maps():
    target = box(SHAPE, 10, 30, 10, 30).astype(int)
    nothing = np.zeros(SHAPE, bool)
    missed = semantic_score(nothing, target)
    assert missed.precision == 0.0 and missed.recall == 0.0
    none = semantic_score(nothing, np.zeros(SHAPE, int))
    assert none.precision == 1.0 and none.recall is None
    claimed = semantic_score(box(SHAPE, 10, 30, 10, 30), np.zeros(SHAPE, int))
    assert claimed.precision == 0.0 and claimed.recall is None


def test_diagonal_neighbours_form_one_component():
    mask = box(SHAPE, 0, 10, 0, 10) | box(SHAPE, 10, 20, 10, 20)
    assert components(mask)[1] == 1


def test_pixel_scores():
    prediction = box(SHAPE, 0, 10, 0, 10)  # 100 pixels
    target = box(SHAPE, 0, 10, 5, 15)  # 100 pixels, 50 shared
    score = pixel_score(prediction, target)
    assert score.iou == pytest.approx(50 / 150)
    assert score.dice == pytest.approx(0.5)
    assert score.precision == 0.5 and score.recall == 0.5
    empty = pixel_score(np.zeros(SHAPE, bool), target)
    assert (empty.iou, empty.precision, empty.recall) == (0.0, 0.0, 0.0)


def test_receptacle_surface_map_keeps_valid_receptacles_where_they_face_up():
    ids = np.array([[1, 1, 2, 2], [1, 1, 2, 2], [8, 8, 8, 8]])
    surface = np.array([[1, 0, 1, 1], [1, 0, 1, 1], [1, 1, 1, 1]], bool)
    t = receptacle_surface_map(ids, surface, {1, 8})
    assert t.tolist() == [[1, 0, 0, 0], [1, 0, 0, 0], [8, 8, 8, 8]]


def test_upward_surface_from_depth_finds_the_floor_not_the_wall():
    # an upright camera 1 m above a floor, a wall 3 m ahead: floor pixels (rows whose ray meets the
    # floor before the wall) face up, wall pixels do not
    height, width, f = 60, 80, 50.0
    K = np.array([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1]])
    v = np.arange(height)[:, None] - height / 2 + 0.0 * np.arange(width)[None]
    slope = v / f  # y / z of each pixel's ray
    floor_depth = np.where(slope > 0, 1.0 / np.maximum(slope, 1e-9), np.inf)
    depth = np.minimum(floor_depth, 3.0)
    up = upward_surface_from_depth(depth, K)
    first_floor_row = int(np.argmax(floor_depth[:, 0] < 3.0))  # 1 / (v / f) < 3  <=>  v > f / 3
    assert not up[1 : first_floor_row - 1, 1:-1].any()  # the wall
    assert up[first_floor_row + 1 : -1, 1:-1].all()  # the floor
    # the same floor seen by a camera pitched down 45 degrees (camera -> upright frame), up from its pose
    pitch = np.deg2rad(45)
    rotation = np.array([[1, 0, 0], [0, np.cos(pitch), np.sin(pitch)], [0, -np.sin(pitch), np.cos(pitch)]])
    ray = np.stack(np.meshgrid((np.arange(width) - width / 2) / f, (np.arange(height) - height / 2) / f), -1)
    direction = np.concatenate([ray, np.ones((height, width, 1))], -1) @ rotation.T  # upright-frame rays
    tilted_depth = 1.0 / direction[..., 1]  # z along the tilted optical axis where the ray meets y = 1
    assert (tilted_depth > 0).all()
    world_from_camera = np.eye(4)
    world_from_camera[:3, :3] = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]]) @ rotation  # world z up
    assert upward_surface_from_depth(tilted_depth, K, world_from_camera)[1:-1, 1:-1].all()


def test_prior_tables_fold_synonyms():
    assert canonical("Sofa") == canonical("couch") == "couch"
    assert canonical("Shelves") == canonical("Shelve") == canonical("shelf") == "shelf"
    assert canonical("Kitchen") == canonical("floor") == "floor"
    assert valid_receptacles("book", "table5") == {"coffee table", "table", "shelf", "bookshelf", "couch"}
    assert valid_receptacles("table lamp", "table5") == {"nightstand", "chest of drawers"}
    assert valid_receptacles("trash can", "table6") == {"floor"}  # the LLM answered rooms
    assert not has_receptacles("trash can", "table5") and has_receptacles("toaster", "table5")
    with pytest.raises(KeyError, match="no row"):
        valid_receptacles("blender", "table5")
