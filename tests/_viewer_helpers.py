"""Test helpers for the viewer: where a look-at camera sees world points, written here with
plain vector algebra (independent of the viewer's own camera code)."""

from __future__ import annotations

import math

import numpy as np


def project_look_at(view, fov: float, aspect: float, pts: np.ndarray):
    """Normalised image coordinates (N, 2) (x, y in [-1, 1] inside the image, y up) and depths
    along the view axis (N,) of world points ``pts`` (N, 3) for a look-at camera (``view``:
    position / look_at / up; ``fov`` vertical, radians; ``aspect`` width / height)."""
    pos, at, up = (np.asarray(a, float) for a in (view.position, view.look_at, view.up))
    f = (at - pos) / np.linalg.norm(at - pos)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    rel = pts - pos
    zc = rel @ f
    t = math.tan(fov / 2)
    return np.stack([(rel @ r) / zc / (t * aspect), (rel @ u) / zc / t], 1), zc
