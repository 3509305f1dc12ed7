"""Rigid motions of the body-fixed frame (x' = R x + t, metres): the best fit between two
point sets, and a camera carried along by one (the align stage's corrected cameras)."""

from __future__ import annotations

from typing import Protocol

import numpy as np


def kabsch(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R and translation t minimising |R source + t - target| (N, 3 each)."""
    cs, ct = source.mean(axis=0), target.mean(axis=0)
    u, _, vt = np.linalg.svd((source - cs).T @ (target - ct))
    sign = np.sign(np.linalg.det(vt.T @ u.T))
    rotation = vt.T @ np.diag([1.0, 1.0, sign]) @ u.T
    return rotation, ct - rotation @ cs


class Camera(Protocol):
    def look_vectors(
        self, line: np.ndarray, sample: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]: ...

    def ground_to_image(
        self, ground: np.ndarray, initial_line: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]: ...


class MovedCamera:
    """``camera`` moved with the ground by (``rotation``, ``translation``): it sees the
    moved point R x + t where ``camera`` saw x, at the same image (line, sample)."""

    def __init__(self, camera: Camera, rotation: np.ndarray, translation: np.ndarray) -> None:
        self.camera = camera
        self.rotation = np.asarray(rotation, float)
        self.translation = np.asarray(translation, float)

    def look_vectors(self, line: np.ndarray, sample: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Moved positions (N, 3) m and look vectors (N, 3), body-fixed."""
        position, look = self.camera.look_vectors(line, sample)
        return position @ self.rotation.T + self.translation, look @ self.rotation.T

    def ground_to_image(
        self, ground: np.ndarray, initial_line: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Image (line, sample) of body-fixed ground points (N, 3) m."""
        original = (np.asarray(ground, float) - self.translation) @ self.rotation
        return self.camera.ground_to_image(original, initial_line)
