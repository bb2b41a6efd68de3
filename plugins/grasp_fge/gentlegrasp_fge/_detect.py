"""``gentlegrasp detect``: grasps from a depth image file, no simulator needed.

Every input is checked before the heavy work and a bad one raises :class:`UserError` naming the
option, file and what is allowed (the files are read by :mod:`gentlegrasp.depthio`, shared
with the ``files`` sensor): image sizes come from the file header before decoding (at most
:data:`MAX_PIXELS` pixels), the ``--intrinsics`` JSON is schema-checked (integer sizes, finite
positive focal lengths), float options must be finite, and ``--out`` must be a writable folder.
``--estimator NAME`` builds a registered stiffness estimator through the core registry (this
plugin imports no other plugin) and runs it on the image, with its own preprocessing;
``--scorer NAME`` takes any registered grasp scorer the same way (one that needs a simulator
or its segmentation image is refused, saying so), or a scorer preset (``eq8``, ``rerank``,
``stability``), expanded as ``evaluate grasps`` does.
Nothing is written unless the run succeeds: every output file goes to a temporary file first and
all are renamed into place together (``candidates.json`` last; see
:func:`gentlegrasp.io.atomic_write_files`).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import click

from gentlegrasp.depthio import (  # re-exported for callers of this module
    MAX_INTRINSICS_BYTES,
    MAX_PIXELS,
    MAX_PX_PER_M,
    file_stat,
    read_depth,
    read_grey_png,
    read_intrinsics,
    read_png_header,
    read_rgb,
)
from gentlegrasp.errors import UserError
from gentlegrasp.io import out_lock, output_folder

__all__ = ["MAX_PIXELS", "MAX_INTRINSICS_BYTES", "detect_command", "read_png_header", "run_detect"]

#: The file that marks a folder as an earlier `detect` output (replaced as a whole).
DETECT_MARKERS = ("candidates.json",)
#: Everything `detect` writes into OUT: a rerun replaces OUT only when it holds nothing else.
DETECT_OWNS = ("candidates.json", "grasps.png", "stiffness.png", "stiffness.npy")


class PositiveFinite(click.ParamType):
    """A float option that must be finite and > 0 (click's FloatRange lets nan and inf pass)."""

    name = "positive number"

    def __init__(self, max: float = math.inf) -> None:
        self.max = max

    def convert(
        self, value: Any, param: click.Parameter | None, ctx: click.Context | None
    ) -> float:
        if isinstance(value, float) and math.isfinite(value) and 0 < value <= self.max:
            return value
        try:
            x = float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number; expected a positive finite number", param, ctx)
        if not (math.isfinite(x) and x > 0):
            self.fail(f"{value!r} is not allowed; expected a positive finite number", param, ctx)
        if x > self.max:
            self.fail(f"{value!r} is not allowed; expected at most {self.max:g}", param, ctx)
        return x


class _OutPath(click.Path):
    """click.Path refusing an empty value (``--out ""`` would mean the current folder)."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        if isinstance(value, str) and not value.strip():
            self.fail("empty path; expected an output folder (new or existing)", param, ctx)
        return super().convert(value, param, ctx)


def _intrinsics(path: Path | None, px_per_m: float | None, shape, depth):
    import numpy as np

    from gentlegrasp.types import CameraIntrinsics

    H, W = shape
    if path is not None and px_per_m is not None:
        raise UserError("give either --intrinsics FILE or --px-per-m N, not both")
    if path is None and px_per_m is None:
        raise UserError(
            "the image scale is unknown: give --intrinsics FILE (JSON {width,height,fx,fy,cx,cy}) or --px-per-m N"
        )
    if path is not None:
        K = read_intrinsics(Path(path))
        if (K.height, K.width) != (H, W):
            raise UserError(
                f"--intrinsics {path}: intrinsics are for {K.width}x{K.height} but the depth image is {W}x{H}"
            )
        return K
    z = float(np.nanmedian(depth))
    f = px_per_m * z
    if not (math.isfinite(f) and f > 0):
        raise UserError(f"--px-per-m {px_per_m}: focal length {f} px at depth {z} m is not usable")
    return CameraIntrinsics(W, H, f, f, (W - 1) / 2.0, (H - 1) / 2.0)


#: image scale (px / m) of ``--gripper-px`` without --intrinsics / --px-per-m: 1 px = 1 mm
NOMINAL_PX_PER_M = 1000.0
_METRE_GRIPPER_KEYS = ("max_opening", "min_opening", "finger_width", "finger_thickness")


def _int_list(value: Any, n: int, option: str, what: str) -> tuple[int, ...]:
    """``value`` ("a,b,c" or a sequence) as ``n`` whole numbers, else a UserError naming
    ``option`` and what is allowed."""
    parts = value.split(",") if isinstance(value, str) else list(value)
    try:
        nums = []
        for p in parts:
            if isinstance(p, bool):
                raise ValueError
            if isinstance(p, str):
                p = p.strip()
                if not p.lstrip("-").isdigit():
                    raise ValueError
            elif not float(p).is_integer():
                raise ValueError
            nums.append(int(p))
    except (TypeError, ValueError):
        raise UserError(f"{option} {_shown(value)}: expected {what}") from None
    if len(nums) != n:
        raise UserError(f"{option} {_shown(value)}: expected {what}")
    return tuple(nums)


def parse_gripper_px(value: Any) -> tuple[int, int, int]:
    """``--gripper-px open_w,finger_w,finger_h``: opening, finger width (across the closing
    direction) and finger thickness (along it), whole pixels >= 1."""
    what = (
        "three whole numbers of pixels >= 1: opening,finger_width,finger_thickness (e.g. 59,11,4)"
    )
    nums = _int_list(value, 3, "--gripper-px", what)
    if min(nums) < 1:
        raise UserError(f"--gripper-px {_shown(value)}: expected {what}")
    return nums  # type: ignore[return-value]


def _shown(value: Any, text: Callable[[Any], str] = repr) -> str:
    """``value`` as an error line shows it: ``text(value)`` (its repr), cut to 60 characters
    and its length when longer than 80 (:func:`gentlegrasp.validation.shorten`)."""
    from gentlegrasp.validation import shorten

    return shorten(text(value))


def _at_heights(heights_m: Sequence[float]) -> str:
    """``at fingertip height(s) A, B mm above the support`` for up to 8 heights (to 0.001 mm, so
    distinct heights read distinct), ``at N fingertip heights, A-B mm above the support`` for
    more (review 18 D5: 5000 heights made a 34 KB line of '350, 350, ...')."""

    def mm(h: float) -> str:
        return f"{h * 1000:.3f}".rstrip("0").rstrip(".")

    if len(heights_m) <= 8:
        return f"at fingertip height(s) {', '.join(mm(h) for h in heights_m)} mm above the support"
    low, high = mm(min(heights_m)), mm(max(heights_m))
    return f"at {len(heights_m)} fingertip heights, {low}-{high} mm above the support"


def parse_heights(value: Any) -> list[float]:
    """``--heights``: fingertip heights above the support in millimetres, e.g. ``10,20,30``;
    returns metres."""
    what = "one or more distinct positive millimetres above the support, e.g. 10,20,30"
    shown = _shown(value)
    parts = value.split(",") if isinstance(value, str) else list(value)
    try:
        mm = [float(p) for p in parts]
    except (TypeError, ValueError):
        raise UserError(f"--heights {shown}: expected {what}") from None
    if not mm or len(set(mm)) != len(mm):
        raise UserError(f"--heights {shown}: got {len(mm)} values; expected {what}")
    if not all(math.isfinite(h) and 0 < h <= 10000 for h in mm):
        raise UserError(f"--heights {shown}: expected {what} (at most 10000 mm)")
    return [h / 1000.0 for h in mm]


def check_region(
    roi: Any,
    margin: int,
    shape: tuple[int, int],
    *,
    roi_name: str = "--roi",
    margin_name: str = "--margin",
) -> tuple[int, int, int, int] | None:
    """``--roi x0,y0,x1,y1`` (pixels, end exclusive) and ``--margin PX`` against the image size;
    returns the roi or None. ``*_name``: how the error names the options."""
    H, W = shape
    if isinstance(margin, bool) or not isinstance(margin, int) or margin < 0:
        raise UserError(f"{margin_name} {margin!r}: expected a whole number of pixels >= 0")
    box = None
    if roi is not None:
        what = (
            f"x0,y0,x1,y1 with 0 <= x0 < x1 <= {W} and 0 <= y0 < y1 <= {H} (pixels, end exclusive)"
        )
        box = _int_list(roi, 4, roi_name, what)
        x0, y0, x1, y1 = box
        if not (0 <= x0 < x1 <= W and 0 <= y0 < y1 <= H):
            raise UserError(f"{roi_name} {_shown(roi)}: expected {what} for this {W}x{H} image")
    x0, y0, x1, y1 = box if box is not None else (0, 0, W, H)
    if max(y0, margin) >= min(y1, H - margin) or max(x0, margin) >= min(x1, W - margin):
        where = "" if box is None else f" inside {roi_name} {roi}"
        raise UserError(
            f"{margin_name} {margin}: leaves no grasp centre in the {W}x{H} image{where} "
            f"(at most {(min(H, W) - 1) // 2} px)"
        )
    return box  # type: ignore[return-value]


def _check_out(out: Path, inputs: list[Path | None]) -> None:
    """``--out`` must be a folder or a path whose nearest existing parent is one, and be
    replaceable as :func:`gentlegrasp.io.output_folder` replaces it: its parent writable (the
    new output is built next to it), an existing OUT an earlier `detect` output holding
    nothing else, none of ``inputs`` inside it (the same check as `run`,
    :func:`gentlegrasp.pipeline.check_out_dir`). Creates nothing."""
    from gentlegrasp.pipeline import check_out_dir

    p = out
    while not p.exists() and not p.is_symlink():
        if p.parent == p:
            break
        p = p.parent
    if p.is_symlink() and not p.exists():
        raise UserError(f"--out {out}: {p} is a broken symbolic link; expected a folder")
    if not p.is_dir():
        what = "is a file" if p == out else f"is inside {p}, which is a file"
        raise UserError(f"--out {out}: {what}; expected a folder (new or existing)")
    check_out_dir(out, replaces=DETECT_MARKERS, owns=DETECT_OWNS, inputs=inputs)


#: the forms ``--config`` takes, for the errors that refuse one
CONFIG_FORMS = (
    "--config takes scorer options (KEY: VALUE), a scorer file {type: NAME, ...options} as "
    "`evaluate grasps --scorer` reads it, or a pipeline config's scorer: section, each with an "
    "optional gripper: section"
)


def _load_config(path: Path | None) -> tuple[dict[str, Any], dict[str, Any], str, str | None]:
    """``--config``'s scorer options, ``gripper:`` section, where in the file the options are
    (``"FILE: scorer."`` for a pipeline config's section, ``"FILE: "`` for a flat file of
    options or a ``{type: NAME, ...options}`` file, ``""`` without a file: error messages name
    ``WHERE + key``) and the scorer the file names (its ``type`` or ``scorer.type``; None: no
    type). :func:`_config_scorer` checks that name against ``--scorer``."""
    if path is None:
        return {}, {}, "", None
    from gentlegrasp.config import load_yaml

    data = load_yaml(path) or {}
    if not isinstance(data, dict):
        raise UserError(
            f"{path}: expected a mapping of scorer options, got {type(data).__name__}; "
            f"{CONFIG_FORMS}"
        )
    data = dict(data)
    gripper = data.pop("gripper", None) or {}
    where = f"{path}: "
    if "scorer" in data and isinstance(data["scorer"], dict):  # a pipeline config
        data, where = dict(data["scorer"]), f"{path}: scorer."
    typ = data.pop("type", None)
    if typ is not None and not isinstance(typ, str):
        raise UserError(
            f"{where}type: expected the name of a grasp scorer, got {typ!r}; {CONFIG_FORMS}"
        )
    return data, gripper, where, typ


def _config_scorer(typ: str | None, scorer: str, registered: str, at: str) -> None:
    """A ``--config`` file's ``type`` (``typ``, found at ``at + "type"``) must be ``--scorer``
    or, for a preset, the registered scorer it expands to (``registered``: ``--scorer rerank``
    takes ``type: stiffness_fge``)."""
    allowed = list(dict.fromkeys([scorer, registered]))
    if typ is not None and typ not in allowed:
        want = " or ".join(map(repr, allowed))
        raise UserError(
            f"{at}type is {typ!r} but --scorer is {scorer!r}: expected {want} (without "
            f"--scorer the file's type chooses the scorer); {CONFIG_FORMS}"
        )


#: detect's options that set a scorer option: option key -> command-line option
_CLI_OPTIONS = {
    "top_k": "--top-k",
    "heights": "--heights",
    "roi": "--roi",
    "margin": "--margin",
    "threads": "--threads",
    "px_per_m": "--px-per-m",
}


def _scorer_preset(name: str) -> dict[str, Any]:
    """``--scorer PRESET`` (``fge``, ``eq8``, ``rerank``, ``stability``; see
    :data:`gentlegrasp.presets.SCORER_PRESETS`) -> the preset's stage ``{type, ...options}``, as
    ``evaluate grasps``, ``demo``, ``validate`` and ``run`` expand it (one grasp, contacts from
    the depth: detect has no segmentation); ``{}`` for any other name."""
    from gentlegrasp.evaluation import SCORER_PRESETS, scorer_preset

    if name not in SCORER_PRESETS:
        return {}
    return scorer_preset(name, mode="single", contact_source="depth")


def _scorer_entry(name: Any, where: str = "--scorer") -> Any:
    """The registration of ``--scorer NAME`` (any registered grasp scorer; ``where``: the
    option or file key that names it); UserError for an unknown name (listing the registered
    ones and the presets) or one that cannot run on a depth image."""
    from gentlegrasp.plugins import get_registry

    entry = get_registry().get("grasp_scorers", name, where=where)  # unknown: names the presets
    if getattr(entry.factory, "needs_backend", False):
        raise UserError(
            f"{where} {name if where == '--scorer' else repr(name)}: needs a simulator backend and cannot run on a depth image file; "
            "use it in a pipeline (`gentlegrasp run`), or pick another scorer "
            "(`gentlegrasp plugins` lists them)"
        )
    return entry


def _check_cli_options(entry: Any, cli: dict[str, Any], shown: dict[str, Any]) -> None:
    """Each scorer option set by a detect option (``cli``: key -> value; ``shown``: key -> the
    value as the user gave it), checked alone against the scorer's options so the error names
    the command-line option and the scorer's real range."""
    from pydantic import ValidationError

    from gentlegrasp.validation import short_repr

    model = entry.config
    for key, value in cli.items():
        opt = _CLI_OPTIONS[key]
        if model is None or key not in model.model_fields:
            has = ", ".join(model.model_fields) if model is not None else "none"
            raise UserError(
                f"{opt}: scorer {entry.name!r} has no option {key!r} (its options: {has})"
            )
        try:
            model.model_validate({key: value})
        except ValidationError as e:
            errs = [x for x in e.errors() if tuple(x.get("loc", ()))[:1] == (key,)]
            if errs:
                msg = str(errs[0].get("msg", "invalid value")).removeprefix("Value error, ")
                raise UserError(
                    f"{opt} {short_repr(shown.get(key, value))}: {msg} (scorer {entry.name!r}, "
                    f"option {key})"
                ) from None


def _check_depth_only(options: Any, at: str, scorer: str) -> None:
    """Scorer options that need the simulator's segmentation image (detect has none); ``at``
    the options' place, named before each key (``FILE: scorer.``, ``FILE: ``, ``options.``)."""
    if options is None:
        return
    for key, value in options.model_dump().items():
        if value == "segmentation":
            raise UserError(
                f"{at}{key}: 'segmentation' needs the simulator's segmentation image; "
                f"detect has only the depth image (set {key}: depth / all, or run scorer "
                f"{scorer!r} in a simulator pipeline)"
            )


def _check_scale(options: Any, source: str | None) -> None:
    """The image scale against the FGE graspability Gaussian: ``gaussian_sigma`` metres at
    ``px_per_m`` must be at most the engine's :data:`MAX_SIGMA_PX` pixels. ``source`` names
    where the scale came from (None: from the intrinsics, checked by the scorer)."""
    from ._templates import MAX_SIGMA_PX

    gs = getattr(options, "gaussian_sigma", None)
    scale = getattr(options, "px_per_m", None)
    if source is None or not gs or not scale or gs * scale <= MAX_SIGMA_PX:
        return
    raise UserError(
        f"{source} {scale:g}: too large for the graspability Gaussian (gaussian_sigma {gs:g} m "
        f"is {gs * scale:.4g} px at this scale, the engine takes at most {MAX_SIGMA_PX:g} px); "
        f"give at most {MAX_SIGMA_PX / gs:g} px/m, or a smaller gaussian_sigma in --config"
    )


def _scale_error(
    excess: tuple[float, float],
    frame: Any,
    gripper: Any,
    options: Any,
    *,
    depth: Path,
    intrinsics: Path | None,
    gripper_px: Any,
    heights: Any,
    where: str,
) -> str:
    """The one line for an FGE scorer's image scale that is too fine for ``gaussian_sigma``
    (:meth:`FGEScorer.scale_excess` gave ``(fingertip depth, px/m)``), naming what set the
    scale: ``--gripper-px`` (its scale from ``--intrinsics`` and the median depth, or the
    nominal 1 px = 1 mm); else the focal length of ``--intrinsics`` over the grasp level's
    depth, which ``--heights`` or ``tip_depth`` fix or the depth image's nearest pixels set
    (then the too-near pixels are counted and the nearest named). A fixed ``--px-per-m`` /
    ``px_per_m`` was checked before (:func:`_check_scale`)."""
    import numpy as np

    from ._templates import MAX_SIGMA_PX

    tip, ppm = excess
    gs = options.gaussian_sigma
    too = f"gaussian_sigma {gs:g} m is {gs * ppm:.4g} px, above the engine's {MAX_SIGMA_PX:g} px"
    smaller = "or a smaller gaussian_sigma in --config"
    if gripper_px is not None:
        how = (
            f"focal length / median depth of --intrinsics {intrinsics}"
            if intrinsics is not None
            else "nominal: 1 px = 1 mm"
        )
        return (
            f"--gripper-px {_shown(gripper_px, str)}: at its image scale {ppm:.4g} px/m ({how}) "
            f"{too}; give --px-per-m at most {MAX_SIGMA_PX / gs:g}, {smaller}"
        )
    if options.px_per_m is not None:  # (checked before: a scorer option from elsewhere)
        return (
            f"{where}: px_per_m {ppm:g}: {too}; give at most {MAX_SIGMA_PX / gs:g} px/m, {smaller}"
        )
    K = frame.intrinsics
    f = math.sqrt(K.fx * K.fy)
    z = tip - gripper.grasp_depth / 2.0  # the pads' middle: where the scale is taken
    z_min = gs * f / MAX_SIGMA_PX
    at = (
        f"the grasp level {z:.4g} m from the camera, where, at the focal length of "
        f"--intrinsics {intrinsics} ({f:.4g} px), {too}"
    )
    if heights is not None:
        support = float(tip + max(options.heights))  # tips are support - height
        h_max = (support - gripper.grasp_depth / 2.0 - z_min) * 1000.0
        return (
            f"--heights {_shown(heights, str)}: {(support - tip) * 1000:g} mm above the support "
            f"(depth {support:.4g} m) puts {at}; expected heights below {h_max:.0f} mm here, "
            f"{smaller}"
        )
    if options.tip_depth is not None:
        return (
            f"{where}: tip_depth {options.tip_depth:g} puts {at}; expected "
            f"tip_depth at least {z_min + gripper.grasp_depth / 2.0:.4g} m, {smaller}"
        )
    d = frame.depth
    top = float(np.nanmin(d))
    near = top + (z_min - z)  # a nearest pixel this deep would put the level at z_min
    n = int(np.count_nonzero(d < np.float32(near)))
    r, c = np.unravel_index(int(np.nanargmin(d)), d.shape)
    return (
        f"--depth {depth}: {n} pixel{'s' if n != 1 else ''} nearer than {near:.4g} m (the "
        f"nearest {top:.4g} m, at row {r}, col {c}) put {at}; expected depth of at least "
        f"{near:.4g} m (mark the near pixels missing), {smaller}"
    )


def _build_estimator(name: str, checkpoint: Path | None, calls: Any) -> tuple[Any, str | None]:
    """Build a stiffness estimator through the core registry (so this plugin never imports
    another plugin): ``name`` is a registered name or a YAML file ``{type: NAME, ...options}``,
    as ``evaluate grasps --estimator`` takes it (:func:`gentlegrasp.evaluation.parse_stage`).
    ``checkpoint`` becomes (or overrides) its ``checkpoint`` option; ``calls`` (a
    :class:`gentlegrasp.pipeline.StageCalls`) learns the estimator's name. Returns the
    estimator and the checkpoint it was given (``--checkpoint`` or the file's ``checkpoint``,
    absolute as it opens it; None: its default)."""
    from gentlegrasp.evaluation import parse_stage
    from gentlegrasp.pipeline import build_stage, stage_who
    from gentlegrasp.plugins import get_registry

    reg = get_registry()
    spec = parse_stage(name, "stiffness_estimators", reg, option="--estimator")
    entry = reg.get("stiffness_estimators", spec.type, where="--estimator")
    options: dict[str, Any] = dict(spec.options)
    if checkpoint is not None:
        fields = entry.config.model_fields if entry.config is not None else {}
        if "checkpoint" not in fields:
            raise UserError(
                f"--checkpoint {checkpoint}: estimator {name!r} takes no checkpoint "
                "(give --checkpoint with an estimator that loads one, e.g. pix2stiffness)"
            )
        if not Path(checkpoint).exists():
            raise UserError(f"--checkpoint {checkpoint}: file not found")
        options["checkpoint"] = str(checkpoint)
    who = calls.who["estimator"] = stage_who(entry, reg)
    est = build_stage(entry, options, who=who, where=f"--estimator {name}")
    used = options.get("checkpoint")
    used = os.path.abspath(os.path.expanduser(used)) if isinstance(used, str) else None
    return est, used


def _is_stage_file(value: str) -> bool:
    """Whether ``--estimator VALUE`` names a YAML file (as :func:`parse_stage` decides)."""
    return value.strip().endswith((".yaml", ".yml")) or Path(value.strip()).is_file()


def _needs_stiffness(scorer: str) -> str:
    return (
        f"--scorer {scorer} needs --stiffness FILE (8-bit PNG, stiffness = value / 255) "
        "or --estimator NAME (e.g. pix2stiffness) to estimate one from the depth image"
    )


def _check_hand_px(value: Any, gripper: Any, options: Any, shape: tuple[int, int]) -> None:
    """``--gripper-px`` against the engine: its templates at the fixed scale (at least
    :data:`._templates.MIN_OPENING_PX`, by the engine's own :func:`make_templates`) and, when
    cells outside the image collide, a hand that fits inside the image at some orientation
    (:func:`._templates.hand_fits`)."""
    from ._templates import MIN_OPENING_PX, hand_fits, make_templates

    H, W = shape
    try:
        T = make_templates(gripper, px_per_m=options.px_per_m, orientations=options.orientations)
    except ValueError as e:
        raise UserError(
            f"--gripper-px {value}: {e}; expected sizes of at least {MIN_OPENING_PX:g} px"
        ) from None
    if options.missing == "collision" and not hand_fits(T, (H, W)):
        length, width = T.hand_cells
        raise UserError(
            f"--gripper-px {value}: the hand (opening and both fingers {length} px long, "
            f"{width} px wide) fits inside the {W}x{H} image at none of the "
            f"{T.orientations} orientations, and the image's outside collides (missing: "
            "collision): expected opening + 2 x finger_thickness and finger_width that fit in "
            "the image"
        )


# the diagnosis asks the engine first on a grid of at most this many grasp centres (a cheap
# sample: the conditions lifted, most centres are valid and the engine would collect them all)
_DIAGNOSIS_CENTRES = 4096
# ... and holds the maps of at most about this many pixel-levels at once (see _diagnose)
_DIAGNOSIS_PIXELS = 1 << 21


def _no_grasp_reason(sc: Any, frame: Any, S: Any, gripper: Any, heights: Any = None) -> str | None:
    """Why an FGE scorer found no grasp (:func:`_diagnose`), or None: not known (another
    scorer, or the diagnosis failed: it is best-effort and never fails the command, whose
    scoring has already succeeded)."""
    try:
        return _diagnose(sc, frame, S, gripper, heights)
    except Exception:  # noqa: BLE001 (MemoryError, cv2.error, a subclass's prepare: no reason)
        return None


def _diagnose(sc: Any, frame: Any, S: Any, gripper: Any, heights: Any = None) -> str | None:
    """Why an FGE scorer (one with :meth:`FGEScorer.prepare`) found no grasp, as far as a few
    cheap checks tell; None for other scorers. Runs only when there is no grasp: the frame is
    prepared again and the engine asked for one grasp with parts of the conditions lifted
    (real images: the scorer's own filters removed them; no collisions: the fingers collide;
    contact everywhere: the hand never fits around an allowed centre). Each question goes first
    to a grid of at most :data:`_DIAGNOSIS_CENTRES` centres (a yes there is a yes), and to every
    centre only after a no: with the collisions lifted nearly every centre is valid, and the
    engine would collect them all (10x the scoring's time and memory on large frames).
    ``heights``: the user's ``--heights`` (None: the automatic height)."""
    import numpy as np

    from ._engine import encode_levels, evaluate

    o = getattr(sc, "options", None)
    if not hasattr(sc, "prepare") or not hasattr(o, "missing") or not hasattr(sc, "_centres"):
        return None
    try:
        prep = sc.prepare(frame, S, gripper)
    except ValueError:
        return None
    if prep is None:
        return "empty scene at this grasp height"
    if prep.support is not None:
        where = _at_heights([prep.support - t for t in prep.tips])
    else:
        where = "at this grasp height"
    if not any(c.any() for c in prep.contacts):
        return (
            f"no surface rises above the contact level {where} (the pads reach "
            f"{gripper.grasp_depth * 1000:g} mm above the fingertips)"
        )
    centres = sc._centres(frame.shape)
    H, W = frame.shape
    step = max(1, math.ceil(math.sqrt(H * W / _DIAGNOSIS_CENTRES)))
    grid = np.zeros((H, W), bool)
    grid[::step, ::step] = True
    if centres is not None:
        grid &= centres

    L = len(prep.levels)
    # the lifted questions one level at a time where all at once would hold more than
    # _DIAGNOSIS_PIXELS pixel-levels of maps (28 heights on 1 MP: 10 GB), within that budget
    groups = [range(L)] if H * W * L <= _DIAGNOSIS_PIXELS else [range(i, i + 1) for i in range(L)]
    spent = 0

    def found(contacts: list, collisions: list, lifted: bool = True) -> bool:
        nonlocal spent
        for lv in groups if lifted else [range(L)]:  # (lifted=False: as the scoring)
            if lifted:
                spent += H * W * len(lv)
                if spent > 8 * _DIAGNOSIS_PIXELS:
                    raise MemoryError("the diagnosis' budget")  # no reason: the generic line
            codes = encode_levels([contacts[i] for i in lv], [collisions[i] for i in lv])
            for where_ in (grid, centres) if step > 1 and lifted else (centres,):
                peaks, _ = evaluate(
                    codes,
                    [prep.levels[i] for i in lv],
                    top_k=1,
                    outside_collision=o.missing == "collision",
                    centres=where_,
                )
                if peaks:
                    return True
        return False

    if found(prep.contacts, prep.collisions, lifted=False):
        return "the scorer's own filters (e.g. slip_max_ratio, its gates) removed every grasp"
    free = [np.zeros_like(c) for c in prep.contacts]
    T = prep.levels[0].templates
    if not found(prep.contacts, free):
        if not found([np.ones_like(c) for c in prep.contacts], free):
            region = " allowed by --roi / --margin" if centres is not None else ""
            return (
                f"no grasp centre{region} keeps the whole hand "
                f"({T.hand_cells[0]} x {T.hand_cells[1]} px) "
                "inside the image, whose outside collides (missing: collision)"
            )
        return f"the contact never fills min_contact {o.min_contact:g} of the contact template"
    # metres typed as mm (--heights 0.01,0.02): nearly the whole image above the fingertips
    above = [float(np.mean(c)) for c in prep.collisions]
    if (
        heights is not None
        and prep.support is not None
        and max(prep.support - t for t in prep.tips) < 1e-3
    ):
        worst = [i for i, a in enumerate(above) if a >= 0.9]
        if worst:
            at = _at_heights([prep.support - prep.tips[i] for i in worst])
            return (
                f"{max(above):.0%} of the image is above the fingertips {at}: the fingers "
                "collide everywhere (--heights are millimetres above the support)"
            )
    return (
        f"every grasp with contact puts a finger on a surface above the fingertips {where}: "
        f"the opening ({2 * T.half_opening + 1} px) is narrower than the items, or the fingers "
        f"({T.hand_cells[1]} px wide) wider than the gaps between them"
    )


def run_detect(
    *,
    depth: Path,
    out: Path,
    scorer: str | None = None,
    stiffness: Path | None = None,
    estimator: str | None = None,
    checkpoint: Path | None = None,
    rgb: Path | None = None,
    intrinsics: Path | None = None,
    px_per_m: float | None = None,
    config: Path | None = None,
    depth_scale: float = 0.001,
    height_scale: float | None = None,
    camera_height: float = 1.0,
    top_k: int | None = None,
    inpaint: bool = False,
    draw_top: int = 5,
    gripper_px: Any = None,
    heights: Any = None,
    margin: int = 0,
    roi: Any = None,
    threads: int | None = None,
    locked: bool | None = None,
) -> dict[str, Any]:
    """Run a scorer (and optionally a stiffness estimator) on image files.

    Writes ``out/grasps.png`` and ``out/candidates.json``; with ``estimator`` also the
    estimated stiffness map as ``out/stiffness.png`` (8-bit, value / 255) and
    ``out/stiffness.npy`` ((H, W) float32 in [0, 1]). The estimator gets the raw depth (NaN =
    missing) and runs its own preprocessing (for pix2stiffness: the inpainting and contrast /
    height emphasis stored in its checkpoint); the scorer gets the inpainted depth when
    ``inpaint`` is set.

    ``gripper_px`` (``"open_w,finger_w,finger_h"``) gives the templates in pixels instead of
    the gripper's metres and the intrinsics: the image scale is then fixed (``px_per_m``, else
    the intrinsics' ``sqrt(fx fy)`` over the median depth, else :data:`NOMINAL_PX_PER_M`) and
    the gripper's opening and finger sizes are those pixels at that scale. ``heights``: explicit
    grasp heights, millimetres above the support (``"10,20,30"``). ``margin`` / ``roi``: where
    grasp centres may lie (pixels).

    ``locked``: the caller holds :func:`gentlegrasp.io.out_lock` on ``out`` already (what it
    yielded), as ``gentlegrasp detect`` does from its start, so that a second command on the
    same ``out`` is refused before any work; None: the lock is taken when the output is written.

    Returns the JSON document written. Raises :class:`UserError` for bad input, before any
    heavy work and before anything is written.
    """
    import numpy as np

    from gentlegrasp.config import GripperConfig, options_owner, validate_model
    from gentlegrasp.io import atomic_write_bytes
    from gentlegrasp.pipeline import StageCalls, StageError, stage_who
    from gentlegrasp.plugins import get_registry
    from gentlegrasp.types import Frame, GripperSpec, StiffnessMap

    for name, v in (
        ("--px-per-m", px_per_m),
        ("--depth-scale", depth_scale),
        ("--height-scale", height_scale),
        ("--camera-height", camera_height),
    ):  # the Python API gets the same checks as the command line
        if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise UserError(f"{name} {v!r}: expected a positive finite number")
    if px_per_m is not None and px_per_m > MAX_PX_PER_M:
        raise UserError(f"--px-per-m {px_per_m!r}: expected at most {MAX_PX_PER_M:g}")
    if isinstance(draw_top, bool) or not isinstance(draw_top, int) or draw_top < 0:
        raise UserError(f"--draw-top {draw_top!r}: expected a whole number >= 0")
    if threads is not None and (
        isinstance(threads, bool) or not isinstance(threads, int) or not 1 <= threads <= 64
    ):
        raise UserError(f"--threads {threads!r}: expected a whole number 1-64")
    gpx = parse_gripper_px(gripper_px) if gripper_px is not None else None
    nominal = False  # the image scale is NOMINAL_PX_PER_M (--gripper-px without a scale)
    warnings: list[str] = []
    heights_m = parse_heights(heights) if heights is not None else None
    out = Path(out)
    inputs = [depth, rgb, stiffness, intrinsics, config, checkpoint]
    if estimator is not None and _is_stage_file(estimator):
        inputs.append(estimator)  # an estimator's YAML file is an input like the others
    _check_out(out, inputs)
    if stiffness is not None and estimator is not None:
        raise UserError("give either --stiffness FILE or --estimator NAME, not both")
    if checkpoint is not None and estimator is None:
        raise UserError("--checkpoint needs --estimator (e.g. --estimator pix2stiffness)")
    opts, gripper_opts, at, config_type = _load_config(config)
    given = scorer is not None
    scorer = scorer if given else config_type or "fge"  # the file's type chooses, else fge
    preset = _scorer_preset(scorer)  # the preset's options, overridden by --config's
    entry = _scorer_entry(preset.pop("type", scorer), "--scorer" if given else f"{at}type")
    _config_scorer(config_type, scorer, entry.name, at)
    if stiffness is None and estimator is None and entry.name == "stiffness_fge":
        raise UserError(_needs_stiffness(scorer))
    d, depth_kind = read_depth(
        Path(depth),
        what="--depth",
        depth_scale=depth_scale,
        height_scale=height_scale,
        camera_height=camera_height,
    )
    H, W = d.shape
    region = check_region(roi, margin, (H, W))
    if gpx is not None and intrinsics is None and px_per_m is None:
        K = _intrinsics(None, NOMINAL_PX_PER_M, (H, W), d)  # nominal: only for the poses
    else:
        K = _intrinsics(intrinsics, px_per_m, (H, W), d)
    colour = read_rgb(Path(rgb), what="--rgb", expect=(H, W)) if rgb is not None else None
    opts = {**preset, **opts}
    if gpx is not None and "px_per_m" not in (entry.config.model_fields if entry.config else {}):
        scaled = [  # the scorers that take a fixed image scale (px_per_m), e.g. the FGE ones
            r.name
            for r in get_registry().registrations("grasp_scorers")
            if r.config is not None and "px_per_m" in r.config.model_fields
        ]
        raise UserError(
            f"--gripper-px {gripper_px}: applies only to scorers with a fixed image scale "
            f"(option px_per_m: {', '.join(scaled) or 'none installed'}); scorer {scorer!r} "
            "has none: give the gripper in metres in --config's gripper section instead"
        )
    if gpx is not None:
        where = f"{config}: " if config is not None else ""
        mixed = [k for k in _METRE_GRIPPER_KEYS if k in gripper_opts]
        mixed += [k for k in ("px_per_m", "opening") if k in opts]
        if mixed:
            raise UserError(
                f"--gripper-px gives the opening and finger sizes in pixels, but {where}"
                f"{', '.join(mixed)} also set{'s' if len(mixed) == 1 else ''} them in metres; give one of the two"
            )
        nominal = px_per_m is None and intrinsics is None
        if px_per_m is not None:
            scale = float(px_per_m)
        elif intrinsics is not None:
            import numpy as np

            scale = math.sqrt(K.fx * K.fy) / float(np.nanmedian(d))
        else:
            scale = NOMINAL_PX_PER_M
        open_w, finger_w, finger_h = gpx
        gripper_opts = {
            **gripper_opts,
            "max_opening": open_w / scale,
            "min_opening": 0.0,
            "finger_width": finger_w / scale,
            "finger_thickness": finger_h / scale,
        }
        opts["px_per_m"] = scale
        for k, v in (
            ("max_opening", open_w),
            ("finger_width", finger_w),
            ("finger_thickness", finger_h),
        ):
            if gripper_opts[k] > 1.0:
                if nominal:  # the scale is a guess: the fix is to give the real one
                    hint = "give --px-per-m or --intrinsics for the image scale"
                else:  # the scale is the user's: the pixel count is what is wrong
                    by = (
                        "--px-per-m" if px_per_m is not None else "--intrinsics at the median depth"
                    )
                    hint = f"1 m is {scale:.4g} px at the scale of {by}; give fewer pixels"
                raise UserError(
                    f"--gripper-px {gripper_px!r}: {v} px at {scale:.4g} px/m is {gripper_opts[k]:.3g} m "
                    f"({k}); at most 1 m ({hint})"
                )
        stroke = GripperSpec().max_opening  # the default gripper's (Robotiq 2F-140)
        if not nominal and gripper_opts["max_opening"] > stroke:
            warnings.append(
                f"--gripper-px {gripper_px}: opening {open_w} px at {scale:.4g} px/m is "
                f"{gripper_opts['max_opening'] * 1000:.0f} mm, wider than the 2F-140's "
                f"{stroke * 1000:.0f} mm stroke (fine for a gripper of your own)"
            )
    if px_per_m is not None:
        opts.setdefault("px_per_m", px_per_m)
    cli: dict[str, Any] = {}
    if px_per_m is not None and gpx is None:
        cli["px_per_m"] = px_per_m
    if top_k is not None:
        cli["top_k"] = top_k
    if heights_m is not None:
        cli["heights"] = heights_m
    if region is not None:
        cli["roi"] = list(region)
    if margin:
        cli["margin"] = margin
    if threads is not None:
        cli["threads"] = threads
    _check_cli_options(entry, cli, {"heights": heights, "roi": roi})
    opts.update(cli)
    where = at.removesuffix(".") if config is not None else "options"  # validate_model's form
    place = at.rstrip(".: ") or "options"  # the file (and section) the options come from
    owner = options_owner(entry, get_registry())  # as validate / run / evaluate name the stage
    if entry.config is None:
        if opts:
            raise UserError(
                f"{place}: scorer {scorer!r} takes no options, got {sorted(opts)} ({owner})"
            )
        options = None
    else:
        options = validate_model(entry.config, opts, where=where, owner=owner)
    _check_depth_only(options, at or "options.", scorer)
    if px_per_m is not None:
        _check_scale(options, "--px-per-m")
    elif config is not None and gpx is None and "px_per_m" in opts:
        _check_scale(options, f"{at}px_per_m")
    roi_opt = getattr(options, "roi", None)
    if config is not None and (roi_opt is not None or getattr(options, "margin", 0)):
        # the region may come from the config file: checked against the image here too
        check_region(
            None if roi_opt is None else list(roi_opt),
            options.margin,
            (H, W),
            roi_name=f"{at}roi" if region is None else "--roi",
            margin_name=f"{at}margin" if not margin else "--margin",
        )
    gwhere = f"{config}: gripper" if config is not None else "gripper"
    g = validate_model(GripperConfig, gripper_opts, where=gwhere)
    try:
        gripper = GripperSpec(**g.model_dump())
    except ValueError as e:
        raise UserError(f"{gwhere}: {e}") from None
    if gpx is not None:
        _check_hand_px(gripper_px, gripper, options, (H, W))

    calls = StageCalls({"scorer": stage_who(entry, get_registry())})
    args = () if entry.config is None else (options,)
    sc = calls.call("scorer", "its factory", entry.factory, *args)
    if getattr(sc, "needs_stiffness", False) is True and stiffness is None and estimator is None:
        raise UserError(_needs_stiffness(scorer))

    S = None
    if stiffness is not None:
        simg = read_grey_png(
            Path(stiffness), "--stiffness", expect=(H, W), kind="grey stiffness image"
        )
        full = 255.0 if simg.dtype == np.uint8 else 65535.0
        S = StiffnessMap(
            (simg.astype(np.float32) / np.float32(full)).astype(np.float32), source=str(stiffness)
        )
    raw_frame = Frame(
        rgb=colour if colour is not None else np.zeros((H, W, 3), np.uint8),
        depth=d,
        intrinsics=K,
        T_world_cam=np.eye(4),
        meta={"source": str(depth)},
    )
    n_missing = int(np.isnan(d).sum())
    if inpaint and n_missing:
        from gentlegrasp.preprocess import inpaint_depth

        d = inpaint_depth(d)
    frame = raw_frame.replace(depth=d)

    def user_error(e: StageError) -> UserError | None:
        """The scorer's failure as the option / file it points at, where known."""
        cause = e.__cause__
        msg = " ".join(str(cause).split()).removeprefix(f"{entry.name}: ")
        if isinstance(cause, ValueError) and msg.startswith("height"):  # the FGE scorers' check
            if heights is not None:
                return UserError(f"--heights {_shown(heights, str)}: {msg}")
            if config is not None:  # heights / clutter_levels from the file (review 18 D7)
                return UserError(f"{place}: {msg}")
        return None

    if hasattr(sc, "scale_excess"):  # the FGE scorers: the image scale before the estimator
        try:
            excess = calls.call("scorer", "scorer.score()", sc.scale_excess, frame, gripper)
        except StageError as e:
            raise user_error(e) or e from None
        if excess is not None:
            raise UserError(
                _scale_error(
                    excess,
                    frame,
                    gripper,
                    options,
                    depth=depth,
                    intrinsics=intrinsics,
                    gripper_px=gripper_px,
                    heights=heights,
                    where=place,
                )
            )
    est, used_checkpoint = (
        _build_estimator(estimator, checkpoint, calls) if estimator is not None else (None, None)
    )

    # the heavy part: all inputs are valid from here on
    import cv2

    from ._draw import depth_to_rgb, draw_grasps

    if est is not None:  # checked as in `gentlegrasp run` (one line naming the plugin)
        S = calls.estimate("estimator", est, raw_frame)
    try:
        cands = calls.score("scorer", sc, frame, S, gripper, executed=False)  # nothing executed
    except StageError as e:
        raise user_error(e) or e from None
    reason = _no_grasp_reason(sc, frame, S, gripper, heights) if not cands else None

    picture = out / "grasps.png"
    files: dict[str, bytes] = {}
    doc = {
        "format": "gentlegrasp.candidates/1",
        "scorer": scorer,
        # the file that was read, links resolved (abspath folded `lnk/..` before the link,
        # naming another file): `view` finds it from any folder, and looks a relative one
        # (older outputs) up in the output folder only
        "depth_file": os.path.realpath(depth),
        # what the file was: `view` re-reads it and says when it changed since
        "depth_stat": file_stat(depth),
        "depth_kind": depth_kind,
        # how the depth file was read (gentlegrasp.depthio.read_depth): `view` reads it again
        "depth_read": {
            "depth_scale": depth_scale,
            "height_scale": height_scale,
            "camera_height": camera_height,
        },
        "missing_pixels": n_missing,
        "inpainted": bool(inpaint and n_missing),
        "rgb_file": None if rgb is None else os.path.realpath(rgb),
        "stiffness_file": None if stiffness is None else os.path.realpath(stiffness),
        "estimator": (
            os.path.realpath(estimator)
            if estimator is not None and _is_stage_file(estimator)
            else estimator
        ),
        # the checkpoint the estimator read (--checkpoint, or the one --estimator FILE.yaml
        # sets), absolute; None: the estimator's default
        "checkpoint": used_checkpoint,
        "intrinsics": K.to_dict(),
        "options": options.model_dump() if options is not None else {},
        "gripper_px": None if gpx is None else list(gpx),
        "nominal_scale": nominal,
        "gripper": g.model_dump(),
        "picture": str(picture),
        "drawn": min(draw_top, len(cands)),
        "candidates": [c.to_dict() for c in cands],
    }
    if reason is not None:
        doc["no_grasp_reason"] = reason
    if warnings:
        doc["warnings"] = warnings
    if est is not None and S is not None:
        import io

        vals = np.clip(S.values.astype(np.float32), 0.0, 1.0)
        ok, spng = cv2.imencode(".png", np.rint(vals * 255.0).astype(np.uint8))
        if not ok:
            raise RuntimeError("could not encode stiffness.png")
        files["stiffness.png"] = spng.tobytes()
        buf = io.BytesIO()
        np.save(buf, vals, allow_pickle=False)
        files["stiffness.npy"] = buf.getvalue()
        doc["stiffness_png"] = str(out / "stiffness.png")
        doc["stiffness_npy"] = str(out / "stiffness.npy")
        doc["stiffness_source"] = S.source
    text = json.dumps(doc, indent=1)
    ok, png = cv2.imencode(
        ".png", cv2.cvtColor(draw_grasps(depth_to_rgb(d), cands[:draw_top]), cv2.COLOR_RGB2BGR)
    )
    if not ok:
        raise RuntimeError("could not encode grasps.png")
    files["grasps.png"] = png.tobytes()
    files["candidates.json"] = text.encode("utf-8")
    try:
        # built next to OUT and swapped in as a whole: a failure (e.g. a full disk) or an
        # interrupt leaves OUT as it was, a rerun no stale stiffness.* of an earlier one
        with output_folder(
            out, markers=DETECT_MARKERS, owns=DETECT_OWNS, inputs=inputs, locked=locked
        ) as tmp:
            for name, data in files.items():
                atomic_write_bytes(tmp / name, data)
    except OSError as e:
        raise UserError(f"--out {out}: cannot write ({e.strerror or e})") from None
    return doc


@click.command("detect")
@click.option(
    "--depth",
    "depth",
    type=click.Path(path_type=Path),
    required=True,
    help="depth image: 16-bit grey PNG in --depth-scale units (default mm, 0 = missing), .npy / "
    ".npz / float TIFF in metres (NaN = missing), or an 8-bit grey height map with --height-scale",
)
@click.option(
    "--rgb",
    type=click.Path(path_type=Path),
    default=None,
    help="colour image of the same size (PNG / JPEG), for estimators that use RGB",
)
@click.option(
    "--estimator",
    default=None,
    help="stiffness estimator run on the image: a registered name (e.g. pix2stiffness, "
    "constant) or a YAML file {type: NAME, ...options}; writes stiffness.png and stiffness.npy",
)
@click.option(
    "--checkpoint",
    type=click.Path(path_type=Path),
    default=None,
    help="the estimator's checkpoint (pix2stiffness: a .safetensors; default: the shipped one)",
)
@click.option(
    "--scorer",
    default=None,
    metavar="NAME",
    help="a preset (fge, eq8, rerank, stability: as in `evaluate grasps`, docs/fge.md) or a "
    "registered grasp scorer (`gentlegrasp plugins` lists them: fge, stiffness_fge, "
    "stiffness_stability, and those of installed plugins); eq8, rerank, stability, "
    "stiffness_fge and stiffness_stability need --stiffness or --estimator (default: "
    "--config's type, else fge)",
)
@click.option(
    "--stiffness",
    type=click.Path(path_type=Path),
    default=None,
    help="grey PNG of the same size: 8-bit (value / 255) or 16-bit (value / 65535)",
)
@click.option(
    "--intrinsics",
    type=click.Path(path_type=Path),
    default=None,
    help="camera intrinsics JSON {width, height, fx, fy, cx, cy}",
)
@click.option(
    "--px-per-m",
    type=PositiveFinite(max=MAX_PX_PER_M),
    default=None,
    help="fixed image scale in pixels per metre (instead of --intrinsics); at most 300 px per "
    "gaussian_sigma: 7500 with the default gaussian_sigma 0.04 m",
)
@click.option(
    "--config",
    type=click.Path(path_type=Path),
    default=None,
    help="YAML of scorer options, a scorer file {type: NAME, ...options} as `evaluate grasps "
    "--scorer` reads it, or a pipeline config (its scorer section); each with an optional "
    "'gripper' section",
)
@click.option(
    "--depth-scale",
    type=PositiveFinite(),
    default=0.001,
    show_default=True,
    help="metres per unit of a 16-bit depth PNG",
)
@click.option(
    "--height-scale",
    type=PositiveFinite(),
    default=None,
    help="metres per grey level of an 8-bit height map",
)
@click.option(
    "--camera-height",
    type=PositiveFinite(),
    default=1.0,
    show_default=True,
    help="camera distance to height 0 of an 8-bit height map, metres",
)
@click.option(
    "--top-k",
    type=click.IntRange(min=1),
    default=None,
    help="number of grasps, 1 to the scorer's limit: 1000 for fge / stiffness_fge / "
    "stiffness_stability (default: the scorer's top_k, 5)",
)
@click.option(
    "--inpaint", is_flag=True, help="fill missing depth first (paper §5 fast digital inpainting)"
)
@click.option(
    "--draw-top",
    type=click.IntRange(min=0),
    default=5,
    show_default=True,
    help="grasps drawn in grasps.png (the best first); candidates.json keeps all",
)
@click.option(
    "--gripper-px",
    "gripper_px",
    default=None,
    metavar="OPEN_W,FINGER_W,FINGER_H",
    help="templates in pixels instead of the gripper's metres: opening, finger width (across "
    "the closing direction) and finger thickness (along it), e.g. 59,11,4; odd sizes are exact. "
    "--intrinsics / --px-per-m become optional (they only place the poses); not with metre "
    "sizes in --config",
)
@click.option(
    "--heights",
    default=None,
    metavar="MM,MM,...",
    help="explicit grasp heights: fingertip levels in MILLIMETRES above the support (the table "
    "or bin floor), any number, e.g. 10,20,30 (replaces the automatic height / search)",
)
@click.option(
    "--margin",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    metavar="PX",
    help="grasp centres at least PX pixels from the image border",
)
@click.option(
    "--roi",
    default=None,
    metavar="X0,Y0,X1,Y1",
    help="grasp centres only in columns X0..X1-1 and rows Y0..Y1-1 (pixels)",
)
@click.option(
    "--threads",
    type=click.IntRange(min=1, max=64),
    default=None,
    help="evaluate the orientations on this many threads (the same grasps; default 1)",
)
@click.option("--out", type=_OutPath(path_type=Path), required=True, help="output folder")
def detect_command(**kwargs: Any) -> None:
    """Detect grasps in a depth image file (at most 8 MP); writes candidates.json and grasps.png
    to --out (and stiffness.png / stiffness.npy with --estimator)."""
    # --out's lock before any work: a second command on the same --out is refused at once
    # (review 30 D7: both ran their whole detection, the last one's output won)
    with out_lock(kwargs["out"]) as locked:
        doc = run_detect(**kwargs, locked=locked)
    for w in doc.get("warnings", []):
        click.echo(f"warning: {w}", err=True)
    cands = doc["candidates"]
    if not cands and doc.get("no_grasp_reason"):  # the FGE scorers: why, where known
        click.echo(f"no grasp found in {kwargs['depth']} ({doc['no_grasp_reason']})")
    elif not cands:
        click.echo(f"no grasp found in {kwargs['depth']} (scorer {doc['scorer']!r} returned none)")
    else:
        b = cands[0]
        if doc.get("nominal_scale"):  # --gripper-px alone: the metres are nominal, not the pixels
            px = doc["gripper_px"][0]
            opening = f"opening {px} px (no image scale: --intrinsics / --px-per-m give mm)"
        else:
            opening = f"opening {b['opening_m'] * 1000:.0f} mm"
        click.echo(
            f"{len(cands)} grasp(s); best at row {b['row']}, col {b['col']}, angle {b['angle_deg']:.1f} deg, "
            f"{opening}, depth {b['depth_m']:.3f} m, score {b['score']:.4f}"
        )
    wrote = [str(Path(kwargs["out"]) / "candidates.json"), doc["picture"]]
    wrote += [doc[k] for k in ("stiffness_png", "stiffness_npy") if k in doc]
    click.echo(f"wrote {', '.join(wrote[:-1])} and {wrote[-1]}")  # every file, review 22
