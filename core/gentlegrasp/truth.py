"""What of the simulator's ground truth a stage is handed, and how an oracle is labelled.

A simulated capture carries the answer: ``Frame.stiffness_gt`` (the true stiffness map),
``Frame.segmentation`` (the true item pixels) and ``Frame.depth_ideal`` (the noise-free depth),
and some of ``Frame.meta`` (:data:`ANSWER_META`). The commands hand them only to a stage whose
factory declares ``needs_ground_truth = True`` (like ``needs_backend``; the core's
``ground_truth`` estimator does): such a stage is an *oracle*, and its rows and records say so.
Every other estimator gets the three fields as None and ``meta`` without those keys. A scorer
keeps ``segmentation`` only where the scoring protocol uses it: contact images from the
segmentation (the run's ``contact_source``, ``evaluate grasps --contact-source segmentation``,
the paper's §4.2, where every scorer sees the same item pixels) or one of the options that
declare it, :data:`SEGMENTATION_OPTIONS` (``contact_source: segmentation``, or ``targets:
segmentation`` of the clutter presets), set to ``'segmentation'``; never ``stiffness_gt``.
The core's metrics (eqs 13-14, the target item) still read the full frame.

``Frame.meta`` of the frames the commands make holds (what is withheld marked *):

* ``sr305`` sensor (``run``, ``demo``, ``evaluate grasps``): ``sensor``, ``seed`` * (the
  noise seed; ``evaluate grasps`` and the demo seed it with the scene's seed, which rebuilds
  the scene), ``capture``, ``noise``, ``noise_scale``, ``range_m``, ``backend``;
* ``files`` sensor (``run``, ``detect``): ``sensor``, ``capture``, ``frames``, ``depth_file``,
  ``depth_kind``, ``rgb_file`` (the user's own files: no answer);
* ``evaluate stiffness`` (a sample's ``meta.json`` and its folder): ``index``, ``seed`` * (the
  scene's seed), ``backend``, ``mode``, ``split``, ``intrinsics``, ``T_world_cam``, ``items`` *
  (each item's name and world pose), ``sample`` * (the sample folder, which holds
  ``stiffness.png`` and ``seg.png``).

See docs/plugins.md, "Ground truth".
"""

from __future__ import annotations

from typing import Any

from .errors import StageError
from .types import Frame

__all__ = [
    "ANSWER_META",
    "GROUND_TRUTH",
    "ORACLE",
    "SEGMENTATION_OPTIONS",
    "hidden_meta",
    "hidden_truth",
    "is_oracle",
    "needs_ground_truth",
    "oracle_label",
    "seen_truth",
    "withheld",
    "withheld_hint",
    "withhold_truth",
]

#: The fields of a :class:`~gentlegrasp.types.Frame` that carry the simulator's ground truth.
GROUND_TRUTH = ("stiffness_gt", "segmentation", "depth_ideal")
#: The keys of ``Frame.meta`` that carry the answer (the sample folder, the items and their
#: poses, the seed that rebuilds the scene): withheld from every stage that is not an oracle.
ANSWER_META = ("sample", "items", "seed")
#: The options through which a scorer declares that it scores on the segmentation: it is
#: handed ``Frame.segmentation`` where one of them is ``'segmentation'`` (the bundled FGE
#: scorers' ``contact_source`` and ``targets``).
SEGMENTATION_OPTIONS = ("contact_source", "targets")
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
    ``contact_source`` is ``'segmentation'`` or one of its :data:`SEGMENTATION_OPTIONS` is
    ``'segmentation'`` (another option of that value is no claim to it); else none."""
    if needs_ground_truth(factory, who):
        return GROUND_TRUTH
    opts = options or {}
    uses = contact_source == "segmentation" or any(
        opts.get(k) == "segmentation" for k in SEGMENTATION_OPTIONS
    )
    return _FAMILY_SEES.get(family, ()) if uses else ()


def hidden_truth(frame: Frame, sees: tuple[str, ...]) -> tuple[str, ...]:
    """The ground-truth fields ``frame`` carries that a stage seeing ``sees`` is not handed."""
    return tuple(k for k in GROUND_TRUTH if k not in sees and getattr(frame, k) is not None)


def hidden_meta(frame: Frame, sees: tuple[str, ...]) -> tuple[str, ...]:
    """The :data:`ANSWER_META` keys of ``frame.meta`` that a stage seeing ``sees`` is not
    handed: all it holds, unless the stage is an oracle (:func:`is_oracle`)."""
    return () if is_oracle(sees) else tuple(k for k in ANSWER_META if k in frame.meta)


def withhold_truth(frame: Frame, sees: tuple[str, ...]) -> Frame:
    """``frame`` as a stage seeing ``sees`` gets it: the other ground-truth fields None and,
    for a stage that is not an oracle, ``meta`` without the :data:`ANSWER_META` keys (a new
    dict; the frame itself when there is nothing to withhold)."""
    withheld: dict[str, Any] = dict.fromkeys(hidden_truth(frame, sees))
    keys = hidden_meta(frame, sees)
    if keys:
        withheld["meta"] = {k: v for k, v in frame.meta.items() if k not in keys}
    return frame.replace(**withheld) if withheld else frame


def withheld(frame: Frame, sees: tuple[str, ...]) -> tuple[str, ...]:
    """What :func:`withhold_truth` takes from ``frame`` for a stage seeing ``sees``, named for
    messages: ``Frame.FIELD`` and ``Frame.meta['KEY']``."""
    fields = tuple(f"Frame.{k}" for k in hidden_truth(frame, sees))
    return fields + tuple(f"Frame.meta[{k!r}]" for k in hidden_meta(frame, sees))


def withheld_hint(names: tuple[str, ...], exc: BaseException) -> str | None:
    """Why ``exc``, raised by a stage that was not handed ``names`` (:func:`withheld`), may
    have happened: a None field used (an ``AttributeError`` / ``TypeError`` about
    ``NoneType``) or a withheld ``meta`` key looked up (a ``KeyError``); None otherwise."""
    why = "the ground truth goes only to a stage whose factory says needs_ground_truth = True"
    fields = [n for n in names if not n.startswith("Frame.meta[")]
    if fields and isinstance(exc, AttributeError | TypeError) and "NoneType" in str(exc):
        listed = f"{', '.join(fields[:-1])} and {fields[-1]}" if fields[1:] else fields[0]
        return f"{listed} None: {why}, an oracle; docs/plugins.md"
    if isinstance(exc, KeyError) and exc.args and f"Frame.meta[{exc.args[0]!r}]" in names:
        return f"Frame.meta[{exc.args[0]!r}] withheld: {why}, an oracle; docs/plugins.md"
    return None


def is_oracle(sees: tuple[str, ...]) -> bool:
    """Whether a stage handed the fields ``sees`` (:func:`seen_truth`) is an oracle: it is
    handed the true stiffness."""
    return "stiffness_gt" in sees


def oracle_label(label: str, oracle: bool) -> str:
    """``label`` as tables show it: with :data:`ORACLE` for a stage handed the ground truth."""
    return f"{label}{ORACLE}" if oracle else label
