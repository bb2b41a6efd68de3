"""Headless OpenGL for MuJoCo's renderer.

MuJoCo picks its OpenGL platform from ``MUJOCO_GL`` when ``mujoco`` is first imported, and
PyOpenGL picks its own from ``PYOPENGL_PLATFORM`` when ``OpenGL`` is first imported. This module
is imported before ``mujoco`` by the backend and sets ``MUJOCO_GL=egl`` unless the user chose
another platform. EGL works headless on a GPU and on Mesa's llvmpipe (CPU), OSMesa is pure
software (Debian's ``libosmesa6``; ``libegl1`` for EGL; both installed by ``scripts/setup.sh``).

The backend creates its context from the platform's own module (``mujoco.egl``,
``mujoco.osmesa``, ``mujoco.glfw``), so it works even when something imported ``mujoco`` earlier
without ``MUJOCO_GL``.
"""

from __future__ import annotations

import os
from typing import Any

DEFAULT_GL = "egl"
PLATFORMS = ("egl", "osmesa", "glfw")

os.environ.setdefault("MUJOCO_GL", DEFAULT_GL)


def resolve_platform(choice: str = "auto") -> str:
    """The OpenGL platform to use: ``choice``, or for ``"auto"`` ``$MUJOCO_GL`` (default egl)."""
    if choice != "auto":
        if choice not in PLATFORMS:
            raise ValueError(f"gl: expected one of auto, {', '.join(PLATFORMS)}; got {choice!r}")
        return choice
    env = os.environ.get("MUJOCO_GL", "").strip().lower()
    return env if env in PLATFORMS else DEFAULT_GL


def make_context(platform: str, width: int, height: int) -> Any:
    """A MuJoCo ``GLContext`` of ``platform``, made current. Raises ``ValueError`` with a hint."""
    pyopengl = os.environ.get("PYOPENGL_PLATFORM", "").strip().lower()
    if platform in ("egl", "osmesa") and pyopengl and pyopengl != platform:
        raise ValueError(
            f"backend 'mujoco': cannot use OpenGL platform {platform!r}: PyOpenGL was already set "
            f"up for {pyopengl!r} in this process (PYOPENGL_PLATFORM). Use gl: {pyopengl!r}, or "
            "set MUJOCO_GL before starting Python."
        )
    try:
        if platform == "egl":
            from mujoco.egl import GLContext
        elif platform == "osmesa":
            from mujoco.osmesa import GLContext
        else:
            from mujoco.glfw import GLContext
        ctx = GLContext(int(width), int(height))
        ctx.make_current()
    except Exception as e:  # noqa: BLE001 - any driver failure becomes one clear message
        other = "osmesa" if platform != "osmesa" else "egl"
        raise ValueError(
            f"backend 'mujoco': cannot create an OpenGL context with {platform!r} ({e}). "
            f"Headless machines need Debian's libegl1 (egl) or libosmesa6 (osmesa); try "
            f"MUJOCO_GL={other} (set before Python starts)."
        ) from None
    return ctx
