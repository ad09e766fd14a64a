"""Camera poses: an off-centre aim puts the point where it was asked to be in the picture."""

from __future__ import annotations

import numpy as np

from spfactory.sim.views.viewpoints import aim_off_centre, look_at


def project(pose: np.ndarray, point, width: int, height: int, fov_deg: float) -> np.ndarray:
    """Where `point` lands, as a share of the half-frame from the centre (x right, y down)."""
    f = height / 2 / np.tan(np.deg2rad(fov_deg) / 2)
    x, y, z = (np.linalg.inv(pose) @ np.r_[point, 1.0])[:3]
    return np.array([f * x / z / (width / 2), f * y / z / (height / 2)])


def test_an_off_centre_aim_lands_the_point_at_the_offset_without_rolling():
    eye, target = np.array([1.5, 0.3, 1.0]), np.array([0.0, 0.0, 0.6])
    centred = look_at(eye, target)
    assert np.allclose(project(centred, target, 160, 120, 60), 0, atol=1e-9)
    for offset in ([0.8, 0.0], [-0.6, 0.0], [0.0, 0.7], [0.0, -0.7], [0.5, -0.5], [-0.8, 0.8]):
        pose = aim_off_centre(centred, target, offset, 60, 160 / 120)
        assert np.allclose(pose[:3, 3], eye)  # turned, not moved
        assert np.allclose(project(pose, target, 160, 120, 60), offset, atol=0.1)
        assert abs(pose[2, 0]) < 1e-9  # the camera's x axis stays horizontal: no roll
