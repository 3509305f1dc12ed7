"""Ray midpoints against closed forms, and the triangulate stage's ray pairs through real
cameras (the fixture ISD): a ground point seen by two cameras comes back where it was."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pipeline.camera import LinescanCamera, load_isd
from pipeline.geometry.rays import midpoint
from tests.conftest import ISD_FIXTURE


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_crossing_rays_meet_at_their_intersection():
    target = np.array([[10.0, -4.0, 2.0], [0.0, 0.0, 0.0]])
    o1 = np.array([[0.0, 0.0, 100.0], [5.0, 5.0, 5.0]])
    o2 = np.array([[50.0, 0.0, 90.0], [-3.0, 7.0, 1.0]])
    points, errors = midpoint(o1, _unit(target - o1), o2, _unit(target - o2))
    assert np.allclose(points, target, atol=1e-9) and np.allclose(errors, 0.0, atol=1e-9)


def test_skew_rays_give_the_middle_of_their_common_perpendicular():
    """Rays along x at z = +h and along y at z = -h: closest points (0, 0, +-h)."""
    h = 3.5
    points, errors = midpoint(
        np.array([[-7.0, 0.0, h]]),
        np.array([[1.0, 0.0, 0.0]]),
        np.array([[0.0, 9.0, -h]]),
        np.array([[0.0, -1.0, 0.0]]),
    )
    assert points[0] == pytest.approx([0.0, 0.0, 0.0]) and errors[0] == pytest.approx(2 * h)


def test_parallel_rays_have_no_midpoint():
    points, errors = midpoint(
        np.zeros((1, 3)),
        np.array([[0.0, 0.0, 1.0]]),
        np.array([[1.0, 0.0, 0.0]]),
        np.array([[0.0, 0.0, 1.0]]),
    )
    assert not np.isfinite(points).all()


def test_a_real_camera_ray_and_a_second_view_triangulate_the_ground_point():
    """Rays through the fixture camera (ground to image, then image to ray) and rays from the
    spacecraft 10 s later to the same ground points meet there, to a millimetre: the
    camera's round trip and the midpoint together."""
    camera = LinescanCamera(
        dataclasses.replace(load_isd(ISD_FIXTURE), image_lines=101051, image_samples=12000)
    )
    rng = np.random.default_rng(5)
    ground = camera.image_to_ground(
        rng.uniform(30000, 40000, 200), rng.uniform(0, 12000, 200), rng.uniform(-500, 500, 200)
    )
    o1, d1 = camera.look_vectors(*camera.ground_to_image(ground))
    o2 = np.repeat(camera.position_velocity(10.0)[0], len(ground), axis=0)
    points, errors = midpoint(o1, d1, o2, _unit(ground - o2))
    assert np.linalg.norm(points - ground, axis=1).max() < 1e-3
    assert errors.max() < 1e-3
