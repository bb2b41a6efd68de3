"""Table-1 evaluation of a checkpoint on a dataset folder (paper §4.1), with item-pixel
metrics and baselines computed on the same data.

Whole-image metrics reward a clean background: a constant painted on the true item mask
scores nearly the model's whole-image MSSIM. The item-pixel columns (``rmse_items``,
``mssim_items``) and the baseline rows (all zeros; the training set's median item stiffness
painted on the true item mask) make a model's real skill visible.

Item pixels are the ground-truth pixels with stiffness > 0 (``stiffness.png``: every item has
a tone of at least 1/10, the background is 0).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from gentlegrasp.types import Frame

from ._metrics import mssim_regions, rmse_255, ssim_gaussian, ssim_items

__all__ = [
    "PAPER_TABLE1",
    "DEFINITIONS",
    "bootstrap_mean",
    "bootstrap_pooled_rmse",
    "check_data_folder",
    "check_sample_files",
    "evaluate_baselines",
    "evaluate_checkpoint",
    "evaluate_estimator",
    "item_median_from_data",
    "METRIC_COLUMNS",
    "metric_cells",
    "sample_frame",
    "score_image",
]

#: Paper Table 1 (RMSE on 0-255, MSSIM over N = 100 regions).
PAPER_TABLE1 = {"rgb": {"rmse": 47.68, "mssim": 0.7250}, "depth": {"rmse": 32.91, "mssim": 0.8552}}

DEFINITIONS = {
    "rmse": "eq. 11 on 0-255, mean over images",
    "rmse_pooled": "eq. 11 on 0-255 over all pixels of all images",
    "rmse_items": "eq. 11 on 0-255 over all ground-truth item pixels (s > 0) of all images",
    "rmse_items_ci95": "2.5 and 97.5 percentiles of rmse_items over 2000 bootstrap resamples "
    "of the images (scenes), seed 0",
    "rmse_ci95": "2.5 and 97.5 percentiles of rmse (the mean over the resampled images) over the "
    "same 2000 bootstrap resamples as rmse_items_ci95; likewise mssim_ci95, ssim_ci95 and "
    "mssim_items_ci95 (the images with item pixels among the resampled ones); null for fewer "
    "than 2 images (with item pixels)",
    "mssim": "eq. 12: mean SSIM of 10x10 = 100 evenly divided regions, global region statistics, "
    "C1=(0.01*255)^2, C2=(0.03*255)^2, population variances; mean over images",
    "ssim": "Wang et al. 2004 sliding-window SSIM: Gaussian 11x11, sigma 1.5, population covariance, "
    "same C1/C2, mean over valid windows (= skimage gaussian_weights=True, use_sample_covariance=False); "
    "mean over images",
    "mssim_items": "the ssim map (same window and constants) averaged over the ground-truth item "
    "pixels (s > 0) whose 11x11 window lies inside the image; mean over images with such pixels",
}

N_BOOT = 2000


#: (column, metric key, value format, interval format) of the stiffness table; each key's
#: interval is KEY_ci95 (RMSE items' format as before the other columns had one)
METRIC_COLUMNS = (
    ("RMSE", "rmse", ".2f", ".1f"),
    ("MSSIM", "mssim", ".4f", ".4f"),
    ("SSIM", "ssim", ".4f", ".4f"),
    ("RMSE items", "rmse_items", ".2f", ".1f"),
    ("MSSIM items", "mssim_items", ".4f", ".4f"),
)


def metric_cells(m: dict[str, Any]) -> list[str]:
    """The table's cells of metrics ``m``: ``VALUE [LO, HI]`` (the bootstrap 95 % interval
    over the images), ``VALUE`` without one (one image; the paper's rows; a run before review
    29 recorded RMSE items' alone), ``-`` without a value."""
    cells = []
    for _, key, spec, ci_spec in METRIC_COLUMNS:
        v, c = m.get(key), m.get(f"{key}_ci95")
        text = "-" if v is None else format(v, spec)
        if v is not None and c:
            text += f" [{format(c[0], ci_spec)}, {format(c[1], ci_spec)}]"
        cells.append(text)
    return cells


def score_image(gt: np.ndarray, pred: np.ndarray) -> dict[str, Any]:
    """Per-image metrics of ``pred`` against ``gt`` ((H, W) float on 0-255); item pixels are
    ``gt > 0``. ``sq_items`` / ``px_items`` (sum of squared item errors, item pixel count)
    let :func:`bootstrap_pooled_rmse` pool over images."""
    d2 = (gt - pred) ** 2
    items = gt > 0
    n_items = int(items.sum())
    return {
        "rmse": rmse_255(gt, pred),
        "mssim": mssim_regions(gt, pred),
        "ssim": ssim_gaussian(gt, pred),
        "rmse_items": float(np.sqrt(d2[items].mean())) if n_items else None,
        "mssim_items": ssim_items(gt, pred, items),
        "sq": float(d2.sum()),
        "px": int(d2.size),
        "sq_items": float(d2[items].sum()),
        "px_items": n_items,
    }


def bootstrap_pooled_rmse(
    sq: np.ndarray, px: np.ndarray, *, n_boot: int = N_BOOT, seed: int = 0
) -> tuple[float, float] | None:
    """95 % percentile interval of ``sqrt(sum sq / sum px)`` over bootstrap resamples of the
    images (each resample draws len(sq) images with replacement). None for fewer than 2
    images or no item pixel."""
    from gentlegrasp.evaluation import bootstrap_indices

    sq, px = np.asarray(sq, dtype=np.float64), np.asarray(px, dtype=np.float64)
    if len(sq) < 2 or px.sum() == 0:
        return None
    idx = bootstrap_indices(len(sq), resamples=n_boot, seed=seed)  # the same images: _aggregate
    den = px[idx].sum(axis=1)
    vals = np.sqrt(sq[idx].sum(axis=1)[den > 0] / den[den > 0])
    lo, hi = np.percentile(vals, [2.5, 97.5])
    return float(lo), float(hi)


def bootstrap_mean(
    values: list[float | None], *, n_boot: int = N_BOOT, seed: int = 0
) -> list[float] | None:
    """95 % percentile interval of the mean of ``values`` (one per image; None: the image has
    none, e.g. no item pixel) over the bootstrap resamples of :func:`bootstrap_pooled_rmse`
    (the same images drawn, seed ``seed``); a resample without a value is left out. None for
    fewer than 2 images with a value (``gentlegrasp.evaluation.bootstrap_ratio``'s rule)."""
    from gentlegrasp.evaluation import bootstrap_indices, bootstrap_ratio

    has = np.array([v is not None for v in values], dtype=np.float64)
    v = np.array([0.0 if x is None else x for x in values], dtype=np.float64)
    if len(v) < 2:
        return None
    _, lo, hi = bootstrap_ratio(v, has, bootstrap_indices(len(v), resamples=n_boot, seed=seed))
    return None if lo is None or hi is None else [lo, hi]


def _aggregate(per: list[dict[str, Any]]) -> dict[str, Any]:
    sq = np.array([p["sq_items"] for p in per])
    px = np.array([p["px_items"] for p in per])
    items_ssim = [p["mssim_items"] for p in per if p["mssim_items"] is not None]
    ci = bootstrap_pooled_rmse(sq, px)
    return {
        "rmse": float(np.mean([p["rmse"] for p in per])),
        "rmse_ci95": bootstrap_mean([p["rmse"] for p in per]),
        "rmse_pooled": float(np.sqrt(sum(p["sq"] for p in per) / sum(p["px"] for p in per))),
        "rmse_items": float(np.sqrt(sq.sum() / px.sum())) if px.sum() else None,
        "rmse_items_ci95": None if ci is None else list(ci),
        "mssim": float(np.mean([p["mssim"] for p in per])),
        "mssim_ci95": bootstrap_mean([p["mssim"] for p in per]),
        "ssim": float(np.mean([p["ssim"] for p in per])),
        "ssim_ci95": bootstrap_mean([p["ssim"] for p in per]),
        "mssim_items": float(np.mean(items_ssim)) if items_ssim else None,
        "mssim_items_ci95": bootstrap_mean([p["mssim_items"] for p in per]),
    }


def _public(p: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in p.items() if k not in ("sq", "px", "sq_items")}


def check_data_folder(data: str | Path) -> None:
    """A missing evaluation folder is an error that says how to make one; a file, or a folder
    without a valid ``dataset.json``, is refused too (before any model is loaded)."""
    from ._data import read_dataset_meta

    if Path(data).exists() and not Path(data).is_dir():
        raise ValueError(
            f"--data {data}: is a file, not a dataset folder (one made by `gentlegrasp generate`)"
        )
    if not Path(data).is_dir():
        raise ValueError(
            f"{data}: dataset folder not found; make a test split with "
            f"`gentlegrasp generate --backend pybullet --split unknown --scenes 200 --out {data}`"
        )
    read_dataset_meta(data)


def _open_dataset(data: str | Path, cfg: Any, *, reads: str = "model", **kw: Any) -> Any:
    """The dataset, with every used sample's PNGs checked from their headers for what the
    caller ``reads`` (:meth:`._data.StiffnessDataset.check_files`), as ``train`` does: a
    broken sample fails in about a second, not when the evaluation reaches it."""
    from ._data import StiffnessDataset

    check_data_folder(data)
    ds = StiffnessDataset(data, cfg, **kw)
    ds.check_files(reads)  # type: ignore[arg-type]
    return ds


def trained_depth_source(info: dict[str, Any], depth_source: str | None) -> str:
    """The depth a checkpoint row reads: ``depth_source`` if given, else the one the
    checkpoint's ``info.trained`` records, else ``auto``."""
    trained = info.get("trained")
    trained = trained if isinstance(trained, dict) else {}
    src = depth_source or trained.get("depth_source") or "auto"
    return src if src in ("auto", "noisy", "ideal") else "auto"


def check_sample_files(
    data: str | Path,
    cfg: Any,
    *,
    depth_source: str,
    max_samples: int | None,
    reads: str = "model",
) -> None:
    """The pre-scan of :func:`_open_dataset` alone (no torch: ``evaluate stiffness`` runs it
    for every row before a model is loaded); ``ValueError`` naming the file."""
    _open_dataset(data, cfg, reads=reads, depth_source=depth_source, max_samples=max_samples)


@contextmanager
def _progress(enabled: bool, title: str, total: int) -> Iterator[Callable[[int], None]]:
    """``advance(n)`` of a transient rich progress bar on stderr, as every command draws its
    bar (a no-op when not ``enabled``, and when stderr is not a terminal: rich's
    ``Progress.stop`` ends a non-interactive display with an empty line, all that is left of a
    transient bar in a pipe or a CI log)."""
    if not enabled:
        yield lambda n: None
        return
    from rich.console import Console
    from rich.progress import Progress

    prog = Progress(transient=True, console=Console(stderr=True), redirect_stdout=False)
    if not prog.console.is_interactive:
        yield lambda n: None
        return
    prog.start()
    task = prog.add_task(title, total=total)
    try:
        yield lambda n: prog.update(task, advance=n)
    finally:
        prog.stop()


def _score_dataset(
    ds: Any,
    predict: Callable[[list[int]], list[np.ndarray]],
    *,
    batch_size: int,
    progress: bool,
    title: str,
) -> list[dict[str, Any]]:
    """:func:`score_image` of every sample of ``ds``: ``predict(indices)`` gives one (h, w)
    stiffness map in [0, 1] per index, resized to the sample's H x W and compared with its
    ``stiffness.png`` there, both on 0-255 (not rounded)."""
    from ._data import resize_plane

    per: list[dict[str, Any]] = []
    with _progress(progress, title, len(ds)) as advance:
        for s in range(0, len(ds), batch_size):
            idx = list(range(s, min(s + batch_size, len(ds))))
            for i, yi in zip(idx, predict(idx), strict=True):
                gt = ds.read_target(i).astype(np.float64)
                pred = np.clip(resize_plane(yi, gt.shape), 0.0, 1.0).astype(np.float64) * 255.0
                per.append({"sample": ds.dirs[i].name, **score_image(gt, pred)})
            advance(len(idx))
    return per


def evaluate_checkpoint(
    data: str | Path,
    checkpoint: str | Path,
    *,
    device: str = "auto",
    batch_size: int = 8,
    max_samples: int | None = None,
    depth_source: str | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Predict every sample of ``data`` with ``checkpoint`` and compute the metrics.

    The prediction (at the model's size) is resized back to the sample's H x W and compared
    with ``stiffness.png`` there; both are on the 0-255 scale (prediction = 255 * S_pre, not
    rounded). ``depth_source`` defaults to the one the checkpoint was trained with.

    Returns:
        ``{"checkpoint", "data", "input", "n", "depth_source", "seconds", "item_median",
        "metrics": {"rmse", "rmse_pooled", "rmse_items", "mssim", "ssim", "mssim_items", and
        "rmse_ci95", "rmse_items_ci95", "mssim_ci95", "ssim_ci95", "mssim_items_ci95"},
        "per_sample": [...]}`` (see :data:`DEFINITIONS`); ``item_median`` is the
        training set's median item stiffness in [0, 1] recorded in the checkpoint (or None).
    """
    from ._estimator import Pix2StiffnessConfig, Pix2StiffnessEstimator

    t0 = time.perf_counter()
    est = Pix2StiffnessEstimator(
        Pix2StiffnessConfig(checkpoint=str(checkpoint), device=device, batch_size=batch_size)
    )  # type: ignore[arg-type]
    cfg = est.model_config
    src = trained_depth_source(est.checkpoint_info, depth_source)
    ds = _open_dataset(data, cfg, depth_source=src, max_samples=max_samples, cache=False)
    per = _score_dataset(
        ds,
        lambda idx: list(est.predict(np.stack([ds.base(i)[0] for i in idx]))),
        batch_size=batch_size,
        progress=progress,
        title=f"evaluate {est.checkpoint_path.name}",
    )
    return {
        "kind": "checkpoint",
        "checkpoint": str(est.checkpoint_path),
        "data": str(Path(data)),
        "dataset_split": ds.meta.get("split"),
        "input": cfg.input,
        "model": cfg.model_dump(mode="json"),
        "n": len(per),
        "depth_source": ds.depth_source,
        "seconds": time.perf_counter() - t0,
        "item_median": _recorded_median(est),
        "metrics": _aggregate(per),
        "definitions": DEFINITIONS,
        "per_sample": [_public(p) for p in per],
    }


def _recorded_median(est: Any) -> float | None:
    """The training set's median item stiffness a pix2stiffness checkpoint records, or None."""
    trained = est.checkpoint_info.get("trained")
    median = trained.get("item_stiffness_median") if isinstance(trained, dict) else None
    return float(median) if isinstance(median, (int, float)) else None


def sample_frame(ds: Any, i: int) -> Frame:
    """Sample ``i`` of dataset ``ds`` as the Frame a simulated sensor gives the pipeline's
    estimator: ``rgb.png``; the depth of ``ds.depth_source`` in metres (NaN where the PNG
    holds 0) and ``depth.png`` as ``depth_ideal``; the intrinsics and ``T_world_cam`` of the
    sample's ``meta.json`` (else ``dataset.json``'s intrinsics and the identity pose);
    ``seg.png`` as ``segmentation`` and ``stiffness.png / 255`` as ``stiffness_gt`` (what the
    ``ground_truth`` oracle reads; :func:`evaluate_estimator` hands them only to an oracle,
    ``needs_ground_truth = True``); ``meta`` = the sample's ``meta.json`` plus its folder.
    The depth is not inpainted here (:func:`evaluate_estimator` does that, as the pipeline
    does). Raises ``ValueError`` naming the sample."""
    import os

    from gentlegrasp.errors import UserError
    from gentlegrasp.io import load_json_file, read_png
    from gentlegrasp.types import CameraIntrinsics

    d = ds.dirs[i]
    meta_path = d / "meta.json"
    try:  # missing = none (dataset.json's intrinsics); a pipe or a link loop is not missing
        meta = (
            load_json_file(meta_path, what="sample metadata file (meta.json)")
            if os.path.lexists(meta_path)
            else {}
        )
    except UserError as e:
        raise ValueError(str(e)) from None
    meta = meta if isinstance(meta, dict) else {}
    # a key that is there is the sample's own, null included: it is not taken as absent,
    # which would give the sample dataset.json's (the first sample's) camera unsaid, and
    # the message named no cause (review 42 D8: "neither ... has an 'intrinsics' mapping")
    if "intrinsics" in meta:
        intr, src = meta["intrinsics"], meta_path
    elif "intrinsics" in ds.meta:
        intr, src = ds.meta["intrinsics"], ds.root / "dataset.json"
    else:
        raise ValueError(
            f"{d}: no camera intrinsics (neither {meta_path.name} nor {ds.root / 'dataset.json'} "
            "has an 'intrinsics' mapping); an estimator is given a Frame, which needs them"
        )
    try:  # the file the intrinsics came from named (review 41 D6), not only the sample
        K = CameraIntrinsics.from_dict(intr)
    except ValueError as e:
        raise ValueError(f"{src}: intrinsics: {e}") from None
    try:
        T = np.asarray(meta.get("T_world_cam", np.eye(4)), dtype=np.float64)
        target = ds.read_target(i)
        ideal = d / "depth.png"
        seg = d / "seg.png"
        return Frame(
            rgb=ds.read_rgb(i),
            depth=ds.read_depth_m(i),
            intrinsics=K,
            T_world_cam=T,
            segmentation=read_png(seg).astype(np.int32) if seg.is_file() else None,
            stiffness_gt=target.astype(np.float32) / np.float32(255.0),
            depth_ideal=ds.read_depth_m(i, file="depth.png") if ideal.is_file() else None,
            meta={**meta, "sample": str(d)},
        )
    except (TypeError, ValueError) as e:
        raise ValueError(f"{d}: cannot make a frame of this sample: {e}") from None


def evaluate_estimator(
    data: str | Path,
    stage: Any,
    *,
    registry: Any = None,
    max_samples: int | None = None,
    depth_source: str | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """The metrics of :func:`evaluate_checkpoint` for any registered stiffness estimator.

    ``stage`` is a resolved ``--estimator`` value (a
    :class:`gentlegrasp.evaluation.StageSpec` from
    :func:`gentlegrasp.evaluation.parse_stage`). The estimator is built once; each sample
    becomes a Frame (:func:`sample_frame`), inpainted as the pipeline does (the core's
    ``preprocess`` defaults: :func:`gentlegrasp.preprocess.inpaint_depth`, 100 iterations),
    and ``estimate(frame)`` is called on it, one frame at a time. ``depth_source``
    (``auto``: noisy if the first sample has it) picks the depth PNG. A failing factory or
    ``estimate()``, a return that is no StiffnessMap or has another shape, raises
    :class:`gentlegrasp.pipeline.StageError` worded as ``run``'s, naming the plugin (and the
    sample).

    Returns the keys of :func:`evaluate_checkpoint` (``kind`` ``"estimator"``, ``input``
    ``"frame"``) plus ``estimator`` (the label) and ``stage``: the plugin, its distribution,
    version and the options with every default filled in.
    """
    from gentlegrasp.config import PreprocessConfig
    from gentlegrasp.evaluation import stage_name, stage_provenance
    from gentlegrasp.pipeline import StageCalls, StageError, build_checked
    from gentlegrasp.plugins import get_registry
    from gentlegrasp.preprocess import inpaint_depth
    from gentlegrasp.protocols import StiffnessEstimator
    from gentlegrasp.truth import seen_truth

    from ._config import ModelConfig
    from ._estimator import Pix2StiffnessEstimator

    t0 = time.perf_counter()
    reg = registry or get_registry()
    provenance = stage_provenance(stage, "stiffness_estimators", reg)
    entry = reg.get("stiffness_estimators", stage.type, where=stage.source)
    calls = StageCalls({"estimator": stage_name(entry, reg, "--estimator", stage.label)})
    # the sample's ground truth only for an oracle (needs_ground_truth), which the row says
    calls.truth["estimator"] = seen_truth(
        entry.factory, calls.who["estimator"], "stiffness_estimators"
    )
    ds = _open_dataset(
        data,
        ModelConfig(),
        reads="frame",
        depth_source=depth_source or "auto",
        max_samples=max_samples,
        cache=False,
    )
    est = build_checked(
        entry, stage.options, StiffnessEstimator, who=calls.who["estimator"], where=stage.source
    )
    iterations = PreprocessConfig().inpaint_iterations

    def predict(idx: list[int]) -> list[np.ndarray]:
        (i,) = idx
        frame = sample_frame(ds, i)
        frame = frame.replace(depth=inpaint_depth(frame.depth, iterations=iterations))
        step = f"estimator.estimate() on {ds.dirs[i]}"
        S = calls.call("estimator", step, est.estimate, calls.given("estimator", frame))
        try:
            return [calls.check_map("estimator", S, frame).values]
        except StageError as exc:  # the sample named, as for a failing call
            raise StageError(f"{exc} ({ds.dirs[i]})", exit_code=exc.exit_code) from None

    per = _score_dataset(
        ds, predict, batch_size=1, progress=progress, title=f"evaluate {stage.label}"
    )
    result: dict[str, Any] = {
        "kind": "estimator",
        "estimator": stage.label,
        "stage": provenance,  # its "oracle": handed the samples' ground truth
    }
    if isinstance(est, Pix2StiffnessEstimator):
        result["checkpoint"] = str(est.checkpoint_path)
    return {
        **result,
        "data": str(Path(data)),
        "dataset_split": ds.meta.get("split"),
        "input": "frame",
        "n": len(per),
        "depth_source": ds.depth_source,
        "seconds": time.perf_counter() - t0,
        "item_median": _recorded_median(est) if "checkpoint" in result else None,
        "metrics": _aggregate(per),
        "definitions": DEFINITIONS,
        "per_sample": [_public(p) for p in per],
    }


def item_median_from_data(data: str | Path, *, max_samples: int | None = None) -> float:
    """Median stiffness (in [0, 1]) over every item pixel (s > 0) of a dataset folder."""
    from ._config import ModelConfig
    from ._data import histogram_median

    ds = _open_dataset(data, ModelConfig(), reads="target", max_samples=max_samples, cache=False)
    med = histogram_median(ds.item_stiffness_histogram())
    if med is None:
        raise ValueError(f"{data}: no item pixel (stiffness > 0) in any sample")
    return med / 255.0


def evaluate_baselines(
    data: str | Path, *, item_median: float | None, max_samples: int | None = None
) -> list[dict[str, Any]]:
    """The same metrics for maps that need no model, on the same samples:

    * ``zeros``: 0 everywhere;
    * ``median_on_items`` (when ``item_median`` is given, in [0, 1]): ``255 * item_median`` on
      the ground-truth item pixels (s > 0), 0 elsewhere — an oracle segmentation with no
      stiffness skill.
    """
    from ._config import ModelConfig

    ds = _open_dataset(data, ModelConfig(), reads="target", max_samples=max_samples, cache=False)
    names = ["zeros"] + ([] if item_median is None else ["median_on_items"])
    per: dict[str, list[dict[str, Any]]] = {k: [] for k in names}
    for i in range(len(ds)):
        gt = ds.read_target(i).astype(np.float64)
        for name in names:
            pred = np.zeros_like(gt)
            if name == "median_on_items":
                pred[gt > 0] = 255.0 * float(item_median)  # type: ignore[arg-type]
            per[name].append({"sample": ds.dirs[i].name, **score_image(gt, pred)})
    return [
        {
            "baseline": name,
            "value": None if name == "zeros" else float(item_median),  # type: ignore[arg-type]
            "n": len(per[name]),
            "metrics": _aggregate(per[name]),
        }
        for name in names
    ]
