import numpy as np
import pytest

from spfactory.core.masks import decode_rle, encode_rle, mask_area, mask_bbox


def test_rle_round_trip_of_hand_made_masks():
    mask = np.zeros((5, 7), bool)
    mask[1:3, 2:6] = True  # a 2x4 block
    mask[4, 0] = True  # and a lone pixel in a corner
    rle = encode_rle(mask)
    assert rle["size"] == [5, 7]
    assert isinstance(rle["counts"], str)
    assert np.array_equal(decode_rle(rle), mask)
    assert mask_area(rle) == 9


@pytest.mark.parametrize("fill", [False, True])
def test_rle_of_empty_and_full_masks(fill):
    mask = np.full((4, 3), fill)
    decoded = decode_rle(encode_rle(mask))
    assert decoded.shape == (4, 3) and np.array_equal(decoded, mask)


def test_rle_reads_uncompressed_coco_counts():
    # column-major runs: 3 zeros, 2 ones, 4 zeros in a 3x3 image -> pixels (0,1) and (1,1)
    decoded = decode_rle({"size": [3, 3], "counts": [3, 2, 4]})
    expected = np.zeros((3, 3), bool)
    expected[0:2, 1] = True
    assert np.array_equal(decoded, expected)


def test_rle_random_masks_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(20):
        mask = rng.random((int(rng.integers(1, 40)), int(rng.integers(1, 40)))) > 0.5
        assert np.array_equal(decode_rle(encode_rle(mask)), mask)


def test_bbox_is_tight_and_exclusive():
    mask = np.zeros((10, 10), bool)
    mask[2:5, 3:9] = True
    assert mask_bbox(mask) == [3.0, 2.0, 9.0, 5.0]
    with pytest.raises(ValueError, match="empty"):
        mask_bbox(np.zeros((3, 3), bool))
