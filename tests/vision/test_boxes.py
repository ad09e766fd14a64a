import numpy as np
import pytest

from spfactory.vision import boxes


def test_iou_of_hand_made_boxes():
    assert boxes.iou([0, 0, 10, 10], [0, 0, 10, 10]) == 1.0  # identical
    assert boxes.iou([0, 0, 10, 10], [20, 20, 30, 30]) == 0.0  # disjoint
    assert boxes.iou([0, 0, 10, 10], [10, 0, 20, 10]) == 0.0  # touching along an edge
    assert boxes.iou([0, 0, 10, 10], [10, 10, 20, 20]) == 0.0  # touching at a corner
    assert boxes.iou([0, 0, 10, 10], [2, 2, 7, 7]) == pytest.approx(25 / 100)  # nested: inner / outer
    assert boxes.iou([0, 0, 2, 2], [1, 1, 3, 3]) == pytest.approx(1 / 7)  # partial: 1 / (4 + 4 - 1)
    assert boxes.iou([1, 1, 3, 3], [0, 0, 2, 2]) == pytest.approx(1 / 7)  # symmetric


def test_iou_is_not_the_papers_typo():
    # The paper's code took the intersection's left edge as max(box1[0], box1[0]): for these boxes it
    # finds an intersection of 2x2 = 4 and an IoU of 4 / (4 + 4 - 4) = 1.0. The overlap is 1x2.
    assert boxes.iou([0, 0, 2, 2], [1, 0, 3, 2]) == pytest.approx(2 / 6)


def test_iou_of_boxes_without_area_is_zero():
    assert boxes.iou([5, 5, 5, 5], [5, 5, 5, 5]) == 0.0
    assert boxes.iou([0, 0, 10, 10], [3, 3, 3, 8]) == 0.0
    assert boxes.area([4, 4, 2, 2]) == 0.0  # inverted


def test_covered_fraction():
    assert boxes.covered_fraction([2, 2, 4, 4], [0, 0, 10, 10]) == 1.0
    assert boxes.covered_fraction([8, 0, 12, 10], [0, 0, 10, 10]) == pytest.approx(0.5)
    assert boxes.covered_fraction([0, 0, 10, 10], [2, 2, 4, 4]) == pytest.approx(0.04)


def test_nms_keeps_the_best_of_overlapping_boxes():
    found = [[0, 0, 10, 10], [1, 0, 11, 10], [20, 20, 30, 30], [0, 0, 10, 10]]
    scores = [0.5, 0.9, 0.3, 0.4]
    # box 1 (best) suppresses 0 (IoU 9/11) and 3 (the same as 0); box 2 overlaps nothing
    assert boxes.nms(found, scores, 0.5) == [1, 2]
    assert boxes.nms(found, scores, 1.0) == [1, 0, 3, 2]  # 1.0: nothing is suppressed


def test_merge_overlapping_groups_chains_and_leaves_the_rest():
    row = [[0, 0, 10, 20], [8, 0, 18, 20], [16, 0, 26, 20]]  # 0-1 and 1-2 overlap, 0-2 do not
    apart = [[50, 50, 60, 60]]
    touching = [[26, 0, 30, 20]]  # touches box 2 only along an edge: IoU 0
    assert boxes.merge_overlapping(row + apart + touching) == [[0, 1, 2], [3], [4]]
    # with a higher bar, the small overlaps (IoU 2*20 / (2*200 - 40) = 0.11) do not merge
    assert boxes.merge_overlapping(row, min_iou=0.2) == [[0], [1], [2]]
    assert boxes.union_box(row) == (0, 0, 26, 20)


def test_normalised_boxes_to_pixels_in_a_frame():
    centre_boxes = np.array([[0.5, 0.25, 0.5, 0.1], [0.9, 0.9, 0.4, 0.4]])
    xyxy = boxes.cxcywh_to_xyxy(centre_boxes)
    np.testing.assert_allclose(xyxy[0], [0.25, 0.2, 0.75, 0.3])
    # a 200x100 image: relative to the image itself, and relative to a 200x200 padded square
    np.testing.assert_allclose(boxes.to_pixels(xyxy, (200, 100), (200, 100))[0], [50, 20, 150, 30])
    np.testing.assert_allclose(boxes.to_pixels(xyxy, (200, 200), (200, 100))[0], [50, 40, 150, 60])
    # the second box runs past the image: clipped to it
    np.testing.assert_allclose(boxes.to_pixels(xyxy, (200, 200), (200, 100))[1], [140, 100, 200, 100])


def test_scale_and_centre():
    assert boxes.scale([10, 20, 30, 40], 0.5, 2) == (5, 40, 15, 80)
    assert boxes.centre([10, 20, 30, 40]) == (20, 30)
