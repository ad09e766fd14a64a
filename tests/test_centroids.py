"""The histogram of where a run's SP targets lie in the frame (stats.json `targets`)."""

from __future__ import annotations

from spfactory.core import centroids


def meta(*boxes):
    return {"width": 100, "height": 50, "objects": [{"bbox": list(b)} for b in boxes]}


def test_objects_are_counted_by_the_centre_of_their_box():
    histogram = centroids.empty()
    centroids.add(histogram, meta((45, 20, 55, 30)))  # the middle: row 5, column 5
    centroids.add(histogram, meta((0, 0, 4, 4), (96, 46, 100, 50)))  # two corners
    centroids.add(histogram, meta())  # nothing in view
    grid = histogram["centroids"]
    assert grid[5][5] == 1 and grid[0][0] == 1 and grid[9][9] == 1
    assert histogram["objects"] == 3 and histogram["samples_without_object"] == 1
    assert centroids.centre_share(histogram) == 1 / 3
    other = centroids.empty()
    centroids.add(other, meta((45, 20, 55, 30)))
    centroids.merge(histogram, other)
    assert histogram["centroids"][5][5] == 2 and histogram["objects"] == 4
    assert centroids.centre_share(centroids.empty()) is None
