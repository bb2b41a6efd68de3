"""PyBullet backend for gentlegrasp: the simulator-neutral world (:mod:`gentlegrasp.world`) in
PyBullet, with local compliance of the items' surfaces.

``PyBulletBackend`` is imported lazily so that loading the plugin does not import PyBullet.
"""

from __future__ import annotations

from typing import Any

from ._config import PyBulletConfig

__all__ = ["PyBulletBackend", "PyBulletConfig"]


def __getattr__(name: str) -> Any:
    if name == "PyBulletBackend":
        from ._backend import PyBulletBackend

        return PyBulletBackend
    raise AttributeError(name)
