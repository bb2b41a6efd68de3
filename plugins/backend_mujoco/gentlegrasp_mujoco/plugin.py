"""Entry point of gentlegrasp_mujoco: registers the ``mujoco`` backend."""

from __future__ import annotations

from gentlegrasp.hookspecs import hookimpl
from gentlegrasp.types import GripperSpec

from ._config import MuJoCoConfig


def _make_backend(config: MuJoCoConfig):
    """UR5 + 2F-140 + SR305 world in MuJoCo (headless offscreen OpenGL), locally compliant items."""
    from ._backend import MuJoCoBackend

    return MuJoCoBackend(config)


#: The gripper the backend executes with (``MuJoCoBackend.gripper``, tested equal), declared so
#: that ``gentlegrasp validate`` checks a config's gripper against it without building the
#: backend (review 27 D2: building a ``gui: true`` backend opened a window).
_make_backend.gripper = GripperSpec()  # type: ignore[attr-defined]


@hookimpl
def register_backends(register) -> None:
    register(
        "mujoco",
        _make_backend,
        config=MuJoCoConfig,
        description=_make_backend.__doc__.splitlines()[0],
    )
