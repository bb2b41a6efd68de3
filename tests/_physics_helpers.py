"""Shared pieces of the physics tests: the backends built directly, and the expected pad
stiffness from plain geometry (independent of the backends' ray-cast patch)."""

from __future__ import annotations

import numpy as np

from gentlegrasp.world import k_of_score

#: The 2F-140 pad face (m): 27 mm wide, 65 mm tall from the fingertip.
PAD_HALF_WIDTH = 0.0135
PAD_HEIGHT = 0.065


def make_backend(name: str, cache: str):
    """The PyBullet or MuJoCo backend with its model files cached in ``cache``."""
    if name == "pybullet":
        from gentlegrasp_pybullet import PyBulletConfig
        from gentlegrasp_pybullet._backend import PyBulletBackend

        return PyBulletBackend(PyBulletConfig(cache_dir=cache, settle_steps=240))
    from gentlegrasp_mujoco import MuJoCoConfig
    from gentlegrasp_mujoco._backend import MuJoCoBackend

    return MuJoCoBackend(MuJoCoConfig(cache_dir=cache))


def pad_patch_k(item, *, side: float, z_tcp: float, x_c: float = 0.0, n: int = 200) -> float:
    """Mean k_of_score over the pad rectangle (x_c -+ 13.5 mm, z_tcp .. z_tcp + 65 mm) clipped
    to a box lying at the origin, on its face y = side * sy / 2: the stiffness the pad presses,
    by plain geometry on an n x n grid."""
    sx, sy, sz = item.shape.size
    x0, x1 = max(x_c - PAD_HALF_WIDTH, -sx / 2), min(x_c + PAD_HALF_WIDTH, sx / 2)
    X, Z = np.meshgrid(
        np.linspace(x0, x1, n),
        np.linspace(max(z_tcp, 0.0), min(z_tcp + PAD_HEIGHT, sz), n),
        indexing="ij",
    )
    P = np.column_stack([X.ravel(), np.full(X.size, side * sy / 2), Z.ravel()])
    return float(np.mean(k_of_score(item.stiffness_at(P))))
