"""The gentlegrasp plugin hooks.

A plugin is a module (or object) with functions decorated by :data:`gentlegrasp.hookimpl` whose
names match the hooks below. A distribution makes its plugin known through the ``gentlegrasp``
entry-point group::

    [project.entry-points.gentlegrasp]
    myplugin = "my_package.plugin"

Each ``register_*`` hook receives a ``register`` callback::

    register(name: str, factory: Callable[..., T], config: type[pydantic.BaseModel] | None = None,
             description: str = "")

``factory`` is called with the validated config model (or with nothing when ``config`` is None)
and returns an object that satisfies the family's Protocol in :mod:`gentlegrasp.protocols`.
Unknown option keys are refused (as ``extra="forbid"`` does) also for a plain
``pydantic.BaseModel``, unless the model sets ``extra="allow"``.
``description`` (default: the first line of the factory's docstring) is shown by
``gentlegrasp plugins``. Give the config model's fields bounds so ``gentlegrasp validate`` can
reject a bad value before anything runs.

Names are global per family. When two plugins register the same name neither wins: the name is
a conflict, and a config that uses it fails (in ``validate`` and ``run``) with an error naming
both plugins and their distributions. The scorer preset names ``eq8``, ``rerank`` and
``stability`` are reserved: registering one is reported as a conflict and refused. A ``@hookimpl`` function whose name is not one of the hooks
below is never called; ``gentlegrasp plugins`` shows it as a warning.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pluggy

PROJECT = "gentlegrasp"

hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)

Register = Callable[..., None]


@hookspec
def register_sensors(register: Register) -> None:
    """Register sensor factories.

    A sensor turns a backend's ideal render into what a real camera would deliver (noise, missing
    pixels, its own intrinsics). The built object must satisfy :class:`gentlegrasp.protocols.Sensor`:
    an attribute ``intrinsics`` (:class:`~gentlegrasp.types.CameraIntrinsics`) and
    ``capture(backend, T_world_cam=None) -> Frame`` (``T_world_cam`` defaults to
    ``backend.observation_pose()``; ``backend`` is None in a perception-only pipeline, for a
    sensor whose factory sets ``needs_backend = False``).

    Example::

        @hookimpl
        def register_sensors(register):
            register("sr305", SR305Sensor, config=SR305Config)
    """


@hookspec
def register_stiffness_estimators(register: Register) -> None:
    """Register stiffness estimator factories.

    An estimator maps a :class:`~gentlegrasp.types.Frame` to a
    :class:`~gentlegrasp.types.StiffnessMap` of the same H x W with values in [0, 1] (paper
    §3.1, ``S_pre``). The built object must satisfy
    :class:`gentlegrasp.protocols.StiffnessEstimator`: ``estimate(frame) -> StiffnessMap``.
    """


@hookspec
def register_grasp_scorers(register: Register) -> None:
    """Register grasp scorer factories.

    A scorer ranks 4-DoF grasps in a frame, optionally weighted by a stiffness map (paper §3.2).
    The built object must satisfy :class:`gentlegrasp.protocols.GraspScorer`:
    ``score(frame, stiffness, gripper) -> list[GraspCandidate]``, best first; an empty list when
    no grasp is possible (never an exception for an empty scene).
    """


@hookspec
def register_backends(register: Register) -> None:
    """Register robot backend factories (simulators or real robots).

    A backend owns the world: ``reset(scene)`` builds it, ``render(intrinsics, T_world_cam)``
    returns an ideal :class:`~gentlegrasp.types.RenderOutput`, ``observation_pose()`` gives the
    wrist camera pose for looking at the workspace, ``execute(grasp, force=...)`` closes the
    gripper at a constant force and returns a :class:`~gentlegrasp.types.GraspOutcome`, and
    ``close()`` frees it. See :class:`gentlegrasp.protocols.Backend`. Simulator handles never
    leave the backend.
    """


@hookspec
def register_items(register: Register) -> None:
    """Register item sets: catalog items a plugin contributes (family ``item_sets``).

    ``factory()`` (no config) returns a catalog file path (``gentlegrasp.items/1`` YAML, see
    docs/catalog.md), a list of such paths, or a list of
    :class:`gentlegrasp.world.catalog.Item` objects. The items join the shipped ones: ``scene.items``,
    ``generate --items`` and the random draws of their split accept them, and
    ``gentlegrasp items`` lists them with the plugin as their source. Item names are global: a
    name defined twice is an error naming both sources.

    Example::

        @hookimpl
        def register_items(register):
            register("kitchen", lambda: [Path(__file__).parent / "kitchen.yaml"])
    """


@hookspec
def register_commands(cli: Any) -> None:
    """Add sub-commands to the ``gentlegrasp`` command line.

    ``cli`` is the root :class:`click.Group`; add commands with ``@cli.command()`` or
    ``cli.add_command(...)``. A command that fails for a user error should raise
    :class:`gentlegrasp.errors.UserError` (or ``click.UsageError``): it is printed without a
    traceback and the process exits with status 2.
    """
