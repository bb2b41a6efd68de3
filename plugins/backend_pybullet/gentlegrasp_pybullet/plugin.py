"""Entry point of gentlegrasp_pybullet: registers the ``pybullet`` backend."""

from __future__ import annotations

from gentlegrasp.hookspecs import hookimpl
from gentlegrasp.types import GripperSpec

from ._config import PyBulletConfig


def _make_backend(config: PyBulletConfig):
    """UR5 + 2F-140 + SR305 world in PyBullet (headless TinyRenderer), locally compliant items."""
    from ._backend import PyBulletBackend

    return PyBulletBackend(config)


#: The gripper the backend executes with (``PyBulletBackend.gripper``, tested equal), declared so
#: that ``gentlegrasp validate`` checks a config's gripper against it without building the
#: backend (review 27 D2: building a ``gui: true`` backend opened a window).
_make_backend.gripper = GripperSpec()  # type: ignore[attr-defined]


@hookimpl
def register_backends(register) -> None:
    register(
        "pybullet",
        _make_backend,
        config=PyBulletConfig,
        description=_make_backend.__doc__.splitlines()[0],
    )
