"""Top-down geometry of scenes: rasters of triangles, occupancy grids and paths, frontier exploration."""
