"""MuJoCo backend for gentlegrasp: the simulator-neutral world (:mod:`gentlegrasp.world`) in
MuJoCo, with local compliance of the items' surfaces and headless offscreen rendering.

``MuJoCoBackend`` is imported lazily so that loading the plugin does not import MuJoCo (which
also sets ``MUJOCO_GL``, see :mod:`gentlegrasp_mujoco._gl`).
"""

from __future__ import annotations

from typing import Any

from ._config import MuJoCoConfig

__all__ = ["MuJoCoBackend", "MuJoCoConfig"]


def __getattr__(name: str) -> Any:
    if name == "MuJoCoBackend":
        from ._backend import MuJoCoBackend

        return MuJoCoBackend
    raise AttributeError(name)
