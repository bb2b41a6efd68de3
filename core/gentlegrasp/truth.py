"""What of the simulator's ground truth a stage is handed, and how an oracle is labelled.

A simulated capture carries the answer: ``Frame.stiffness_gt`` (the true stiffness map) and
``Frame.segmentation`` (the true item pixels). The commands hand them only to a stage whose
factory declares ``needs_ground_truth = True`` (like ``needs_backend``; the core's
``ground_truth`` estimator does): such a stage is an *oracle*, and its rows and records say so.
Every other estimator gets both as None. A scorer keeps ``segmentation`` only where the scoring
protocol uses it: contact images from the segmentation (``evaluate grasps --contact-source
segmentation``, the paper's §4.2, where every scorer sees the same item pixels) or an option of
its own set to ``'segmentation'`` (``targets: segmentation`` of the clutter presets); never
``stiffness_gt``. The core's metrics (eqs 13-14, the target item) still read the full frame.
See docs/plugins.md, "Ground truth".
"""

from __future__ import annotations

from typing import Any

from .errors import StageError
from .types import Frame

__all__ = [
    "GROUND_TRUTH",
    "ORACLE",
    "hidden_truth",
    "is_oracle",
    "needs_ground_truth",
    "oracle_label",
    "seen_truth",
    "withhold_truth",
]

#: The fields of a :class:`~gentlegrasp.types.Frame` that carry the simulator's ground truth.
GROUND_TRUTH = ("stiffness_gt", "segmentation")
#: What tables add to the label of a stage that was handed the ground truth.
ORACLE = " (oracle)"
_FAMILY_SEES = {"grasp_scorers": ("segmentation",)}  # what a protocol may hand, per family


def needs_ground_truth(factory: Any, who: str) -> bool:
    """The factory's ``needs_ground_truth`` attribute (absent: False). Anything but a bool is
    refused as the plugin's bug (exit status 1), as a bad ``run_options`` is; ``who`` names
    the stage."""
    value = getattr(factory, "needs_ground_truth", False)
    if isinstance(value, bool):
        return value
    raise StageError(
        f"{who}: its factory's needs_ground_truth = {value!r} is not True or False "
        "(docs/plugins.md, 'Ground truth')"[:400],
        exit_code=1,
    )


def seen_truth(
    factory: Any,
    who: str,
    family: str,
    options: dict[str, Any] | None = None,
    *,
    contact_source: str | None = None,
) -> tuple[str, ...]:
    """The :data:`GROUND_TRUTH` fields that the stage built by ``factory`` (plugin family
    ``family``, with ``options``) is handed: all of them for an oracle
    (:func:`needs_ground_truth`); for a scorer ``segmentation`` where the run's
    ``contact_source`` is ``'segmentation'`` or one of its options is set to
    ``'segmentation'``; else none."""
    if needs_ground_truth(factory, who):
        return GROUND_TRUTH
    uses = contact_source == "segmentation" or "segmentation" in (options or {}).values()
    return _FAMILY_SEES.get(family, ()) if uses else ()


def hidden_truth(frame: Frame, sees: tuple[str, ...]) -> tuple[str, ...]:
    """The ground-truth fields ``frame`` carries that a stage seeing ``sees`` is not handed."""
    return tuple(k for k in GROUND_TRUTH if k not in sees and getattr(frame, k) is not None)


def withhold_truth(frame: Frame, sees: tuple[str, ...]) -> Frame:
    """``frame`` as a stage seeing ``sees`` gets it: the other ground-truth fields None (the
    frame itself when there is nothing to withhold)."""
    hidden = hidden_truth(frame, sees)
    return frame.replace(**dict.fromkeys(hidden)) if hidden else frame


def is_oracle(sees: tuple[str, ...]) -> bool:
    """Whether a stage handed the fields ``sees`` (:func:`seen_truth`) is an oracle: it is
    handed the true stiffness."""
    return "stiffness_gt" in sees


def oracle_label(label: str, oracle: bool) -> str:
    """``label`` as tables show it: with :data:`ORACLE` for a stage handed the ground truth."""
    return f"{label}{ORACLE}" if oracle else label
