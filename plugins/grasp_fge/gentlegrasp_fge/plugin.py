"""Entry point of gentlegrasp_fge: registers the ``fge`` / ``stiffness_fge`` /
``stiffness_stability`` scorers and the
``gentlegrasp detect`` command. Heavy modules (cv2, the engine) load only when used."""

from __future__ import annotations

from typing import Any

from gentlegrasp.hookspecs import hookimpl

from ._options import FGEOptions, StiffnessFGEOptions, StiffnessStabilityOptions


def _make_fge(options: FGEOptions):
    """Fast Graspability Evaluation (Domae et al.), stiffness-blind (paper §3.2.1)."""
    from ._scorer import FGEScorer

    return FGEScorer(options)


def _make_stiffness_fge(options: StiffnessFGEOptions):
    """Stiffness-weighted FGE (paper §3.2.2, eqs 6-10): grasps the hard part of an item."""
    from ._scorer import StiffnessFGEScorer

    return StiffnessFGEScorer(options)


def _make_stiffness_stability(options: StiffnessStabilityOptions):
    """FGE's candidates ranked by expected outcome: stiff pads, small predicted deformation, stable contacts."""
    from ._stability import StiffnessStabilityScorer

    return StiffnessStabilityScorer(options)


# read by `gentlegrasp validate`: a config with these scorers and no estimator is refused
_make_stiffness_fge.needs_stiffness = True  # type: ignore[attr-defined]
_make_stiffness_stability.needs_stiffness = True  # type: ignore[attr-defined]


def _frame_problem(options: FGEOptions, width: int, height: int) -> str | None:
    """What the options cannot score on a ``width`` x ``height`` frame (explicit heights over
    the pixel-level budget), None when nothing is known to fail: `evaluate grasps` checks it
    before any scene, as bad input naming the scorer's YAML file."""
    from ._scorer import frame_problem

    return frame_problem(options, width, height)


# read by `gentlegrasp evaluate grasps`: `mode` and `contact_source` follow the run unless set;
# `frame_problem` is checked for the run's --size before any scene
for _make in (_make_fge, _make_stiffness_fge, _make_stiffness_stability):
    _make.run_options = ("mode", "contact_source")  # type: ignore[attr-defined]
    _make.frame_problem = _frame_problem  # type: ignore[attr-defined]


@hookimpl
def register_grasp_scorers(register) -> None:
    register("fge", _make_fge, config=FGEOptions, description=_make_fge.__doc__)
    register(
        "stiffness_fge",
        _make_stiffness_fge,
        config=StiffnessFGEOptions,
        description=_make_stiffness_fge.__doc__,
    )
    register(
        "stiffness_stability",
        _make_stiffness_stability,
        config=StiffnessStabilityOptions,
        description=_make_stiffness_stability.__doc__,
    )


@hookimpl
def register_commands(cli: Any) -> None:
    from ._detect import detect_command

    cli.add_command(detect_command, name="detect")
