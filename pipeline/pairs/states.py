"""Where each product's spacecraft was, and where the Sun was, when it saw a ground point.

For ground points G, the spacecraft position, the Sun position and the GSD at the time
the image sees G:

- with a camera: ground_to_image(G) gives the line, ``camera.time(line)`` the time, and
  the camera's position and ``camera.sun_position`` then (``camera_states``);
- without one, the label-only estimate (``pipeline.pairs.label_model``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import fields

import numpy as np

from pipeline.camera import LinescanCamera
from pipeline.errors import GeometryError
from pipeline.pairs.label_model import LabelPoses, label_states
from pipeline.pairs.view import View, ViewStates


def camera_states(camera: LinescanCamera, ground: np.ndarray) -> ViewStates:
    """States of an image with a camera seeing ground points (K, 3); raises GeometryError
    when the camera never sees them.

    Where the camera puts a point outside its image (a supplied camera's along-track
    error can do that for a short image), the position is carried from the nearest image
    edge along the velocity there (the orbit bends by ~1 m over 2 km), not read from an
    extrapolated position table; the GSD is the edge's.
    """
    line, sample = camera.ground_to_image(ground)
    t = camera.time(line)
    edge_line = np.clip(line, 0.0, camera.lines)
    edge_time = camera.time(edge_line)
    position, velocity = camera.position_velocity(edge_time)
    position = position + (t - edge_time)[:, None] * velocity
    sample = np.clip(sample, 0.0, camera.samples - 1.0)
    pixel = camera.image_to_ground(
        np.concatenate([edge_line, edge_line]), np.concatenate([sample, sample + 1.0])
    )
    gsd = np.linalg.norm(pixel[len(line) :] - pixel[: len(line)], axis=-1)
    if np.isnan(gsd).any():
        raise GeometryError(f"image {camera.isd.path}: a pixel's ray misses the Moon")
    return ViewStates(
        position, camera.sun_position(edge_time), gsd, np.zeros(len(line)), np.ones(len(line), bool)
    )


def view_states(
    views: Sequence[View], poses: LabelPoses, index: np.ndarray, ground: np.ndarray
) -> ViewStates:
    """States of views ``index`` (K,) seeing ground points (K, 3): from the camera where a
    view has one that sees the points, else from the label-only estimate ``poses``."""
    states = label_states(poses, index, ground)
    if all(view.camera is None for view in views):
        return states
    order = np.argsort(index, kind="stable")
    groups, starts = np.unique(index[order], return_index=True)
    for view, rows in zip(groups, np.split(order, starts[1:])):
        camera = views[view].camera
        if camera is None:
            continue
        try:
            seen = camera_states(camera, ground[rows])
        except GeometryError:
            continue  # the label-only estimate stands, flagged as approximate
        for name in (f.name for f in fields(ViewStates)):
            getattr(states, name)[rows] = getattr(seen, name)
    return states
