"""Entry point of gentlegrasp_mujoco: registers the ``mujoco`` backend."""

from __future__ import annotations

from gentlegrasp.hookspecs import hookimpl

from ._config import MuJoCoConfig


def _make_backend(config: MuJoCoConfig):
    """UR5 + 2F-140 + SR305 world in MuJoCo (headless offscreen OpenGL), locally compliant items."""
    from ._backend import MuJoCoBackend

    return MuJoCoBackend(config)


@hookimpl
def register_backends(register) -> None:
    register(
        "mujoco",
        _make_backend,
        config=MuJoCoConfig,
        description=_make_backend.__doc__.splitlines()[0],
    )
